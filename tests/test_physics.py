"""Physics in the loop (issue 14): the scenes of bcijax.sim.physics, their drives, the grasp weld, the
contact counters, the host-stepped pick-and-place runner and the MJX plant, each against something
independent of the code under test.

- Scene: the arm bodies' poses equal the model files' (mj_kinematics of ``bcijax.robots.load_model``);
  no actuator torque exceeds the model's ``actuatorfrcrange`` under velocity steps at the limits (the
  Jaco2's whole torque, gravity compensation included; the WAM's PD output, libbarrett's controller
  cap, with the gravity compensation outside it), and the same run without the caps exceeds them.
- Gravity compensation: each arm holds random configurations exactly, the same model without
  ``gravcomp`` sags; ``qfrc_gravcomp`` equals MuJoCo's ``qfrc_bias`` at rest and Pinocchio's
  ``computeGeneralizedGravity``.
- Drives (``physics.drive_command`` behind ``BatchPhysics``, n = 1): the Jaco2's reference against a
  NumPy reimplementation of the discrete lag and its closed form ``v (1 - exp(-t / tau))``, the measured
  step response, the velocity clip, the timestep against a finer one; the WAM's PD ramp-tracking error
  against its closed form (500 Hz) and a scalar servo model (100 Hz).
- Grasp: a weld carries the bottle at a constant relative pose, slips above ``hold_force_n`` (the bottle
  falls back to the table), and opens with the gripper; a bottle released after a still hold falls
  (it slept while held: the plants wake it); a held bottle pressed into the table slips (the slip
  force is the weld's own, checked against its constraint rows computed apart).
- Contacts: the hand on the table counts when the geometry says it touches; a hold counts nothing; the
  WAM pointer on the board counts as a touch, not a contact.
- Runner: on ``KinematicPhysics`` it reproduces the in-graph kinematic trial; on ``BatchPhysics`` the
  full trial completes and places the bottle within seconds of the kinematic trial's time; a displaced
  bottle fails the grasp; the MJX trial in the graph follows the same joints as MuJoCo C.

Compilation is the cost: every pick-and-place test shares the full-length configuration (1920 filter
periods, float64) and three compilations (the in-graph kinematic trial, the host step without and with
an object); the MJX trial compiles in a subprocess with the XLA:CPU flags that issue 14 uses for MJX
(``bcijax.batch.MJX_CPU_FLAGS``), which halve its compilation.
"""

import copy
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pinocchio as pin
import pytest
from arm_configs import random_configs

from bcijax import documents
from bcijax.batch import MJX_CPU_FLAGS
from bcijax.robots import arm_limits, load_model, model_path
from bcijax.sim import host_physics, host_stepped, physics, pick_place_setup, pick_place_trial, wam_reach

DT_C = 1.0 / 64  # s, the pick-and-place control period
ARMS = ("jaco2", "wam")
WAM_Q = np.array([0.0, 0.3, 0.0, 1.2, 0.0, 0.3, 0.0])  # rad, in front of the board, clear of it
START_Q = {"jaco2": np.asarray(pick_place_setup.START_Q_RAD, float), "wam": np.array(wam_reach.INITIAL_Q_RAD)}


def _config(arm, control_dt_s=DT_C, **kwargs):
    return physics.physics_config(arm, control_dt_s, **kwargs)


def _arm_bodies(model):
    """Body ids of the arm's moving links (the bodies of its hinge joints)."""
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    return sorted(int(model.jnt_bodyid[j]) for j in hinges)


def _arm_contacts(model, data):
    """Contacts that involve an arm link (after mj_forward)."""
    arm = set(_arm_bodies(model))
    return [
        c
        for c in data.contact[: data.ncon]
        if model.geom_bodyid[c.geom1] in arm or model.geom_bodyid[c.geom2] in arm
    ]


def _hold_configs(arm, n, seed):
    """``n`` random configurations 0.1 rad inside the joint ranges, free of arm contacts. (The Jaco2's
    gravity torque, which its caps include, needs at most 22 of its 80 N m in its ranges.)"""
    model, _ = physics.scene(_config(arm))
    data = mujoco.MjData(model)
    limits = arm_limits(load_model(arm))
    lo = np.where(limits.limited, limits.lower_rad + 0.1, -np.inf)
    hi = np.where(limits.limited, limits.upper_rad - 0.1, np.inf)
    out = []
    for q in random_configs(load_model(arm), 400, seed=seed):
        if np.any(q < lo) or np.any(q > hi):
            continue
        data.qpos[:] = model.qpos0
        data.qpos[:7] = q
        mujoco.mj_forward(model, data)
        if _arm_contacts(model, data):
            continue
        out.append(q)
        if len(out) == n:
            return np.array(out)
    raise AssertionError(f"only {len(out)} usable configurations of the {arm}")


def _plant_on(model, config, n, monkeypatch):
    """A BatchPhysics of ``config`` whose simulations run ``model`` (a modified copy of the scene)."""
    layout = physics.scene(config)[1]
    with monkeypatch.context() as patch:
        patch.setattr(physics, "scene", lambda c: (model, layout))
        bp = host_physics.BatchPhysics(config, n)
    assert bp.model is model
    return bp


def _run(bp, qdot, periods, closed=False):
    """``periods`` control periods of ``bp`` with the joint velocities ``qdot`` (n, 7) and the gripper."""
    for _ in range(periods):
        bp.grip(np.full(bp.n, closed))
        bp.step(qdot, bp.config.control_dt_s)


class _Frames:
    """Body and site poses from a state's qpos (a scratch MjData: fresh kinematics, not the batch's
    last-substep ``xpos``)."""

    def __init__(self, config):
        self.model, self.layout = physics.scene(config)
        self.data = mujoco.MjData(self.model)
        self.site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "grasp")

    def at(self, qpos):
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        return self

    def relative(self):
        """The bottle's position (m) and orientation in the hand frame (link7)."""
        lay, d = self.layout, self.data
        inverse, p, q = np.zeros(4), np.zeros(3), np.zeros(4)  # MuJoCo C's quaternion functions
        mujoco.mju_negQuat(inverse, d.xquat[lay.hand_body])
        mujoco.mju_rotVecQuat(p, d.xpos[lay.object_body] - d.xpos[lay.hand_body], inverse)
        mujoco.mju_mulQuat(q, inverse, d.xquat[lay.object_body])
        return p, q

    def cartesian_velocity(self, v_m_s):
        """Joint velocities (7,) that move the grasp site at ``v_m_s`` (3,) without turning it."""
        jp, jr = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, self.data, jp, jr, self.site)
        J = np.vstack([jp[:, :7], jr[:, :7]])
        return np.linalg.pinv(J) @ np.concatenate([v_m_s, np.zeros(3)])


def _quat_angle(a, b):
    return 2 * np.arccos(min(1.0, abs(float(np.dot(a, b)))))


def _tilt(quat):
    """rad, the angle between a body's z axis and the vertical."""
    return float(np.arccos(np.clip(1 - 2 * (quat[1] ** 2 + quat[2] ** 2), -1, 1)))


# ----------------------------------------------------------------------------------------------- scene


@pytest.mark.parametrize("arm", ARMS)
def test_scene_keeps_the_model_files_kinematics(arm):
    """At random configurations every arm body's pose (and the tool sites') equals the model file's;
    the links' masses and inertias too. The scene adds only the bottle's free joint (Jaco2)."""
    model, _ = physics.scene(_config(arm))
    base = load_model(physics.SCENES[arm])
    assert model.nq == base.nq + (7 if arm == "jaco2" else 0)
    bodies = [0, *range(1, _arm_bodies(base)[-1] + 1)]  # world, the arm's base and every link
    assert len(bodies) == 9
    names = [mujoco.mj_id2name(base, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies[1:]]
    assert names == [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies[1:]]
    np.testing.assert_array_equal(model.body_mass[bodies], base.body_mass[bodies])
    np.testing.assert_array_equal(model.body_inertia[bodies], base.body_inertia[bodies])
    sites = [s for s in range(base.nsite) if base.site_bodyid[s] in _arm_bodies(base)]
    assert sites
    d, db = mujoco.MjData(model), mujoco.MjData(base)
    for q in random_configs(base, 20, seed=140):
        d.qpos[:] = model.qpos0
        d.qpos[:7] = q
        db.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        mujoco.mj_kinematics(base, db)
        np.testing.assert_allclose(d.xpos[bodies], db.xpos[bodies], rtol=0, atol=1e-12)
        np.testing.assert_allclose(d.xquat[bodies], db.xquat[bodies], rtol=0, atol=1e-12)
        np.testing.assert_allclose(d.site_xpos[sites], db.site_xpos[sites], rtol=0, atol=1e-12)
    if arm == "jaco2":  # the free bottle starts where the file puts it
        bottle = mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_BODY, "bottle")
        np.testing.assert_allclose(d.xpos[bottle], db.xpos[bottle], rtol=0, atol=1e-12)


@pytest.mark.parametrize("arm", ARMS)
def test_actuator_torque_stays_within_the_model_caps(arm):
    """5 s of velocity steps at the limits (random signs per joint, every 0.625 s) through
    ``drive_command``, |qfrc_actuator| read at every physics step: within the model's torque_nm, and
    the cap is reached. On the Jaco2 that is the whole torque, gravity compensation included; on the
    WAM the PD's output (libbarrett's controller cap), gravity compensation added outside it. The same
    run on a copy without the caps needs > 1.2x the cap on some joint, so the command is violent."""
    config = _config(arm)
    limits = arm_limits(load_model(arm))
    model, _ = physics.scene(config)
    assert np.all(model.jnt_actgravcomp[:7] == (arm == "jaco2"))
    worst = {}
    for capped in (True, False):
        m = copy.deepcopy(model)
        if not capped:
            m.jnt_actfrclimited[:] = 0
            m.actuator_forcelimited[:] = 0
        d = mujoco.MjData(m)
        q0 = START_Q[arm] if arm == "jaco2" else WAM_Q
        d.qpos[:] = m.qpos0
        d.qpos[:7] = q0
        d.ctrl[:] = q0
        mujoco.mj_forward(m, d)
        drive = physics.drive_init(q0.copy())
        rng = np.random.default_rng(141)
        peak = np.zeros(7)
        for k in range(320):
            if k % 40 == 0:
                qdot = rng.choice([-1.0, 1.0], 7) * limits.velocity_rad_s
            drive, ctrl = physics.drive_command(np, config, drive, qdot, config.control_dt_s)
            d.ctrl[:] = ctrl
            for _ in range(config.substeps):
                mujoco.mj_step(m, d)
                peak = np.maximum(peak, np.abs(d.qfrc_actuator[:7]))
        worst[capped] = peak / limits.torque_nm
    assert np.all(worst[True] <= 1 + 1e-12), worst[True]
    assert np.max(worst[True]) >= 1 - 1e-9  # saturated: the cap is what held it
    assert np.max(worst[False]) > 1.2, worst[False]  # measured 3.7 (Jaco2), 248 (WAM)


# ------------------------------------------------------------------------------- gravity compensation


@pytest.mark.parametrize("arm", ARMS)
def test_gravity_compensation_holds_random_configurations(arm, monkeypatch):
    """A zero velocity command holds 6 random configurations for 2 s: drift <= 1e-9 rad (measured 0 to
    rounding). The same model without gravcomp sags by more than 1e-3 rad (measured 6e-3 to 1.8e-2)."""
    config = _config(arm)
    q0 = _hold_configs(arm, 6, seed=142)
    model, _ = physics.scene(config)
    bare = copy.deepcopy(model)
    bare.body_gravcomp[:] = 0
    drift = {}
    for compensated in (True, False):
        bp = _plant_on(model if compensated else bare, config, len(q0), monkeypatch)
        bp.reset(q0)
        _run(bp, np.zeros((len(q0), 7)), 128)
        drift[compensated] = np.abs(bp.position() - q0).max(axis=1)
        if compensated:  # (sagging, the bare arm may reach the floor)
            assert np.all(bp.events().contact_periods == 0)
    assert np.all(drift[True] <= 1e-9), drift[True]
    assert np.all(drift[False] > 1e-3), drift[False]


def test_wam_gravity_compensation_is_outside_the_controller_cap(monkeypatch):
    """A WAM configuration whose shoulder gravity torque exceeds the 20 N m controller cap (44% of the
    joint ranges do) is held (drift <= 1e-9 rad over 1 s): the compensation is added outside the cap.
    A copy with the compensation counted as actuator torque (capped, as on the Jaco2) sags by more
    than 1 cm."""
    config = _config("wam")
    model, _ = physics.scene(config)
    d = mujoco.MjData(model)
    cap = arm_limits(load_model("wam")).torque_nm
    q0 = np.array([0.65, 1.59, 1.54, 0.0, -2.96, 1.2, -2.9])  # the arm stretched out sideways
    d.qpos[:] = q0
    mujoco.mj_forward(model, d)
    assert abs(d.qfrc_gravcomp[1]) > 1.3 * cap[1] and d.ncon == 0
    capped = copy.deepcopy(model)
    capped.jnt_actgravcomp[:] = 1
    drift = {}
    for name, m in (("wam", model), ("capped", capped)):
        bp = _plant_on(m, config, 1, monkeypatch)
        bp.reset(q0)
        _run(bp, np.zeros((1, 7)), 64)
        drift[name] = abs(bp.position()[0, 1] - q0[1])
    assert drift["wam"] <= 1e-9 and drift["capped"] > 1e-2, drift


@pytest.mark.parametrize("arm", ARMS)
def test_gravity_compensation_is_the_gravity_torque(arm):
    """At rest, qfrc_gravcomp equals MuJoCo's qfrc_bias at qvel = 0 and Pinocchio's
    computeGeneralizedGravity on the arm's model file (1e-9 relative). With the servos at their
    reference (ctrl = q) the compensation is the Jaco2's actuator torque (capped) and the WAM's passive
    force (its actuators deliver nothing)."""
    model, _ = physics.scene(_config(arm))
    d = mujoco.MjData(model)
    pmodel = pin.buildModelFromMJCF(str(model_path(arm)))
    pdata = pmodel.createData()
    cap = arm_limits(load_model(arm)).torque_nm
    for q in random_configs(load_model(arm), 10, seed=143):
        d.qpos[:] = model.qpos0
        d.qpos[:7] = q
        d.qvel[:] = 0
        d.ctrl[:] = q
        mujoco.mj_forward(model, d)
        g = d.qfrc_gravcomp[:7]
        scale = np.abs(g).max()
        assert scale > 1.0
        np.testing.assert_allclose(g, d.qfrc_bias[:7], rtol=0, atol=1e-9 * scale)
        g_pin = pin.computeGeneralizedGravity(pmodel, pdata, q)
        np.testing.assert_allclose(g, g_pin, rtol=0, atol=1e-9 * scale)
        if arm == "jaco2":
            np.testing.assert_allclose(d.qfrc_actuator[:7], np.clip(g, -cap, cap), rtol=0, atol=1e-9 * scale)
        else:
            np.testing.assert_array_equal(d.qfrc_actuator[:7], 0.0)
            np.testing.assert_allclose(d.qfrc_passive[:7], g, rtol=0, atol=1e-9 * scale)


# ---------------------------------------------------------------------------------------------- drives


def _reference_filter(config, qdot, q0, periods, dt):
    """The Jaco2's discrete reference, written out: v <- v + (1 - e^(-dt/tau)) (clip(u) - v),
    q <- q + v dt, ctrl = q + kd/kp v. Returns (v, q, ctrl), one row per period."""
    vmax = arm_limits(load_model("jaco2")).velocity_rad_s
    kp, kd = np.asarray(config.jaco2_kp), np.asarray(config.jaco2_kd)
    alpha = 1.0 - np.exp(-dt / config.inner_tau_s)
    v, q = np.zeros(7), q0.copy()
    out = []
    for _ in range(periods):
        v = v + alpha * (np.clip(qdot, -vmax, vmax) - v)
        q = q + v * dt
        out.append((v, q, q + kd / kp * v))
    return [np.array(x) for x in zip(*out, strict=True)]


def _step_response(config, joint, v, periods):
    """A velocity step on ``joint`` from the pick-and-place start, on BatchPhysics (n = 1): the drive's
    (v_ref, q_ref, ctrl) and the measured joint angles, one row per period."""
    q0 = START_Q["jaco2"]
    bp = host_physics.BatchPhysics(config, 1)
    bp.reset(q0)
    qdot = np.zeros((1, 7))
    qdot[0, joint] = v
    rows = []
    for _ in range(periods):
        bp.grip(np.zeros(1, bool))
        bp.step(qdot, config.control_dt_s)
        rows.append(
            (bp.drive.v_ref_rad_s[0], bp.drive.q_ref_rad[0], bp._ctrl[0, :7].copy(), bp.position()[0])
        )
    return q0, qdot[0], [np.array(x) for x in zip(*rows, strict=True)]


def test_jaco2_velocity_step_is_a_first_order_lag():
    """0.2 rad/s on joint 1 at the 64 Hz control period. The drive's reference is the NumPy
    reimplementation (1e-14) and samples the closed form v (1 - exp(-t/tau)) (1e-12). The measured
    joint (the period-mean velocity, dq/dt over each period, at mid-period) at t = tau is within 0.12 v
    of (1 - 1/e) v (measured 0.72 v against 0.632 v: the stiff servo on the period's stepped reference
    leads the lag; tau_eff about 0.04 s), and within 2% of v after 10 tau (measured 1e-5)."""
    config = _config("jaco2")
    tau, dt, v, j = config.inner_tau_s, config.control_dt_s, 0.2, 0
    periods = 64
    q0, qdot, (v_ref, q_ref, ctrl, q) = _step_response(config, j, v, periods)
    mine = _reference_filter(config, qdot, q0, periods, dt)
    for got, want in zip((v_ref, q_ref, ctrl), mine, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-15)
    t = dt * np.arange(1, periods + 1)
    np.testing.assert_allclose(v_ref[:, j], v * (1 - np.exp(-t / tau)), rtol=0, atol=1e-12 * v)
    v_mean = np.diff(np.vstack([q0, q])[:, j]) / dt
    at_tau = np.interp(tau, t - dt / 2, v_mean)
    assert abs(at_tau - (1 - np.exp(-1)) * v) <= 0.12 * v, at_tau / v
    assert np.all(np.abs(v_mean[t >= 10 * tau] - v) <= 0.02 * v)
    # the other joints stay put (the coupling torques are the servos' to reject)
    others = np.delete(np.arange(7), j)
    assert np.abs(q[:, others] - q0[others]).max() < 5e-3


def test_jaco2_velocity_command_is_clipped_at_the_model_limit():
    """Twice the velocity limit on joint 1: the reference saturates at the limit (exactly), and the
    measured period-mean speed stays <= limit + 2% (measured: 1.2% over it, the servo's overshoot as
    the lagged reference arrives; within a period the speed ripples about 5% higher, unseen here)."""
    config = _config("jaco2")
    vmax = arm_limits(load_model("jaco2")).velocity_rad_s
    q0, _, (v_ref, _, _, q) = _step_response(config, 0, 2 * vmax[0], 64)
    assert np.all(np.abs(v_ref) <= vmax + 1e-15)
    np.testing.assert_allclose(v_ref[-1, 0], vmax[0], rtol=1e-6)
    v_mean = np.diff(np.vstack([q0, q])[:, 0]) / config.control_dt_s
    assert v_mean.max() <= vmax[0] * 1.02, v_mean.max() / vmax[0]
    assert v_mean[-1] >= 0.98 * vmax[0]


def test_jaco2_timestep_tracks_a_velocity_step_as_a_finer_one():
    """physics.MAX_TIMESTEP_S: the Jaco2's 3.9 ms (4 substeps of 64 Hz) against 2 ms (8 substeps),
    0.2 rad/s steps on each joint for 1 s: the period-mean velocities differ by <= 0.5% of v in RMS
    (measured 0.22-0.27%) and <= 1.5% at worst (measured 0.65-1.2%, in the first 0.25 s)."""
    coarse, fine = _config("jaco2"), _config("jaco2", max_timestep_s=0.002)
    assert (coarse.substeps, fine.substeps) == (4, 8)
    v = 0.2
    for j in range(7):
        means = []
        for config in (coarse, fine):
            q0, _, (*_, q) = _step_response(config, j, v, 64)
            means.append(np.diff(np.vstack([q0, q])[:, j]) / config.control_dt_s)
        diff = (means[0] - means[1]) / v
        assert np.sqrt(np.mean(diff**2)) <= 5e-3 and np.abs(diff).max() <= 1.5e-2, (j, diff)


def _wam_ramp(config, v, seconds):
    q0 = WAM_Q
    bp = host_physics.BatchPhysics(config, 1)
    bp.reset(q0)
    qdot = np.zeros((1, 7))
    qdot[0, 3] = v
    err = []
    for _ in range(round(seconds / config.control_dt_s)):
        bp.grip(np.zeros(1, bool))
        bp.step(qdot, config.control_dt_s)
        err.append(bp.drive.q_ref_rad[0, 3] - bp.position()[0, 3])
    return q0, np.array(err), bp


def test_wam_pd_tracks_a_ramp_with_its_closed_form_error():
    """0.1 rad/s on joint 4 for 2 s. With velocity feed-forward the PD's steady state needs only the
    joint's viscous damping b: kp (q_ref - q) = b v before each physics step, so at libbarrett's 500 Hz
    (one step per period) the error after the step is b v / kp - v h = -1e-4 rad; measured within 1e-5
    over the second second (6e-6: the other joints' small coupled motion). At the reaching task's
    100 Hz (wam_reach: 5 physics steps per period) the reference steps once per period, and the error
    at the period's end is the periodic steady state of the scalar servo (inertia between the joint's
    M_44 and 1 / (M^-1)_44, the other joints held or free; implicit damping as MuJoCo's implicitfast):
    -4.98e-4 and -4.97e-4 rad; measured -5.03e-4 to -4.93e-4 over the second second, within 1e-5 of
    that band."""
    v = 0.1
    kp, kd = physics.gains(_config("wam"))
    fast = _config("wam", 0.002)
    assert fast.substeps == 1
    model, _ = physics.scene(fast)
    b = float(model.dof_damping[3])
    _, err, bp = _wam_ramp(fast, v, 2.0)
    closed = b * v / kp[3] - v * fast.timestep_s
    assert abs(closed) > 5e-5
    steady = err[len(err) // 2 :]
    assert np.abs(steady - closed).max() <= 1e-5, (steady.min(), steady.max(), closed)
    assert np.all(bp.events().contact_periods == 0)

    slow = _config("wam", float(wam_reach.reach_params().dt_s))
    assert slow.substeps == 5
    q0, err, _ = _wam_ramp(slow, v, 2.0)
    m, _ = physics.scene(slow)
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)  # includes the armature

    def scalar_servo(inertia):
        h, n = slow.timestep_s, slow.substeps
        q = w = q_ref = 0.0
        for _ in range(len(err)):
            q_ref += v * slow.control_dt_s
            c = q_ref + kd[3] / kp[3] * v
            for _ in range(n):
                w += h * (kp[3] * (c - q) - (kd[3] + b) * w) / (inertia + h * (kd[3] + b))
                q += h * w
        return q_ref - q

    held, free = scalar_servo(M[3, 3]), scalar_servo(1.0 / np.linalg.inv(M)[3, 3])
    assert abs(held) > 3 * b * v / kp[3]  # the stepped reference dominates the damping term
    steady = err[len(err) // 2 :]
    lo, hi = min(held, free) - 1e-5, max(held, free) + 1e-5
    assert np.all((steady >= lo) & (steady <= hi)), (steady.min(), steady.max(), held, free)


# ----------------------------------------------------------------------------------------------- grasp


@pytest.fixture(scope="module")
def grasp_q():
    """(7,) rad: the grasp site at the bottle's grasp point in the start's orientation (damped least
    squares on the scene, from the pick-and-place start), free of arm contacts."""
    frames = _Frames(_config("jaco2"))
    m, d, lay = frames.model, frames.data, frames.layout
    qpos = m.qpos0.copy()
    qpos[:7] = START_Q["jaco2"]
    frames.at(qpos)
    R0 = d.site_xmat[frames.site].reshape(3, 3).copy()
    target = d.xpos[lay.object_body].copy()
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for _ in range(200):
        frames.at(qpos)
        R = d.site_xmat[frames.site].reshape(3, 3)
        e = np.concatenate(
            [target - d.site_xpos[frames.site], 0.5 * sum(np.cross(R[:, i], R0[:, i]) for i in range(3))]
        )
        if np.linalg.norm(e) < 1e-10:
            break
        mujoco.mj_jacSite(m, d, jp, jr, frames.site)
        J = np.vstack([jp[:, :7], jr[:, :7]])
        qpos[:7] += J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), np.clip(e, -0.02, 0.02))
    assert np.linalg.norm(e) < 1e-8
    mujoco.mj_forward(m, d)
    assert not _arm_contacts(m, d)
    return qpos[:7].copy()


def _grasp_run(config, grasp_q, schedule):
    """Reset at ``grasp_q``, then per phase ``(periods, closed, v_z)``: the gripper command and a
    vertical grasp-site velocity. Returns the plant and per-period rows (welded, slipped, bottle
    height, hand height, bottle position and orientation in the hand frame, bottle quaternion)."""
    bp = host_physics.BatchPhysics(config, 1)
    bp.reset(grasp_q)
    frames = _Frames(config)
    rows = []
    for periods, closed, vz in schedule:
        for _ in range(periods):
            frames.at(bp._qpos[0])
            qdot = frames.cartesian_velocity(np.array([0.0, 0.0, vz])) if vz else np.zeros(7)
            bp.grip(np.array([closed]))
            bp.step(qdot[None], config.control_dt_s)
            frames.at(bp._qpos[0])
            rel_p, rel_q = frames.relative()
            d, lay = frames.data, frames.layout
            rows.append(
                (
                    bool(bp.grip_state.welded[0]),
                    bool(bp.grip_state.slipped[0]),
                    d.xpos[lay.object_body, 2],
                    d.site_xpos[frames.site, 2],
                    rel_p,
                    rel_q,
                    d.xquat[lay.object_body].copy(),
                )
            )
    return bp, rows


def test_grasp_weld_carries_the_bottle_and_releases_it(grasp_q):
    """Close, lift the hand 9 cm at 5 cm/s, open at the top. While closed the bottle rises with the
    hand: its position in the hand frame stays within 1 mm of the weld's (measured 0.36 mm: the soft
    weld under the bottle's weight) and its orientation within 0.015 rad (measured 7 mrad, a transient
    as the lift starts; 0.2 mrad steady); the weld's relpose is that pose. Opened 9 cm above the table,
    it falls back and stands on the table (height 0.1 m within 1 mm, measured 0.15 mm; tilt < 0.05
    rad). No slip, no arm contact."""
    config = _config("jaco2")
    schedule = [(10, True, 0.0), (120, True, 0.05), (30, False, 0.0), (30, False, 0.0)]
    bp, rows = _grasp_run(config, grasp_q, schedule)
    welded, slipped, z_obj, z_hand, rel_p, rel_q, quat = (list(c) for c in zip(*rows, strict=True))
    z0_obj, z0_hand = z_obj[0], z_hand[0]
    assert all(welded[:130]) and not any(welded[130:]) and not any(slipped)
    ref_p, ref_q = rel_p[0], rel_q[0]
    np.testing.assert_allclose(bp.grip_state.relpose[0, :3], ref_p, rtol=0, atol=1e-3)
    assert max(np.linalg.norm(p - ref_p) for p in rel_p[:130]) <= 1e-3
    assert max(_quat_angle(q, ref_q) for q in rel_q[:130]) <= 1.5e-2
    lift_hand, lift_obj = z_hand[129] - z0_hand, z_obj[129] - z0_obj
    assert lift_hand > 0.085
    assert abs(lift_obj - lift_hand) < 2e-3  # the same rise
    # released: back on the table, upright, and away from the hand
    assert abs(z_obj[-1] - 0.1) < 1e-3
    assert _tilt(quat[-1]) < 0.05
    assert np.linalg.norm(rel_p[-1] - ref_p) > 0.05
    assert not bp.events().slipped[0] and bp.events().contact_periods[0] == 0


def test_grasp_releases_a_bottle_held_still(grasp_q):
    """Lift the bottle 2 cm, hold still for 1 s, open: it falls back to the table. (With sleep off,
    the same schedule drops it: the premise, checked first.)"""
    schedule = [(10, True, 0.0), (40, True, 0.05), (64, True, 0.0), (64, False, 0.0)]
    _, rows = _grasp_run(_config("jaco2", sleep=False), grasp_q, schedule)
    if not (rows[113][2] > 0.12 and abs(rows[-1][2] - 0.1) < 1e-3):
        raise RuntimeError(f"premise: held at {rows[113][2]} m, then at {rows[-1][2]} m without sleep")
    _, rows = _grasp_run(_config("jaco2"), grasp_q, schedule)
    assert not rows[-1][0]  # open
    assert abs(rows[-1][2] - 0.1) < 1e-3, f"the released bottle is still at {rows[-1][2]:.3f} m"


def test_grasp_slips_above_the_hold_force(grasp_q):
    """With hold_force_n = 3.5 N (the bottle weighs 2.94 N) a slow lift (5 cm/s) carries the bottle
    2.6 cm up; a jerk (25 cm/s: about m (g + a) = 4.2 N) breaks the weld in its second period:
    ``slipped`` latches (in events() too), the gripper stays open although closed, and the bottle falls
    back to the table, upright. The same schedule at the default 20 N keeps the bottle (6.9 cm up)."""
    schedule = [(10, True, 0.0), (40, True, 0.05), (12, True, 0.25), (60, True, 0.0)]
    bp, rows = _grasp_run(_config("jaco2", hold_force_n=3.5), grasp_q, schedule)
    welded, slipped, z_obj, *_, quat = (list(c) for c in zip(*rows, strict=True))
    z0 = z_obj[0]
    assert all(welded[:50]) and not any(slipped[:50])
    assert z_obj[49] - z0 > 0.02  # carried
    assert slipped[-1] and not welded[-1] and bool(bp.events().slipped[0])
    first = slipped.index(True)
    assert 50 <= first < 62  # during the jerk
    assert all(slipped[first:])  # latched
    assert abs(z_obj[-1] - 0.1) < 1e-3 and _tilt(quat[-1]) < 0.05
    kept, rows = _grasp_run(_config("jaco2"), grasp_q, schedule)
    assert not kept.events().slipped[0] and rows[-1][0]
    assert rows[-1][2] - z0 > 0.05


def _weld_force(bp, i=0):
    """N, the norm of the grasp weld's own constraint force (its three translational rows) in
    simulation ``i`` of ``bp``: a MjData copy of the state, forward."""
    m = copy.deepcopy(bp.model)
    m.eq_data[:] = bp._eq_data[i]
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.ctrl[:] = bp._qpos[i], bp._qvel[i], bp._ctrl[i]
    d.eq_active[:] = bp._eq_active[i]
    mujoco.mj_forward(m, d)
    rows = np.flatnonzero(
        (d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & (d.efc_id == bp.layout.weld)
    )
    return float(np.linalg.norm(d.efc_force[rows[:3]]))


def test_grasp_slips_when_pressed_into_the_table(grasp_q):
    """The weld's own force (its constraint rows, computed apart) exceeds hold_force_n = 5 N when the
    held bottle is pushed down onto the table (2 cm/s); the module docstring: "broken when the weld's
    force exceeds hold_force_n"."""
    config = _config("jaco2", hold_force_n=5.0)
    bp = host_physics.BatchPhysics(config, 1)
    bp.reset(grasp_q)
    frames = _Frames(config)
    _run(bp, np.zeros((1, 7)), 10, closed=True)
    peak = 0.0
    for _ in range(60):
        frames.at(bp._qpos[0])
        qdot = frames.cartesian_velocity(np.array([0.0, 0.0, -0.02]))
        bp.grip(np.array([True]))
        bp.step(qdot[None], config.control_dt_s)
        if bp.grip_state.welded[0]:
            peak = max(peak, _weld_force(bp))
    if not peak > config.hold_force_n:  # the premise (measured 15 N), not the expected failure
        raise RuntimeError(f"the weld force reached only {peak} N")
    assert bool(bp.events().slipped[0]), f"weld force {peak:.1f} N > {config.hold_force_n} N but no slip"


# -------------------------------------------------------------------------------------------- contacts


def test_hand_on_the_table_is_a_contact_and_a_hold_is_not():
    """The Jaco2 holds its start for 2 s: no contact. Then the grasp site moves down at 10 cm/s: the
    first counted period is the first whose state puts the hand capsule's lowest point at or below the
    table plane (geometry from the scene, computed apart), and the sensor is hand|table."""
    config = _config("jaco2")
    bp = host_physics.BatchPhysics(config, 1)
    bp.reset(START_Q["jaco2"])
    _run(bp, np.zeros((1, 7)), 128)
    assert bp.events().contact_periods[0] == 0 and bp.events().touch_periods[0] == 0
    frames = _Frames(config)
    hand = mujoco.mj_name2id(frames.model, mujoco.mjtObj.mjOBJ_GEOM, "hand")
    radius, half = frames.model.geom_size[hand, :2]

    def lowest():
        d = frames.data
        axis = d.geom_xmat[hand].reshape(3, 3)[:, 2]
        return min(d.geom_xpos[hand, 2] + s * half * axis[2] for s in (-1, 1)) - radius

    heights = []  # the capsule's lowest point after each period
    for _ in range(256):
        frames.at(bp._qpos[0])
        qdot = frames.cartesian_velocity(np.array([0.0, 0.0, -0.1]))
        bp.grip(np.zeros(1, bool))
        bp.step(qdot[None], config.control_dt_s)
        frames.at(bp._qpos[0])
        heights.append(lowest())
        if bp.events().contact_periods[0]:
            break
    found = bp.batch.bind("sensordata")[0, bp.layout.contact_sensors] > 0
    assert [n for n, f in zip(bp.layout.contact_names, found, strict=True) if f] == ["hand|table"]
    # the sensors see the state before a period's last physics step (mj_step: forward, then integrate):
    # the first counted period ends below the plane; the one before ended less than a step's travel
    # (0.1 m/s x 3.9 ms, 0.4 mm; 1 mm allowed) below it, or above
    assert heights[-1] <= 0.0 and heights[-2] > -1e-3, heights[-3:]
    assert len(heights) > 100  # 2.5 s from 0.3 m: not a contact at the start
    assert bp.events().touch_periods[0] == 0


def test_wam_pointer_on_the_board_is_a_touch_not_a_contact():
    """At the seed's initial configuration the pointer's tip is 5 mm into the board's face (geometry
    computed apart): every period counts as a touch, none as a contact."""
    config = _config("wam")
    model, layout = physics.scene(config)
    d = mujoco.MjData(model)
    d.qpos[:] = START_Q["wam"]
    mujoco.mj_kinematics(model, d)
    tip = d.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "pointer")]
    board = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "board")
    face_x = model.geom_pos[board, 0] - model.geom_size[board, 0]
    assert tip[0] > face_x
    bp = host_physics.BatchPhysics(config, 1)
    bp.reset(START_Q["wam"])
    _run(bp, np.zeros((1, 7)), 64)
    assert bp.events().touch_periods[0] == 64
    assert bp.events().contact_periods[0] == 0
    assert list(np.array(layout.contact_names)[layout.touch]) == ["pointer|board"]


# ---------------------------------------------------------------------------------- host-stepped runner

KEY_SEEDS = (5, 6)
DISPLACEMENT_M = np.array([0.05, 0.0, 0.0])


@pytest.fixture(scope="module")
def pick_place():
    """The pick-place document's defaults in float64 with the user's accuracy 0.95: (config, params,
    physics config); 1920 filter periods (120 s)."""
    mapping = documents.to_mapping(documents.defaults("pick-place", "float64"))
    assert mapping["dtype"] == "float64"
    documents.replace_leaf(mapping, "mi.accuracy", 0.95)
    config, params = pick_place_setup.from_document(documents.from_mapping(mapping), "cascade", False)
    assert params.mi.dt_s.dtype == jnp.float64 and config.n_filter_steps == 1920
    pc = physics.physics_config("jaco2", float(params.mi.dt_s) / config.control_per_filter)
    return config, params, pc


@pytest.fixture(scope="module")
def kinematic_runs(pick_place):
    """The in-graph kinematic trials and the host-stepped ones on KinematicPhysics, keys 5 and 6."""
    config, params, _ = pick_place
    keys = jnp.stack([jax.random.PRNGKey(s) for s in KEY_SEEDS])
    in_graph = pick_place_trial.run_trials(config, params, keys)
    host = host_stepped.run_pick_place(config, params, keys, host_physics.KinematicPhysics(len(KEY_SEEDS)))
    return in_graph, host


class _Displaced(host_physics.BatchPhysics):
    """BatchPhysics that moves the bottle of simulation 1 by DISPLACEMENT_M after every reset
    (run_pick_place resets the plant itself)."""

    def reset(self, q0_rad):
        super().reset(q0_rad)
        a = self.layout.object_qpos
        self._qpos[1, a : a + 3] += DISPLACEMENT_M
        self.batch.forward()


@pytest.fixture(scope="module")
def physics_run(pick_place):
    """Key 5 twice on BatchPhysics: simulation 0 as the scene is, simulation 1 with the bottle moved;
    with the joint log (the joints at the start of every control step)."""
    config, params, pc = pick_place
    plant = _Displaced(pc, 2)
    keys = jnp.stack([jax.random.PRNGKey(5)] * 2)
    result, joints = host_stepped.run_pick_place(config, params, keys, plant, joints=True)
    return result, plant, joints


DISCRETE = (
    "completed",
    "time_s",
    "failed_grasp",
    "safety_violated",
    "tasks_done",
    "aborts",
    "switches",
    "commands",
    "wrong_commands",
    "arm_contact",
    "object_lost",
)


def test_host_stepped_kinematic_reproduces_the_in_graph_trial(kinematic_runs):
    """Float64, 2 trials of 120 s: every discrete field (and the completion time, a count of periods)
    equal, the set-task minima within 1e-9."""
    in_graph, host = kinematic_runs
    for name in DISCRETE:
        np.testing.assert_array_equal(getattr(host, name), getattr(in_graph, name), err_msg=name)
    for name in ("min_joint_margin_rad", "min_table_clearance_m"):
        np.testing.assert_allclose(getattr(host, name), getattr(in_graph, name), rtol=0, atol=1e-9)
    assert in_graph.completed[0] and in_graph.tasks_done[0] == 4  # key 5: the whole task


def test_host_stepped_physics_trial_completes_and_places_the_bottle(pick_place, kinematic_runs, physics_run):
    """Key 5 on MuJoCo C: completed, the bottle placed (not lost, standing within place_tol_m of the
    last target, checked on the final pose apart from finish()), no arm contact, no slip; completion
    within 3 s of the kinematic trial's (measured 92.47 s against 92.59 s)."""
    config, params, _ = pick_place
    result, plant, _ = physics_run
    kinematic = kinematic_runs[0]
    assert result.completed[0] and result.tasks_done[0] == 4
    assert not result.object_lost[0] and not result.arm_contact[0] and not result.safety_violated[0]
    assert not result.failed_grasp[0] and not plant.events().slipped[0]
    assert abs(result.time_s[0] - kinematic.time_s[0]) <= 3.0, (result.time_s[0], kinematic.time_s[0])
    p, quat = plant.object_pose()
    target = np.asarray(params.tasks.target_m[-1])
    assert np.linalg.norm(p[0, :2] - target[:2]) <= config.place_tol_m
    assert _tilt(quat[0]) <= config.upright_tol_rad
    assert abs(p[0, 2] - 0.1) < 2e-3  # on the table


def test_host_stepped_displaced_bottle_fails_the_grasp(pick_place, physics_run):
    """The same key with the bottle 5 cm away from where the task expects it: the grasp fails."""
    result = physics_run[0]
    assert result.failed_grasp[1] and not result.completed[1] and result.tasks_done[1] == 0
    assert not result.failed_grasp[0]


MJX_SCRIPT = textwrap.dedent(
    """
    import dataclasses, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    from bcijax import documents
    from bcijax.sim import physics, pick_place_setup, pick_place_trial
    from bcijax.sim.mjx_plant import mjx_plant

    mapping = documents.to_mapping(documents.defaults("pick-place", "float64"))
    documents.replace_leaf(mapping, "mi.accuracy", 0.95)
    config, params = pick_place_setup.from_document(documents.from_mapping(mapping), "cascade", False)
    pc = physics.physics_config("jaco2", float(params.mi.dt_s) / config.control_per_filter)
    config = dataclasses.replace(config, n_filter_steps=int(sys.argv[2]), plant=mjx_plant(pc))
    result, joints = jax.jit(lambda p, k: pick_place_trial.trial_joints(config, p, k))(
        params, jax.random.PRNGKey(5)
    )
    np.savez(sys.argv[1], q=np.asarray(joints.q_rad), qdot=np.asarray(joints.qdot_rad_s),
             contact=np.asarray(result.arm_contact), dtype=str(joints.q_rad.dtype))
    """
)
MJX_FILTER_STEPS = 32  # 2 s


def test_mjx_trial_follows_the_host_stepped_joints(tmp_path, pick_place, physics_run):
    """The first 2 s (32 filter periods, 128 control steps) of key 5 with ``mjx_plant`` in the graph
    (``trial_joints``: the joints at the start of every control step) against the host-stepped run on
    MuJoCo C (its joint log's first 128 steps; the trial's keys do not depend on its length): within 1e-9 rad
    (measured 2e-15). The MJX trial compiles in a subprocess with MJX_CPU_FLAGS (about 1.7 min
    instead of 3.9 on this 2-core machine)."""
    out = tmp_path / "mjx.npz"
    flags = os.environ.get("XLA_FLAGS", "").split()
    env = dict(os.environ, XLA_FLAGS=" ".join([*flags, *(f for f in MJX_CPU_FLAGS if f not in flags)]))
    done = subprocess.run(
        [sys.executable, "-c", MJX_SCRIPT, str(out), str(MJX_FILTER_STEPS)],
        env=env,
        capture_output=True,
        text=True,
        timeout=1500,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    mjx = np.load(out)
    assert str(mjx["dtype"]) == "float64"
    joints = physics_run[2]
    n = MJX_FILTER_STEPS * pick_place[0].control_per_filter
    host_q = joints.q_rad[0, :n]  # the joints at the start of each of the first n control steps
    assert mjx["q"].shape == host_q.shape == (n, 7)
    assert np.abs(host_q[-1] - host_q[0]).max() > 0.05  # the arm moved
    np.testing.assert_allclose(mjx["q"], host_q, rtol=0, atol=1e-9)
    assert not mjx["contact"]
