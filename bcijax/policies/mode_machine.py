"""The MI shared-control mode machine for pick and place (seed 000, section II.B, eqs. 10-14, Fig. 5).

Three control modes (:class:`Mode`), switched by the machine, never by the user:

- **user 2-D control**: the four commands move the desired position in the horizontal plane of the
  arm base frame at ``V_des`` (eq. 10: RIGHT +x, LEFT -x, FORWARD +y, BACKWARD -y), integrated at the
  control period ``T_s`` (eq. 11); ``z_des`` is held. Entering the sphere of radius ``Delta`` around the
  current task's trigger point switches to robot control.
- **robot control**: autonomous motions (:class:`Phase`). The reference is the phase's goal pose
  (:func:`robot_goal`); a phase ends when the end effector is within ``reach_tol_m`` and
  ``reach_tol_ori`` of it.
- **user 1-D control**: FORWARD / BACKWARD move ``s`` (eq. 13) and the reference along the segment
  ``p_des = (1 - s) p_ini + s p_fin`` (eq. 12); LEFT and RIGHT do nothing. ``s`` reaching 1 hands over
  to the robot, which goes to ``p_fin`` and closes (grasp) or opens (release) the gripper; ``s`` brought
  back to 0 by BACKWARD after some progress aborts the task (with ``abort_at_start``, BACKWARD at
  ``s = 0`` aborts too).

A grasp succeeds only if, when the gripper closes, the object's grasp point is within ``grasp_tol_m``
of the gripper's and the gripper's approach axis (tool z) is within ``grasp_tol_rad`` of the task
orientation's (:func:`grasp_succeeds`). Otherwise the grasp has failed: the object stays where it is,
``grasp_failed`` is set and the machine stops (a failed run). A held object keeps its pose relative to
the gripper; a released object stays where the gripper let it go. Objects never jump.

The reference pose ``(p_des, Q_des)`` (eq. 14) goes to the IK. The choices where the seed is silent, and
the tolerances' sources, are in docs/pick-place.md.
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.commands import Command
from bcijax.errors import InvalidParameter, check_range
from bcijax.ik import quaternion
from bcijax.papers import gillini
from bcijax.params import Flag, Integer, ParamSpec, Real, Rule


class Mode(IntEnum):
    """Control modes of the shared-control architecture (seed Fig. 5)."""

    USER_2D = 0
    ROBOT = 1
    USER_1D = 2


class Phase(IntEnum):
    """What the robot does in robot control (``NONE`` in the user modes)."""

    NONE = 0
    APPROACH = 1  # to p_ini with the task orientation, then user 1-D control
    GRIP = 2  # to p_fin with the task orientation, then close (grasp) or open (release) the gripper
    COMPLETE = 3  # lift (grasp), or back out to p_ini (release)
    RETURN = 4  # to the travel pose above the exit, in the user 2-D orientation, then the next task
    ABORT = 5  # to the travel pose above p_ini, then the same task again


class TaskKind(IntEnum):
    GRASP = 0
    RELEASE = 1


class TaskSequence(NamedTuple):
    """The tasks of one experiment, in order (leading axis: task)."""

    kind: jax.Array  # (n,) int32, TaskKind
    target_m: jax.Array  # (n, 3) m, p_fin: where the grasp point goes (object to grasp, place to release)
    approach_m: jax.Array  # (n, 3) m, p_ini - p_fin: start of the user 1-D segment
    exit_m: jax.Array  # (n, 3) m, end of the COMPLETE motion minus p_fin (lift, or back out)
    quat: jax.Array  # (n, 4) unit quaternion (w, x, y, z), orientation in user 1-D control and GRIP


def _same_length(kind, *rows) -> np.ndarray:
    """True (over the batch axes) where every task array lists as many tasks as ``kind``."""
    counts = {kind.shape[-1], *(r.shape[-2] for r in rows)}
    return np.full(kind.shape[:-1], len(counts) == 1)


#: The rules of :class:`TaskSequence` (a parameter file's ``tasks`` section).
TASKS_SPEC = ParamSpec(
    TaskSequence,
    {
        "kind": Integer(int(min(TaskKind)), int(max(TaskKind)), shape=(None,)),
        "target_m": Real(shape=(None, 3)),
        "approach_m": Real(shape=(None, 3)),
        "exit_m": Real(shape=(None, 3)),
        "quat": Real(shape=(None, 4)),
    },
    rules=[
        Rule(
            ("kind", "target_m", "approach_m", "exit_m", "quat"),
            _same_length,
            "kind, target_m, approach_m, exit_m and quat must list the same number of tasks",
        ),
        Rule(
            ("quat",),
            lambda q: np.abs(np.linalg.norm(q, axis=-1) - 1) <= 1e-6,
            "every quat must be a unit quaternion (w, x, y, z)",
        ),
    ],
)


def _point(name: str, value) -> np.ndarray:
    p = check_range(name, value)
    if p.shape != (3,):
        raise InvalidParameter(name, p.tolist(), "must be a 3-vector (m, base frame)")
    return p


def pick_and_place_tasks(
    bottle_m=gillini.BOTTLE_M,
    roa1_m=gillini.ROA1_M,
    roa2_m=gillini.ROA2_M,
    pregrasp_m: float = gillini.PREGRASP_M,
    release_height_m: float = gillini.RELEASE_HEIGHT_M,
    lift_m: float = gillini.LIFT_M,
    dtype=jnp.float32,
) -> TaskSequence:
    """The seed's sequence (:data:`bcijax.papers.gillini.TASK_SEQUENCE`) as a :class:`TaskSequence`.

    Grasp the bottle, place it on ROA 1, regrasp it there, place it on ROA 2. A grasp starts
    ``pregrasp_m`` back along the grasp orientation's approach axis (tool z) and lifts by ``lift_m``
    (``exit = lift_m e_z``); a release starts ``release_height_m`` above its place and backs out the same
    way.

    Args:
        bottle_m, roa1_m, roa2_m: (3,) m, the bottle's grasp point and the ROA centres at its height.
        pregrasp_m, release_height_m: m, > 0. lift_m: m, >= 0.
    Returns:
        :class:`TaskSequence` of 4 tasks.
    """
    pregrasp = check_range("pregrasp_m", pregrasp_m, 0.0, lo_open=True)
    height = check_range("release_height_m", release_height_m, 0.0, lo_open=True)
    lift = check_range("lift_m", lift_m, 0.0)
    places = {"bottle": _point("bottle_m", bottle_m), "roa1": _point("roa1_m", roa1_m)}
    places["roa2"] = _point("roa2_m", roa2_m)
    q_grasp, q_release = gillini.quaternion("grasp"), gillini.quaternion("release")
    tool_z = np.asarray(quaternion.to_matrix(jnp.asarray(q_grasp)))[:, 2]
    up = np.array([0.0, 0.0, 1.0])
    by_kind = {
        "grasp": (TaskKind.GRASP, -pregrasp * tool_z, lift * up, q_grasp),
        "release": (TaskKind.RELEASE, height * up, height * up, q_release),
    }
    rows = [(*by_kind[kind], places[where]) for kind, where in gillini.TASK_SEQUENCE]
    return TaskSequence(
        kind=jnp.asarray([r[0] for r in rows], jnp.int32),
        target_m=jnp.asarray(np.stack([r[4] for r in rows]), dtype),
        approach_m=jnp.asarray(np.stack([r[1] for r in rows]), dtype),
        exit_m=jnp.asarray(np.stack([r[2] for r in rows]), dtype),
        quat=jnp.asarray(np.stack([r[3] for r in rows]), dtype),
    )


class PolicyParams(NamedTuple):
    """Speeds, radii and tolerances of the mode machine; every leaf may carry batch axes."""

    v_des_m_s: jax.Array  # () m/s, V_des of user 2-D control (eq. 10), > 0
    v_1d_m_s: jax.Array  # () m/s, speed of the reference along the user 1-D segment, > 0
    delta_m: jax.Array  # () m, Delta: radius of the sphere that starts a task, > 0
    rearm_m: jax.Array  # () m, after an abort the sphere re-arms beyond this distance, >= delta_m
    travel_z_m: jax.Array  # () m, height of the travel poses that end the robot motions
    reach_tol_m: jax.Array  # () m, a robot motion ends within this distance of its goal, > 0
    reach_tol_ori: jax.Array  # () |e_o| (sin of half the angle), and within this orientation error, > 0
    grasp_tol_m: jax.Array  # () m, a grasp needs the object's grasp point this close to the gripper's, > 0
    grasp_tol_rad: jax.Array  # () rad, and the approach axis this close to the task's, in (0, pi]
    quat_2d: jax.Array  # (4,) unit quaternion (w, x, y, z), orientation in user 2-D control
    workspace_min_m: jax.Array  # (2,) m, user 2-D control keeps x_des, y_des >= this
    workspace_max_m: jax.Array  # (2,) m, and <= this
    abort_at_start: jax.Array  # () bool, BACKWARD at s = 0 aborts even before any progress


_POSITIVE = Real(0.0, lo_open=True)
#: The rules of :class:`PolicyParams`.
POLICY_SPEC = ParamSpec(
    PolicyParams,
    {
        "v_des_m_s": _POSITIVE,
        "v_1d_m_s": _POSITIVE,
        "delta_m": _POSITIVE,
        "rearm_m": _POSITIVE,
        "travel_z_m": Real(),
        "reach_tol_m": _POSITIVE,
        "reach_tol_ori": Real(0.0, 1.0, lo_open=True),
        "grasp_tol_m": _POSITIVE,
        "grasp_tol_rad": Real(0.0, float(np.pi), lo_open=True),
        "quat_2d": Real(shape=(4,)),
        "workspace_min_m": Real(shape=(2,)),
        "workspace_max_m": Real(shape=(2,)),
        "abort_at_start": Flag(),
    },
    rules=[
        Rule(
            ("delta_m", "rearm_m"),
            lambda delta, rearm: rearm >= delta,
            "rearm_m must be >= delta_m (the sphere re-arms outside itself)",
        ),
        Rule(
            ("quat_2d",),
            lambda q: np.abs(np.linalg.norm(q, axis=-1) - 1) <= 1e-6,
            "quat_2d must be a unit quaternion (w, x, y, z)",
        ),
        Rule(
            ("workspace_min_m", "workspace_max_m"),
            lambda lo, hi: lo < hi,
            "workspace_min_m must be below workspace_max_m elementwise",
        ),
    ],
)


def policy_params(
    v_des_m_s: float = 0.05,
    v_1d_m_s: float | None = None,
    delta_m: float = 0.05,
    rearm_m: float = 0.08,
    travel_z_m: float = 0.30,
    reach_tol_m: float = 0.01,
    reach_tol_ori: float = 0.02,
    grasp_tol_m: float = 0.02,
    grasp_tol_rad: float = 0.35,
    quat_2d=None,
    workspace_min_m=(-0.85, -0.55),
    workspace_max_m=(0.0, 0.65),
    abort_at_start: bool = False,
    dtype=jnp.float32,
) -> PolicyParams:
    """Validated :class:`PolicyParams` (rules: :data:`POLICY_SPEC`; leaves may carry batch axes).

    ``v_1d_m_s`` defaults to ``v_des_m_s``; ``quat_2d`` to the seed's user 2-D orientation
    (:func:`bcijax.papers.gillini.quaternion`). ``V_des`` = 5 cm/s, ``Delta`` = 5 cm and the reach
    tolerances are estimates (the seed gives none); the grasp tolerances (2 cm, 0.35 rad = 20 deg) are
    estimated from the Jaco2 3-finger hand's geometry and the bottle's radius (docs/pick-place.md).
    """
    return POLICY_SPEC.build(
        {
            "v_des_m_s": v_des_m_s,
            "v_1d_m_s": v_des_m_s if v_1d_m_s is None else v_1d_m_s,
            "delta_m": delta_m,
            "rearm_m": rearm_m,
            "travel_z_m": travel_z_m,
            "reach_tol_m": reach_tol_m,
            "reach_tol_ori": reach_tol_ori,
            "grasp_tol_m": grasp_tol_m,
            "grasp_tol_rad": grasp_tol_rad,
            "quat_2d": gillini.quaternion("user_2d") if quat_2d is None else quat_2d,
            "workspace_min_m": workspace_min_m,
            "workspace_max_m": workspace_max_m,
            "abort_at_start": abort_at_start,
        },
        dtype,
    )


class PolicyState(NamedTuple):
    """State of the mode machine."""

    mode: jax.Array  # () int32, Mode
    phase: jax.Array  # () int32, Phase (NONE in the user modes)
    task: jax.Array  # () int32, index of the current task (n when all are done)
    s: jax.Array  # () float, position on the user 1-D segment, in [0, 1] (eq. 12)
    advanced: jax.Array  # () bool, s has been above 0 on the current segment
    p_des_m: jax.Array  # (3,) m, desired end-effector position (base frame)
    quat_des: jax.Array  # (4,) desired orientation (w, x, y, z)
    holding: jax.Array  # () bool, the gripper holds the object
    object_m: jax.Array  # (3,) m, position of the object's grasp point (base frame)
    grip_offset_m: jax.Array  # (3,) m, held object's grasp point in the tool frame (0 when not holding)
    armed: jax.Array  # () bool, entering the sphere starts the task (False after an abort)
    done: jax.Array  # () bool, every task completed
    grasp_failed: jax.Array  # () bool, a grasp closed outside the tolerances: the run has failed
    time_s: jax.Array  # () s, time since the start
    done_time_s: jax.Array  # () s, time at which the last task completed (inf before)
    since_switch_s: jax.Array  # () s, time since the mode or the phase last changed
    aborts: jax.Array  # () int32, tasks aborted so far
    switches: jax.Array  # () int32, mode changes so far


def init(params: PolicyParams, tasks: TaskSequence, p_ee_m: jax.Array, object_m: jax.Array) -> PolicyState:
    """User 2-D control on the first task, the reference at ``p_ee_m`` (3,) m, the object at ``object_m``
    (3,) m, in the user 2-D orientation."""
    dtype = params.v_des_m_s.dtype
    zero_i = jnp.asarray(0, jnp.int32)
    false = jnp.asarray(False)
    return PolicyState(
        mode=jnp.asarray(Mode.USER_2D, jnp.int32),
        phase=jnp.asarray(Phase.NONE, jnp.int32),
        task=zero_i,
        s=jnp.asarray(0.0, dtype),
        advanced=false,
        p_des_m=jnp.asarray(p_ee_m, dtype),
        quat_des=params.quat_2d,
        holding=false,
        object_m=jnp.asarray(object_m, dtype),
        grip_offset_m=jnp.zeros(3, dtype),
        armed=jnp.asarray(True),
        done=false,
        grasp_failed=false,
        time_s=jnp.asarray(0.0, dtype),
        done_time_s=jnp.asarray(jnp.inf, dtype),
        since_switch_s=jnp.asarray(0.0, dtype),
        aborts=zero_i,
        switches=zero_i,
    )


def _task(tasks: TaskSequence, index: jax.Array) -> TaskSequence:
    i = jnp.minimum(index, tasks.kind.shape[0] - 1)
    return jax.tree.map(lambda a: a[i], tasks)


def trigger_point(params: PolicyParams, tasks: TaskSequence, state: PolicyState) -> jax.Array:
    """(3,) m: centre of the sphere that starts the current task, its target lifted to ``travel_z_m``."""
    target = _task(tasks, state.task).target_m
    return target.at[2].set(params.travel_z_m)


def robot_goal(params: PolicyParams, tasks: TaskSequence, state: PolicyState) -> tuple[jax.Array, jax.Array]:
    """Goal pose ``(p (3,) m, quat (4,) (w, x, y, z))`` of the current robot phase.

    APPROACH ``p_ini``, GRIP ``p_fin``, COMPLETE ``p_fin + exit``, all with the task orientation;
    RETURN ``p_fin + exit`` and ABORT ``p_ini`` at ``z = travel_z_m``, in the user 2-D orientation.
    """
    t = _task(tasks, state.task)
    p_ini = t.target_m + t.approach_m
    p_exit = t.target_m + t.exit_m
    z = params.travel_z_m
    goals = jnp.stack([p_ini, p_ini, t.target_m, p_exit, p_exit.at[2].set(z), p_ini.at[2].set(z)])
    quats = jnp.stack([t.quat, t.quat, t.quat, t.quat, params.quat_2d, params.quat_2d])
    return goals[state.phase], quats[state.phase]


def grasp_succeeds(
    params: PolicyParams, quat_task: jax.Array, object_m: jax.Array, p_ee_m: jax.Array, R_ee: jax.Array
) -> jax.Array:
    """Whether closing the gripper at ``(p_ee_m, R_ee)`` grasps the object: () bool,

    ``|object_m - p_ee_m| <= grasp_tol_m`` and ``angle(R_ee e_z, R(quat_task) e_z) <= grasp_tol_rad``
    (the gripper's approach axis against the task orientation's). Positions (3,) m, base frame.
    """
    distance = jnp.linalg.norm(object_m - p_ee_m)
    z_task = quaternion.to_matrix(quat_task)[:, 2]
    cos = jnp.clip(jnp.dot(R_ee[:, 2], z_task), -1.0, 1.0)
    return (distance <= params.grasp_tol_m) & (cos >= jnp.cos(params.grasp_tol_rad))


def _select(condition, a, b):
    return jax.tree.map(lambda x, y: jnp.where(condition, x, y), a, b)


def _user_2d(params, tasks, state, command, p_ee_m, R_ee, dt_s):
    v = params.v_des_m_s
    vx = jnp.where(command == Command.RIGHT, v, jnp.where(command == Command.LEFT, -v, 0.0))
    vy = jnp.where(command == Command.FORWARD, v, jnp.where(command == Command.BACKWARD, -v, 0.0))
    xy = jnp.clip(  # eqs. 10-11
        state.p_des_m[:2] + jnp.stack([vx, vy]) * dt_s, params.workspace_min_m, params.workspace_max_m
    )
    distance = jnp.linalg.norm(p_ee_m - trigger_point(params, tasks, state))
    start = state.armed & (distance <= params.delta_m)
    armed = state.armed | (distance > params.rearm_m)
    state = state._replace(p_des_m=state.p_des_m.at[:2].set(xy), armed=armed)
    robot = state._replace(
        mode=jnp.asarray(Mode.ROBOT, jnp.int32), phase=jnp.asarray(Phase.APPROACH, jnp.int32)
    )
    return _select(start, robot, state)


def _robot(params, tasks, state, command, p_ee_m, R_ee, dt_s):
    t = _task(tasks, state.task)
    p_goal, q_goal = robot_goal(params, tasks, state)
    reached = (jnp.linalg.norm(p_ee_m - p_goal) <= params.reach_tol_m) & (
        jnp.linalg.norm(quaternion.orientation_error(quaternion.to_matrix(q_goal), R_ee))
        <= params.reach_tol_ori
    )
    phase = state.phase
    grip = phase == Phase.GRIP
    grasp = grip & (t.kind == TaskKind.GRASP)
    release = grip & (t.kind == TaskKind.RELEASE)
    failed = grasp & ~grasp_succeeds(params, t.quat, state.object_m, p_ee_m, R_ee)
    next_phase = jnp.select(
        [phase == Phase.APPROACH, grip, phase == Phase.COMPLETE],
        [Phase.NONE, Phase.COMPLETE, Phase.RETURN],
        Phase.NONE,
    )
    next_phase = jnp.where(failed, phase, next_phase).astype(jnp.int32)  # a failed grasp stops here
    next_mode = jnp.where(phase == Phase.APPROACH, Mode.USER_1D, Mode.USER_2D)
    next_mode = jnp.where(grip | (phase == Phase.COMPLETE), Mode.ROBOT, next_mode).astype(jnp.int32)
    finished_task = phase == Phase.RETURN
    last = state.task + 1 >= tasks.kind.shape[0]
    offset = R_ee.T @ (state.object_m - p_ee_m)  # the object's grasp point in the tool frame
    after = state._replace(
        mode=next_mode,
        phase=next_phase,
        s=jnp.where(grip, state.s, jnp.zeros_like(state.s)),
        advanced=grip & state.advanced,
        task=state.task + finished_task.astype(jnp.int32),
        done=state.done | (finished_task & last),
        done_time_s=jnp.where(finished_task & last, state.time_s, state.done_time_s),
        holding=jnp.where(grasp, ~failed, jnp.where(release, False, state.holding)),
        grip_offset_m=jnp.where(grasp & ~failed, offset, jnp.where(release, 0.0, state.grip_offset_m)),
        grasp_failed=state.grasp_failed | failed,
    )
    moving = state._replace(p_des_m=p_goal, quat_des=q_goal)
    return _select(reached, after, moving)


def _user_1d(params, tasks, state, command, p_ee_m, R_ee, dt_s):
    t = _task(tasks, state.task)
    p_ini = t.target_m + t.approach_m
    length = jnp.maximum(jnp.linalg.norm(t.approach_m), 1e-6)
    v = jnp.where(command == Command.FORWARD, 1.0, jnp.where(command == Command.BACKWARD, -1.0, 0.0))
    s = state.s + v * params.v_1d_m_s / length * dt_s  # eq. 13, normalised by the segment length
    complete = s >= 1.0
    abort = (s <= 0.0) & (v < 0) & (state.advanced | params.abort_at_start)
    s = jnp.clip(s, 0.0, 1.0)
    p_des = (1 - s) * p_ini + s * t.target_m  # eq. 12
    state = state._replace(s=s, advanced=state.advanced | (s > 0), p_des_m=p_des, quat_des=t.quat)
    robot = jnp.asarray(Mode.ROBOT, jnp.int32)
    completed = state._replace(mode=robot, phase=jnp.asarray(Phase.GRIP, jnp.int32))
    aborted = state._replace(
        mode=robot,
        phase=jnp.asarray(Phase.ABORT, jnp.int32),
        armed=jnp.asarray(False),
        aborts=state.aborts + 1,
    )
    return _select(complete, completed, _select(abort, aborted, state))


def step(
    params: PolicyParams,
    tasks: TaskSequence,
    state: PolicyState,
    command: jax.Array,
    p_ee_m: jax.Array,
    R_ee: jax.Array,
    dt_s: jax.Array,
) -> PolicyState:
    """One control period of the machine (eqs. 10-14, Fig. 5).

    Args:
        command: () int, the filter's output (a Command value, -1 for none).
        p_ee_m: (3,) m, R_ee: (3, 3), the measured grasp-site pose (base frame).
        dt_s: () s, the control period ``T_s``.
    Returns:
        The next :class:`PolicyState`; its ``(p_des_m, quat_des)`` is the reference pose (eq. 14). Once
        ``done`` or ``grasp_failed`` the machine is frozen (only the clock runs). A held object follows
        the gripper: ``object = p_ee + R_ee grip_offset``.
    """
    command = jnp.asarray(command, jnp.int32)
    new = jax.lax.switch(
        state.mode, (_user_2d, _robot, _user_1d), params, tasks, state, command, p_ee_m, R_ee, dt_s
    )
    new = _select(state.done | state.grasp_failed, state, new)  # frozen
    changed = (new.mode != state.mode) | (new.phase != state.phase)
    carried = p_ee_m + R_ee @ state.grip_offset_m
    return new._replace(
        object_m=jnp.where(state.holding, carried, new.object_m),  # held during this period
        time_s=state.time_s + dt_s,
        since_switch_s=jnp.where(changed, 0.0, state.since_switch_s + dt_s),
        switches=state.switches + (new.mode != state.mode).astype(jnp.int32),
    )
