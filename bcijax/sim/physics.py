"""Physics scenes of both arms: the model files plus actuators, gravity compensation, a free object, a
grasp weld and contact sensors, built with ``mujoco.MjSpec`` (the model files stay the one source of
truth: nothing here moves a body, a joint or a geom).

Both arms are driven the same way, from the IK's joint-velocity command ``qdot_cmd`` at the control
period ``dt_c`` (:func:`drive_command`): the command, limited to the model's velocity limits, becomes
an integrated joint reference, which a joint-space PD tracks at the physics rate, plus gravity
compensation from the model::

    v_ref <- v_ref + (1 - exp(-dt_c / tau)) (clip(qdot_cmd, -vmax, vmax) - v_ref)   (first-order lag)
    q_ref <- q_ref + v_ref dt_c
    Jaco2:  torque = clip(kp (q_ref - q) + kd (v_ref - qdot) + g(q), -torque_max, torque_max)
    WAM:    torque = clip(kp (q_ref - q) + kd (v_ref - qdot), -torque_max, torque_max) + g(q)

``vmax`` is the model's velocity limit (the velocity actuators' ``ctrlrange`` in the model file),
``torque_max`` its torque limit (``actuatorfrcrange``), ``g(q)`` the model's gravity torque (MuJoCo
``gravcomp``; tests/test_gravity.py checks it against Pinocchio's RNEA). The Jaco2's limits are its
actuators' effort limits, which bound the whole torque (gravity compensation counted as actuator
torque); the WAM's are the caps of libbarrett's joint controllers (``control_signal_limit``), which
bound the controller's output, to which libbarrett's gravity compensation is added. MuJoCo evaluates
the PD as a ``general`` actuator ``kp ctrl - kp q - kd qdot`` with ``ctrl = q_ref + kd/kp v_ref``.

- **Jaco2** (scene ``jaco2_table``): Kinova's inner loop as a first-order response of time constant
  ``tau`` = :attr:`PhysicsConfig.inner_tau_s` (0.05 s) behind stiff joint servos
  (:attr:`PhysicsConfig.jaco2_kp`, ``jaco2_kd``). All three are estimates: Kinova publishes neither
  the response of its velocity mode nor its gains. The servo's integrated reference gives zero
  steady-state velocity error under a load (a held bottle), as the arm's own position loops do.
- **WAM** (scene ``wam_board``): no lag (``tau`` unused: libbarrett's PD acts on the reference
  directly), the PD at 500 Hz (timestep 2 ms) with libbarrett's ``joint_position_control`` gains of
  ``wam7w.conf`` (kp 900, 2500, 600, 500, 50, 50, 8; kd 10, 20, 5, 2, 0.5, 0.5, 0.05; its ki is not
  modelled) and the model's torque caps.

**Objects and contacts.** The Jaco2 scene's bottle gets a free joint (it stands on the table, and can
be knocked over); the hand's own capsule does not collide with it (the open fingers straddle the
bottle; the capsule is the closed hand's envelope), every other arm geom does. Grasping is a weld
between the hand (``link7``) and the bottle, activated by the gripper command with the relative pose of
that instant (:func:`grip_update`), and broken when the weld's force exceeds
:attr:`PhysicsConfig.hold_force_n` (the object slips out of the hand: a failure). Contact sensors count
contacts between every moving arm geom and each obstacle (table; board and floor), once per control
period: any is a safety failure, except the WAM pointer touching the board (:attr:`SceneLayout.touch`).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import mujoco
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.ik import quaternion
from bcijax.robots import arm_limits, load_model, model_path

#: The scene of each arm.
SCENES = {"jaco2": "jaco2_table", "wam": "wam_board"}
#: Obstacles whose contact with the arm is a safety failure, per arm.
OBSTACLES = {"jaco2": ("table",), "wam": ("board", "floor")}
#: (arm geom, obstacle) pairs whose contact is the task, not a failure.
TOUCH = {"wam": (("pointer", "board"),)}

#: libbarrett config/wam7w.conf, joint_position_control.
WAM_KP = (900.0, 2500.0, 600.0, 500.0, 50.0, 50.0, 8.0)
WAM_KD = (10.0, 20.0, 5.0, 2.0, 0.5, 0.5, 0.05)
#: Jaco2 joint servos (estimates): about 25-45 rad/s and damping ratio 0.7-0.8 on the shoulder and
#: elbow joints (0.5-1.5 kg m^2 about them), 50-100 rad/s on the wrist (0.01-0.05 kg m^2).
JACO2_KP = (1000.0, 1000.0, 1000.0, 1000.0, 100.0, 100.0, 100.0)
JACO2_KD = (50.0, 50.0, 50.0, 50.0, 2.0, 2.0, 2.0)


@dataclasses.dataclass(frozen=True)
class PhysicsConfig:
    """Static choices of a physics scene (hashable: a model is compiled once per config)."""

    arm: str  # "jaco2" or "wam"
    control_dt_s: float  # s, the control period (the IK's)
    substeps: int  # physics steps per control period: timestep = control_dt_s / substeps
    inner_tau_s: float = 0.05  # s, Jaco2 velocity-loop time constant (estimate)
    jaco2_kp: tuple[float, ...] = JACO2_KP  # N m/rad (estimate)
    jaco2_kd: tuple[float, ...] = JACO2_KD  # N m s/rad (estimate)
    wam_kp: tuple[float, ...] = WAM_KP  # N m/rad
    wam_kd: tuple[float, ...] = WAM_KD  # N m s/rad
    hold_force_n: float = 20.0  # N, grip force beyond which a held object slips (estimate)
    sleep: bool = True  # MuJoCo C: bodies at rest sleep (the standing bottle costs nothing until touched)

    def __post_init__(self):
        if self.arm not in SCENES:
            raise InvalidParameter("arm", self.arm, f"must be one of {sorted(SCENES)}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise InvalidParameter("substeps", self.substeps, "must be a positive integer")
        for name in ("control_dt_s", "inner_tau_s", "hold_force_n"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InvalidParameter(name, value, "must be finite and > 0")
        for name in ("jaco2_kp", "jaco2_kd", "wam_kp", "wam_kd"):
            value = np.asarray(getattr(self, name), float)
            if value.shape != (7,) or not np.all(np.isfinite(value) & (value > 0)):
                raise InvalidParameter(name, getattr(self, name), "must be 7 finite gains > 0")

    @property
    def timestep_s(self) -> float:
        return self.control_dt_s / self.substeps


#: Largest physics timestep per arm, s: the WAM's PD runs at 500 Hz (libbarrett's control rate); the
#: Jaco2's velocity servo is integrated implicitly, and 4 ms (4 substeps of the 64 Hz control period)
#: tracks a velocity step within 0.5% of 2 ms (tests/test_physics.py).
MAX_TIMESTEP_S = {"jaco2": 0.004, "wam": 0.002}


def physics_config(
    arm: str, control_dt_s: float, max_timestep_s: float | None = None, **kwargs
) -> PhysicsConfig:
    """A :class:`PhysicsConfig` with the fewest substeps whose timestep is at most ``max_timestep_s``
    (default :data:`MAX_TIMESTEP_S` of the arm)."""
    if arm not in MAX_TIMESTEP_S:
        raise InvalidParameter("arm", arm, f"must be one of {sorted(MAX_TIMESTEP_S)}")
    max_timestep_s = MAX_TIMESTEP_S[arm] if max_timestep_s is None else max_timestep_s
    substeps = max(1, int(np.ceil(control_dt_s / max_timestep_s - 1e-9)))
    return PhysicsConfig(arm=arm, control_dt_s=float(control_dt_s), substeps=substeps, **kwargs)


class SceneLayout(NamedTuple):
    """Where things are in a physics scene's arrays (NumPy ints; static)."""

    nv_arm: int  # arm joints: qpos[:nv_arm], qvel[:nv_arm], ctrl[:nv_arm]
    hand_body: int  # the body the weld holds an object to (-1: no object)
    object_body: int  # the free object (-1: none)
    object_qpos: int  # qpos address of its free joint (7 entries), -1: none
    object_dof: int  # dof address of its free joint (6 entries), -1: none
    weld: int  # equality id of the grasp weld, -1: none
    contact_sensors: np.ndarray  # (S,) int, sensordata address of each (obstacle, arm geom) "found" count
    contact_names: tuple[str, ...]  # "arm geom|obstacle" per sensor
    touch: np.ndarray  # (S,) bool, contact that is the task (pointer on the board), not a failure
    object_contact_force: int = -1  # sensordata address of the net contact force on the object (3,),
    # world frame, minus sign (MuJoCo C scenes only: MJX has no net-force contact sensor), -1: none


def _arm_geoms(m: mujoco.MjModel) -> list[int]:
    """Collidable geoms of the arm's subtree (the root body of the first joint) that move with a joint."""
    root = int(m.body_rootid[m.jnt_bodyid[0]])

    def moves(body: int) -> bool:
        while body > 0:
            if m.body_jntnum[body] > 0:
                return True
            body = int(m.body_parentid[body])
        return False

    return [
        g
        for g in range(m.ngeom)
        if m.body_rootid[m.geom_bodyid[g]] == root
        and moves(int(m.geom_bodyid[g]))
        and (m.geom_contype[g] or m.geom_conaffinity[g])
    ]


@functools.lru_cache(maxsize=8)
def _compiled(config: PhysicsConfig, for_mjx: bool = False) -> tuple[mujoco.MjModel, SceneLayout]:
    spec = mujoco.MjSpec.from_file(str(model_path(SCENES[config.arm])))
    spec.option.timestep = config.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    if config.sleep and not for_mjx:
        spec.option.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
    joints = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_HINGE]
    if len(joints) != 7 or len(spec.actuators) != 7:
        raise InvalidParameter("arm", config.arm, "the physics scenes expect 7 hinge joints and 7 actuators")
    arm_bodies = {j.parent.name for j in joints}
    for body in spec.bodies:
        if body.name in arm_bodies:
            body.gravcomp = 1.0
    for joint in joints:
        # the Jaco2's torque limits bound what its actuators deliver, gravity compensation included; the
        # WAM's caps are those of libbarrett's joint controllers, whose output the gravity torque is
        # added to (libbarrett's gravityCompensate), so its gravity compensation is not capped
        joint.actgravcomp = config.arm == "jaco2"
    kp, kd = gains(config)
    caps = arm_limits(load_model(config.arm)).torque_nm
    for i, act in enumerate(spec.actuators):
        act.dyntype = mujoco.mjtDyn.mjDYN_NONE
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.gainprm = np.zeros_like(act.gainprm)
        act.biasprm = np.zeros_like(act.biasprm)
        act.gainprm[0] = kp[i]
        act.biasprm[1] = -kp[i]
        act.biasprm[2] = -kd[i]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE  # ctrl is a position: drive_command limits speed
        if (
            config.arm == "wam"
        ):  # the controller's output cap, control_signal_limit (the model's torque limit)
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-caps[i], caps[i]]
    has_object = config.arm == "jaco2"
    if has_object:
        # the table top (z = 0) as a plane: the same surface where the arm works, and a collision MJX has
        # for the cylinder (MJX has no cylinder-box collision)
        table = spec.geom("table")
        top = table.pos[2] + table.size[2]
        table.type, table.pos, table.size = (
            mujoco.mjtGeom.mjGEOM_PLANE,
            [table.pos[0], table.pos[1], top],
            [
                table.size[0],
                table.size[1],
                0.01,
            ],
        )
        bottle = spec.body("bottle")
        bottle.add_freejoint(name="bottle")
        spec.add_exclude(bodyname1="link7", bodyname2="bottle")
        weld = spec.add_equality(name="grasp", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY)
        weld.name1, weld.name2, weld.active = "link7", "bottle", False
        # eq_data: anchor (3, in the bottle's frame: its origin, the grasp point), relpose (7, written
        # at each grasp by grip_update), torquescale; MjSpec's default anchor is not the origin
        data = np.array(weld.data)
        data[0:3] = 0.0
        data[3:10] = [0, 0, 0, 1, 0, 0, 0]
        data[10] = 1.0
        weld.data = data
    # compile once to find the arm's geoms, then add one contact sensor per (arm geom, obstacle)
    first = spec.compile()
    names = []
    for g in _arm_geoms(first):
        geom = mujoco.mj_id2name(first, mujoco.mjtObj.mjOBJ_GEOM, g)
        for obstacle in OBSTACLES[config.arm]:
            sensor = spec.add_sensor(name=f"contact_{geom}_{obstacle}", type=mujoco.mjtSensor.mjSENS_CONTACT)
            sensor.objtype, sensor.objname = mujoco.mjtObj.mjOBJ_GEOM, obstacle
            sensor.reftype, sensor.refname = mujoco.mjtObj.mjOBJ_GEOM, geom
            sensor.intprm = np.array([1, 0, 1] + [0] * (len(sensor.intprm) - 3))  # data="found"
            names.append(f"{geom}|{obstacle}")
    if has_object and not for_mjx:  # the contacts' share of the constraint force on the object
        sensor = spec.add_sensor(name="object_contact_force", type=mujoco.mjtSensor.mjSENS_CONTACT)
        sensor.objtype, sensor.objname = mujoco.mjtObj.mjOBJ_GEOM, "bottle"
        sensor.intprm = np.array([2, 3, 1] + [0] * (len(sensor.intprm) - 3))  # data="force" reduce="netforce"
    model = spec.compile()
    sensors = np.array(
        [
            model.sensor_adr[
                mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, f"contact_{n.replace('|', '_')}")
            ]
            for n in names
        ],
        int,
    )
    touch = np.array([tuple(n.split("|")) in TOUCH.get(config.arm, ()) for n in names], bool)
    if has_object:
        obj = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "bottle")
        jnt = int(model.body_jntadr[obj])
        layout = SceneLayout(
            nv_arm=7,
            hand_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "link7"),
            object_body=obj,
            object_qpos=int(model.jnt_qposadr[jnt]),
            object_dof=int(model.jnt_dofadr[jnt]),
            weld=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, "grasp"),
            contact_sensors=sensors,
            contact_names=tuple(names),
            touch=touch,
            object_contact_force=-1
            if for_mjx
            else int(
                model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "object_contact_force")]
            ),
        )
    else:
        layout = SceneLayout(7, -1, -1, -1, -1, -1, sensors, tuple(names), touch)
    return model, layout


def scene(config: PhysicsConfig, for_mjx: bool = False) -> tuple[mujoco.MjModel, SceneLayout]:
    """The compiled physics scene of ``config`` and its :class:`SceneLayout` (cached: do not modify
    the model; copy it first). ``for_mjx``: the same scene without what MJX lacks (sleeping bodies,
    which change nothing but speed; the net contact force sensor, :attr:`SceneLayout.object_contact_force`).
    """
    return _compiled(config, for_mjx)


def initial_state(config: PhysicsConfig, q0_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(qpos (nq,), qvel (nv,)) of the scene with the arm at ``q0_rad`` (7,) at rest and the object (if
    any) where the scene puts it."""
    model, layout = scene(config)
    q0 = np.asarray(q0_rad, float)
    if q0.shape != (layout.nv_arm,) or not np.all(np.isfinite(q0)):
        raise InvalidParameter("q0_rad", q0.tolist(), f"must be {layout.nv_arm} finite joint angles (rad)")
    qpos = model.qpos0.copy()
    qpos[: layout.nv_arm] = q0
    return qpos, np.zeros(model.nv)


def gains(config: PhysicsConfig) -> tuple[np.ndarray, np.ndarray]:
    """(kp (7,) N m/rad, kd (7,) N m s/rad) of the arm's joint servos."""
    if config.arm == "wam":
        return np.asarray(config.wam_kp, float), np.asarray(config.wam_kd, float)
    return np.asarray(config.jaco2_kp, float), np.asarray(config.jaco2_kd, float)


@functools.lru_cache(maxsize=8)
def velocity_limits(arm: str) -> np.ndarray:
    """(7,) rad/s, the arm's velocity limits (its model file's velocity actuators)."""
    return arm_limits(load_model(arm)).velocity_rad_s


class DriveState(NamedTuple):
    """The joint reference the servos track (arrays with any leading batch axes)."""

    q_ref_rad: object  # (..., 7) rad
    v_ref_rad_s: object  # (..., 7) rad/s


def drive_init(q0_rad) -> DriveState:
    return DriveState(q0_rad, q0_rad * 0)


def drive_command(xp, config: PhysicsConfig, state: DriveState, qdot_cmd, dt_s):
    """The next reference and the actuators' controls for a joint-velocity command (array module
    ``xp``: ``numpy`` or ``jax.numpy``; any leading batch axes): ``(state', ctrl)``, the equations of
    the module docstring (the Jaco2's lag ``1 - exp(-dt/tau)``; none for the WAM)."""
    vmax = xp.asarray(velocity_limits(config.arm), qdot_cmd.dtype)
    u = xp.clip(qdot_cmd, -vmax, vmax)
    if config.arm == "jaco2":
        alpha = 1.0 - xp.exp(-dt_s / config.inner_tau_s)
        v = state.v_ref_rad_s + alpha * (u - state.v_ref_rad_s)
    else:
        v = u
    q_ref = state.q_ref_rad + v * dt_s
    kp, kd = gains(config)
    return DriveState(q_ref, v), q_ref + xp.asarray(kd / kp, qdot_cmd.dtype) * v


class GripState(NamedTuple):
    """The grasp weld's state per simulation (arrays with any leading batch axes)."""

    welded: object  # (...,) bool, the weld holds the object
    slipped: object  # (...,) bool, the object slipped out of the hand (latched)
    relpose: object  # (..., 7) the weld's relative pose: object position in the hand frame, quaternion
    released: object  # (...,) bool, the weld opened in this period (the plant wakes the object)


def grip_init(xp, shape=()) -> GripState:
    return GripState(
        xp.zeros(shape, bool),
        xp.zeros(shape, bool),
        xp.zeros((*shape, 7)) + xp.asarray([0, 0, 0, 1, 0, 0, 0.0]),
        xp.zeros(shape, bool),
    )


def grip_update(
    xp, config: PhysicsConfig, state: GripState, closed, p_hand, quat_hand, p_obj, quat_obj, force_n
):
    """The weld after one control period (array module ``xp``; any leading batch axes).

    A held object whose weld force ``force_n`` (the norm of the weld's force on the object, N; the
    plants compute it, :func:`weld_force`) exceeds ``hold_force_n`` slips: the weld opens and
    ``slipped`` latches (no re-grasp). A gripper that closes (``closed`` and not welded) welds the
    object at the current relative pose, ``relpose = (R_hand^T (p_obj - p_hand), conj(q_hand)
    q_obj)``; an open gripper releases it.
    """
    slip = state.welded & (force_n > config.hold_force_n)
    slipped = state.slipped | slip
    new = closed & ~state.welded & ~slipped
    inverse = quaternion.conjugate(quat_hand, xp)
    rel_p = quaternion.rotate(inverse, p_obj - p_hand, xp)
    rel_q = quaternion.multiply(inverse, quat_obj, xp)
    relpose = xp.where(new[..., None], xp.concatenate([rel_p, rel_q], axis=-1), state.relpose)
    welded = closed & ~slipped
    return GripState(welded, slipped, relpose, state.welded & ~welded)


#: m/s, the downward speed a released object gets, so that MuJoCo's sleeping wakes it (a body that
#: slept while held would otherwise stay in the air: nothing else wakes it when the weld opens)
WAKE_SPEED_M_S = 1e-3


def weld_force(xp, qfrc_constraint_lin, contact_force_sensor):
    """|weld force| on the object (N), MuJoCo C: the constraint force on its translational dofs
    ``qfrc_constraint_lin`` (..., 3) (the weld, anchored at the object's origin, and its contacts) less
    its contacts' net force (the net-force sensor reads minus that force)."""
    return xp.linalg.norm(qfrc_constraint_lin + contact_force_sensor, axis=-1)
