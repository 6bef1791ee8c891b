"""The JAX gravity model against Pinocchio and MuJoCo C, and the WAM's 500 Hz torque servo against a
hand computation of its law and in closed loop on MuJoCo C physics of the WAM (issue 15, section 3).

The closed-loop stand-in for ``WamCan`` steps MuJoCo C (timestep 2 ms) with actuation disabled: the
servo's torques are the only ones applied (``qfrc_applied``), so the arm holds only if the servo's
gravity compensation and PD are right.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pinocchio as pin
import pytest
from arm_configs import random_configs

from bcijax.compilation import CompileClock
from bcijax.errors import InvalidParameter
from bcijax.hardware.driver import DriverError
from bcijax.hardware.wam.servo import WAM_VELOCITY_FILTER_OMEGA_RAD_S, TorqueServo
from bcijax.robots import arm_limits, load_model, model_path
from bcijax.robots.gravity import gravity_model, gravity_torque
from bcijax.sim.physics import WAM_KD, WAM_KP

N_CONFIGS = 20
F32_REL = 1e-5  # float32 bound, relative to max |g| (measured about 1e-7)
DT = 0.002


def _mujoco_gravity(model, data, q):
    data.qpos[:] = q
    data.qvel[:] = 0
    mujoco.mj_forward(model, data)
    return data.qfrc_bias.copy()


_batched = jax.jit(jax.vmap(gravity_torque, in_axes=(None, 0)))


@pytest.mark.parametrize("arm", ["wam", "jaco2"])
def test_gravity_torque_equals_pinocchio_and_mujoco(arm):
    model = load_model(arm)
    data = mujoco.MjData(model)
    pmodel = pin.buildModelFromMJCF(str(model_path(arm)))
    pdata = pmodel.createData()
    gm = gravity_model(model)
    qs = random_configs(model, N_CONFIGS, seed=150)
    g64 = np.asarray(_batched(gm, jnp.asarray(qs, jnp.float64)))
    g32 = _batched(gm, jnp.asarray(qs, jnp.float32))
    assert g32.dtype == jnp.float32
    zero = np.zeros(model.nv)
    for q, a64, a32 in zip(qs, g64, np.asarray(g32), strict=True):
        g_mj = _mujoco_gravity(model, data, q)
        g_pin = pin.rnea(pmodel, pdata, q, zero, zero).copy()
        scale = np.abs(g_mj).max()
        assert scale > 1.0  # N m: not a check of zeros
        assert np.abs(a64 - g_mj).max() / scale <= 1e-9
        assert np.abs(a64 - g_pin).max() / scale <= 1e-9
        assert np.abs(a32 - g_mj).max() / scale <= F32_REL
    # one configuration at a time (no vmap) gives the same numbers
    np.testing.assert_allclose(np.asarray(gravity_torque(gm, qs[0])), g64[0], rtol=1e-12, atol=1e-12)


def test_gravity_masses_are_traced_leaves():
    """A 1.5 kg payload on link 7 (mass and centre of mass changed as array leaves, no recompilation)."""
    model = load_model("wam")
    gm = gravity_model(model)
    heavy = load_model("wam")
    b = mujoco.mj_name2id(heavy, mujoco.mjtObj.mjOBJ_BODY, "link7")
    heavy.body_mass[b] += 1.5
    heavy.body_ipos[b] += [0.0, 0.0, 0.05]
    gm_heavy = gm._replace(
        body_mass_kg=jnp.asarray(heavy.body_mass), body_com_body_m=jnp.asarray(heavy.body_ipos)
    )
    data = mujoco.MjData(heavy)
    qs = random_configs(model, N_CONFIGS, seed=151)
    got = np.asarray(_batched(gm_heavy, jnp.asarray(qs)))
    light = np.asarray(_batched(gm, jnp.asarray(qs)))
    for q, g, g0 in zip(qs, got, light, strict=True):
        g_mj = _mujoco_gravity(heavy, data, q)
        assert np.abs(g - g_mj).max() <= 1e-9 * np.abs(g_mj).max()
        assert np.abs(g - g0).max() > 0.1  # N m: the payload is felt


def test_gravity_rejects_bad_shapes():
    gm = gravity_model(load_model("wam"))
    with pytest.raises(InvalidParameter, match="q_rad"):
        gravity_torque(gm, jnp.zeros(6))


# --- the servo -------------------------------------------------------------------------------------


class ScriptedCan:
    """A WamCan stand-in that replays (q, t) readings and records what the servo sends."""

    def __init__(self, readings):
        self.readings = list(readings)
        self.fault = None
        self.sent, self.idles, self.closed = [], 0, False

    def open(self, timeout_s):
        assert timeout_s > 0
        return self.readings[0][0]

    def positions(self):
        q, t = self.readings.pop(0)
        return np.array(q, float), t

    def send_torques(self, tau_nm):
        self.sent.append(np.array(tau_nm, float))

    def idle(self):
        self.idles += 1

    def close(self):
        self.closed = True


class MujocoWam:
    """A WamCan stand-in on MuJoCo C: each send_torques applies the torques for one 2 ms step."""

    def __init__(self, q0, qdot0=None):
        self.model = load_model("wam")
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ACTUATION
        assert self.model.opt.timestep == DT
        self.data = mujoco.MjData(self.model)
        self.q0 = np.asarray(q0, float)
        self.qdot0 = np.zeros(7) if qdot0 is None else np.asarray(qdot0, float)
        self.fault = None
        self.nan = False
        self.sends, self.idles = 0, 0

    def open(self, timeout_s):
        self.data.qpos[:] = self.q0
        self.data.qvel[:] = self.qdot0
        mujoco.mj_forward(self.model, self.data)
        return self.data.qpos.copy()

    def positions(self):
        q = self.data.qpos.copy()
        if self.nan:
            q[3] = np.nan
        return q, float(self.data.time)

    def send_torques(self, tau_nm):
        self.sends += 1
        self.data.qfrc_applied[:] = tau_nm
        mujoco.mj_step(self.model, self.data)

    def idle(self):
        self.idles += 1
        self.data.qfrc_applied[:] = 0

    def close(self):
        pass


@pytest.fixture(scope="module")
def wam():
    model = load_model("wam")
    return model, mujoco.MjData(model), arm_limits(model)


def _hand_law(q_ref, q, qdot_cmd, qdot_est, g, torque_nm):
    pd = np.asarray(WAM_KP) * (q_ref - q) + np.asarray(WAM_KD) * (qdot_cmd - qdot_est)
    return np.clip(pd, -torque_nm, torque_nm) + g


def test_torque_equals_the_hand_computed_law(wam):
    model, data, limits = wam
    q0 = np.array([0.1, -0.4, 0.2, 1.2, -0.3, 0.4, 0.1])
    q1 = q0 + np.array([1e-4, -2e-4, 3e-4, 1e-4, -1e-4, 2e-4, -3e-4])
    q2 = q1 + np.array([2e-4, -1e-4, 1e-4, 2e-4, 1e-4, -2e-4, 1e-4])
    can = ScriptedCan([(q0, 10.0), (q1, 10.002), (q2, 10.0045)])
    servo = TorqueServo(can, model)
    assert servo.name == "wam" and servo.period_s == DT
    state = servo.open()
    np.testing.assert_array_equal(state.q_rad, q0)
    assert state.fault is None
    np.testing.assert_allclose(can.sent[0], _mujoco_gravity(model, data, q0), rtol=1e-9)  # held at once
    w = WAM_VELOCITY_FILTER_OMEGA_RAD_S
    qdot_cmd = np.array([0.1, -0.2, 0.3, 0.0, 0.05, -0.1, 0.2])
    q_ref, qdot_est, q_prev = q0.copy(), np.zeros(7), q0
    for q, dt in ((q1, 0.002), (q2, 0.0025)):  # the second period is late: the filter uses dt
        state = servo.read()
        qdot_est = (qdot_est + w * dt * (q - q_prev) / dt) / (1 + w * dt)
        q_prev = q
        np.testing.assert_allclose(state.qdot_rad_s, qdot_est, rtol=1e-12)
        servo.command(qdot_cmd)
        q_ref = q_ref + qdot_cmd * DT
        expected = _hand_law(q_ref, q, qdot_cmd, qdot_est, _mujoco_gravity(model, data, q), limits.torque_nm)
        np.testing.assert_allclose(can.sent[-1], expected, rtol=1e-9, atol=1e-9)
    assert len(can.sent) == 3 and can.idles == 0
    servo.close()
    assert can.idles == 1 and can.closed


def test_pd_is_clipped_before_gravity_is_added(wam):
    model, data, limits = wam
    q0 = np.array([0.0, 1.3, 0.0, 0.2, 0.0, 0.0, 0.0])  # arm reaching out: |g_2| > the 20 N m cap
    q1 = q0 + np.array([0.3, 0.3, 0.3, -0.3, 0.3, -0.3, 0.9])  # far from q_ref: every PD term saturates
    can = ScriptedCan([(q0, 0.0), (q1, 0.002)])
    servo = TorqueServo(can, model)
    servo.open()
    servo.read()
    servo.command(np.zeros(7))
    g = _mujoco_gravity(model, data, q1)
    assert abs(g[1]) > limits.torque_nm[1]
    tau = can.sent[-1]
    sign = -np.sign(q1 - q0)
    np.testing.assert_allclose(tau - g, sign * limits.torque_nm, rtol=1e-12)
    assert abs(tau[1]) > limits.torque_nm[1] + 10  # the shoulder gets the cap plus its gravity torque


def test_reference_stays_in_the_joint_range(wam):
    model, _, limits = wam
    q0 = np.array([0.0, 0.0, 0.0, 3.14, 0.0, 0.0, 2.99])  # libbarrett's J4 home, beyond the model's 3.1
    assert q0[3] > limits.upper_rad[3]
    can = ScriptedCan([(q0, 0.002 * k) for k in range(12)])
    servo = TorqueServo(can, model)
    servo.open()
    up = np.full(7, 2.0)
    for _ in range(5):
        servo.read()
        servo.command(up * 10)  # also clipped to the velocity limit, 2 rad/s
    np.testing.assert_allclose(servo.q_ref_rad[:3], 5 * 2.0 * DT, rtol=1e-12)  # 2 rad/s, not 20
    assert servo.q_ref_rad[3] == q0[3]  # outside the range: never further out, no jump inwards
    assert servo.q_ref_rad[6] == limits.upper_rad[6]
    servo.read()
    servo.command(-up)
    assert servo.q_ref_rad[3] == pytest.approx(q0[3] - 2.0 * DT)
    with pytest.raises(InvalidParameter, match="qdot_rad_s"):
        servo.command(np.array([0, 0, np.nan, 0, 0, 0, 0]))
    with pytest.raises(InvalidParameter, match="qdot_rad_s"):
        servo.command(np.zeros(6))
    assert len(can.sent) == 7  # open's hold and 6 commands: nothing sent for the bad ones


def test_bad_construction_and_use():
    with pytest.raises(InvalidParameter, match="kp_nm_rad"):
        TorqueServo(ScriptedCan([]), kp_nm_rad=[1.0] * 6)
    with pytest.raises(InvalidParameter, match="kd_nm_s_rad"):
        TorqueServo(ScriptedCan([]), kd_nm_s_rad=[-1.0] * 7)
    servo = TorqueServo(ScriptedCan([(np.full(7, np.nan), 0.0)]))
    with pytest.raises(DriverError, match=r"open\(\) first"):
        servo.command(np.zeros(7))
    with pytest.raises(DriverError, match="finite"):
        servo.open()


def _run(servo, n, qdot_cmd):
    qs = []
    for _ in range(n):
        state = servo.read()
        if state.fault is not None:
            break
        servo.command(qdot_cmd)
        qs.append(state.q_rad)
    return np.array(qs)


Q0 = np.array([0.3, 0.8, -0.4, 1.6, 0.5, -0.6, 0.4])


def test_closed_loop_holds_under_gravity_without_compiling():
    # the arm is moving (0.3 rad/s on every joint) when the servo takes over: it must stop it and hold
    can = MujocoWam(Q0, qdot0=np.full(7, 0.3))
    servo = TorqueServo(can)
    servo.open()
    clock = CompileClock()
    qs = _run(servo, 500, np.zeros(7))  # 1 s
    assert clock.compilations == 0 and clock.seconds == 0.0  # nothing traced or compiled in the loop
    assert isinstance(servo.gravity_compiled, jax.stages.Compiled)
    assert len(qs) == 500 and can.sends == 501  # open's hold, then one per period
    assert np.abs(qs[:10] - Q0).max() > 1e-3  # the disturbance is felt
    assert np.abs(qs[250:] - Q0).max() < 1e-2  # and gone after 0.5 s
    assert np.abs(can.data.qpos - Q0).max() < 1e-3
    # the same servo with a massless gravity model lets the arm sag: gravity compensation is what holds it
    can_off = MujocoWam(Q0)
    gm = gravity_model(can_off.model)
    off = TorqueServo(can_off, gravity=gm._replace(body_mass_kg=jnp.zeros_like(gm.body_mass_kg)))
    off.open()
    _run(off, 500, np.zeros(7))
    assert np.abs(can_off.data.qpos - Q0).max() > 1e-2


def test_closed_loop_tracks_a_velocity_command_then_stops():
    can = MujocoWam(Q0)
    servo = TorqueServo(can)
    servo.open()
    qdot = np.array([0.3, -0.2, 0.25, -0.3, 0.4, 0.3, -0.4])
    qs = _run(servo, 250, qdot)  # 0.5 s
    t = np.arange(250) * DT
    err = np.abs(qs - (Q0 + np.outer(t, qdot))).max(axis=0)
    # a PD without integral action lags by b |qdot| / kp under the joints' viscous damping b (the
    # model's dof_damping; 25 mrad on the wrist's J7, kp 8), plus a transient that has not died out
    lag = can.model.dof_damping * np.abs(qdot) / np.asarray(WAM_KP)
    assert np.all(err < lag + 1.5e-2), (err, lag)
    assert np.all(err[:6] < 1.5e-2)
    np.testing.assert_allclose(servo.q_ref_rad, Q0 + 250 * DT * qdot, rtol=1e-12)
    servo.stop()
    q_stop = servo.q_rad.copy()
    np.testing.assert_array_equal(servo.q_ref_rad, q_stop)
    qs = _run(servo, 250, np.zeros(7))
    assert np.abs(qs[-1] - q_stop).max() < 2e-2
    assert np.abs(qs[-1] - qs[-50]).max() < 5e-3  # settling (the wrist's J7 rings longest)


@pytest.mark.parametrize("how", ["driver fault", "fault while reading", "nan reading", "send raises"])
def test_fault_stops_torques(how):
    can = MujocoWam(Q0)
    servo = TorqueServo(can)
    servo.open()
    _run(servo, 20, np.zeros(7))
    assert can.sends == 21 and servo.read().fault is None
    if how == "driver fault":
        can.fault = "safety puck: velocity fault"
    elif how == "fault while reading":
        positions = can.positions

        def faulting():
            can.fault = "no reply within 0.05 s from pucks [3]"
            return positions()  # WamCan returns the last good angles with its fault set

        can.positions = faulting
    elif how == "nan reading":
        can.nan = True
    else:

        def broken(tau_nm):
            raise OSError("bus off")

        can.send_torques = broken
        servo.command(np.zeros(7))
    state = servo.read()
    assert state.fault is not None and can.idles == 1
    sends = can.sends
    servo.command(np.zeros(7))
    servo.stop()
    assert servo.read().fault == state.fault
    assert can.sends == sends and can.idles == 1  # no torque after the fault, idled once


def test_holds_on_the_simulated_can_bus():
    """End to end: the servo on the real low-level driver (WamCan) and the puck emulator (MuJoCo C)."""
    import can

    from bcijax.hardware.wam import WamCan, WamEmulator

    emu = WamEmulator("wam-servo-test", q0_rad=Q0).start()
    bus = can.Bus(interface="virtual", channel="wam-servo-test")
    try:
        servo = TorqueServo(WamCan(bus, reply_timeout_s=0.05, wake_wait_s=0.0))
        servo.open()
        qs = _run(servo, 250, np.zeros(7))  # 0.5 s simulated
        assert len(qs) == 250 and servo.read().fault is None
        assert np.abs(emu.q_rad - Q0).max() < 1e-2  # measured: 3e-4 rad (counts and current quantised)
        servo.stop()
        servo.close()
    finally:
        emu.stop()
        bus.shutdown()
