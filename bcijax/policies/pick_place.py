"""The MI shared-control mode machine for pick and place (seed 000, section II.B, eqs. 10-14, Fig. 5).

Three control modes (:class:`Mode`), switched by the machine, never by the user:

- **user 2-D control**: the four commands move the desired position in the horizontal plane of the
  arm base frame at ``V_des`` (eq. 10: RIGHT +x, LEFT -x, FORWARD +y, BACKWARD -y), integrated at the
  control period ``T_s`` (eq. 11); ``z_des`` is held. When the end effector enters the sphere of radius
  ``Delta`` around the current task's target, the machine switches to robot control.
- **robot control**: autonomous motions (:class:`Phase`). The reference jumps to the phase's goal pose,
  and the phase ends when the end effector is within ``reach_tol_m`` / ``reach_tol_ori`` of it:
  ``APPROACH`` to the task's start ``p_ini`` with the task orientation, then user 1-D control;
  ``COMPLETE`` (grasp: close the gripper and lift; release: open it and back out to ``p_ini``), then
  ``RETURN`` to the travel pose above the target, then user 2-D control on the next task; ``ABORT``
  to the travel pose above ``p_ini``, then user 2-D control on the same task.
- **user 1-D control**: FORWARD / BACKWARD move ``s`` (eq. 13) and the reference along the segment
  ``p_des = (1 - s) p_ini + s p_fin`` (eq. 12); LEFT and RIGHT do nothing. ``s`` reaching 1 completes
  the task; ``s`` brought back to 0 by BACKWARD after some progress aborts it (with
  ``abort_at_start``, BACKWARD at ``s = 0`` aborts too).

The reference pose ``(p_des, Q_des)`` (eq. 14) goes to the IK. The task sequence is data
(:class:`TaskSequence`, built e.g. by :func:`pick_and_place_tasks`); every speed, radius and tolerance
is a traced leaf of :class:`PolicyParams`. :func:`step` is pure and dispatches on the integer mode with
``lax.switch``.

**Choices where the seed is silent** (docs/pick-place.md):

- The trigger sphere is centred on the target's position lifted to the travel height ``travel_z_m``:
  ``z`` is held during user 2-D control, so a sphere around the object itself could be entered only if
  ``Delta`` exceeded the height difference.
- After an abort the trigger is disarmed until the end effector is farther than ``rearm_m`` from the
  target; otherwise the arm, back at the travel pose inside the sphere, would restart the task at once.
- The seed aborts when the user goes "back until" ``s = 0``. Read literally, a single BACKWARD at the
  start of the segment (where ``s = 0`` already) would abort; here an abort needs ``s`` to have been
  above 0 in this segment (``abort_at_start=True`` gives the literal rule). With classifier output
  at rest, the literal rule aborts most tasks at their start (docs/pick-place.md).
- Eq. 13 as printed adds ``V_des T_s`` to the dimensionless ``s``. Here ``s`` advances at
  ``v_1d_m_s / |p_fin - p_ini|`` per second, so that the reference moves at ``v_1d_m_s`` along any
  segment; the literal reading is ``v_1d_m_s = V_des |p_fin - p_ini|``.

**Quaternions** are ``(w, x, y, z)`` inside bcijax. The seed prints its three orientations in the ROS
``(x, y, z, w)`` order; :data:`SEED_QUAT_XYZW` holds them as printed, and :func:`pick_and_place_tasks`
/ :func:`policy_params` convert them.
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.commands import Command
from bcijax.errors import InvalidParameter, broadcast_leaves, check_bool, check_range
from bcijax.ik import quaternion


class Mode(IntEnum):
    """Control modes of the shared-control architecture (seed Fig. 5)."""

    USER_2D = 0
    ROBOT = 1
    USER_1D = 2


class Phase(IntEnum):
    """What the robot does in robot control (``NONE`` in the user modes)."""

    NONE = 0
    APPROACH = 1  # to p_ini with the task orientation (e.g. the pregrasp pose aligned with the object)
    COMPLETE = 2  # grasp and lift, or release and back out
    RETURN = 3  # to the travel pose above the target, then the next task
    ABORT = 4  # to the travel pose above p_ini, then the same task again


class TaskKind(IntEnum):
    GRASP = 0
    RELEASE = 1


#: The seed's predefined orientations (section III.C), as printed: ROS order (x, y, z, w), base frame.
SEED_QUAT_XYZW = {
    "user_2d": (-0.5, 0.5, 0.5, -0.5),
    "grasp": (-0.7071, 0.0, 0.7071, 0.0),
    "release": (-0.5, 0.5, 0.5, 0.5),
}


def seed_quaternion(name: str) -> np.ndarray:
    """One of :data:`SEED_QUAT_XYZW` as a unit quaternion in bcijax's (w, x, y, z) order."""
    x, y, z, w = np.asarray(SEED_QUAT_XYZW[name], np.float64)
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


class TaskSequence(NamedTuple):
    """The tasks of one experiment, in order (leading axis: task)."""

    kind: jax.Array  # (n,) int32, TaskKind
    target_m: jax.Array  # (n, 3) m, p_fin: where the grasp point goes (object to grasp, place to release)
    approach_m: jax.Array  # (n, 3) m, p_ini - p_fin: start of the user 1-D segment
    exit_m: jax.Array  # (n, 3) m, end of the COMPLETE motion minus p_fin (lift, or back out)
    quat: jax.Array  # (n, 4) unit quaternion (w, x, y, z), orientation in user 1-D control


def pick_and_place_tasks(
    bottle_m=(-0.50, -0.25, 0.10),
    roa1_m=(-0.45, 0.30, 0.10),
    roa2_m=(-0.25, 0.50, 0.10),
    pregrasp_m: float = 0.12,
    release_height_m: float = 0.10,
    lift_m: float = 0.10,
    dtype=jnp.float32,
) -> TaskSequence:
    """The seed's sequence: grasp the bottle, place it on ROA 1, regrasp it there, place it on ROA 2.

    Positions are of the bottle's grasp point (half its height; the defaults are the ``jaco2_table``
    scene's). A grasp starts ``pregrasp_m`` back along the grasp orientation's approach axis (the tool
    z axis) and lifts by ``lift_m``; a release starts ``release_height_m`` above the place and backs
    out the same way.
    """
    pregrasp = check_range("pregrasp_m", pregrasp_m, 0.0, lo_open=True)
    height = check_range("release_height_m", release_height_m, 0.0, lo_open=True)
    lift = check_range("lift_m", lift_m, 0.0)
    points = [check_range(n, v) for n, v in (("bottle_m", bottle_m), ("roa1_m", roa1_m), ("roa2_m", roa2_m))]
    for name, p in zip(("bottle_m", "roa1_m", "roa2_m"), points, strict=True):
        if p.shape != (3,):
            raise InvalidParameter(name, p.tolist(), "must be a 3-vector (m, base frame)")
    q_grasp, q_release = seed_quaternion("grasp"), seed_quaternion("release")
    tool_z = np.asarray(quaternion.to_matrix(jnp.asarray(q_grasp)))[:, 2]
    up = np.array([0.0, 0.0, 1.0])
    grasp_in, grasp_exit = -pregrasp * tool_z, lift * up
    release_in = height * up
    bottle, roa1, roa2 = points
    return TaskSequence(
        kind=jnp.asarray([TaskKind.GRASP, TaskKind.RELEASE, TaskKind.GRASP, TaskKind.RELEASE], jnp.int32),
        target_m=jnp.asarray(np.stack([bottle, roa1, roa1, roa2]), dtype),
        approach_m=jnp.asarray(np.stack([grasp_in, release_in, grasp_in, release_in]), dtype),
        exit_m=jnp.asarray(np.stack([grasp_exit, release_in, grasp_exit, release_in]), dtype),
        quat=jnp.asarray(np.stack([q_grasp, q_release, q_grasp, q_release]), dtype),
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
    quat_2d: jax.Array  # (4,) unit quaternion (w, x, y, z), orientation in user 2-D control
    workspace_min_m: jax.Array  # (2,) m, user 2-D control keeps x_des, y_des >= this
    workspace_max_m: jax.Array  # (2,) m, and <= this
    abort_at_start: jax.Array  # () bool, BACKWARD at s = 0 aborts even before any progress


def policy_params(
    v_des_m_s: float = 0.05,
    v_1d_m_s: float | None = None,
    delta_m: float = 0.05,
    rearm_m: float = 0.08,
    travel_z_m: float = 0.30,
    reach_tol_m: float = 0.01,
    reach_tol_ori: float = 0.02,
    quat_2d=None,
    workspace_min_m=(-0.85, -0.55),
    workspace_max_m=(0.0, 0.65),
    abort_at_start: bool = False,
    dtype=jnp.float32,
) -> PolicyParams:
    """Validated :class:`PolicyParams`; ``v_1d_m_s`` defaults to ``v_des_m_s``, ``quat_2d`` to the seed's.

    ``V_des`` = 5 cm/s, ``Delta`` = 5 cm and the tolerances are estimates (the seed gives none).
    """
    v_1d = v_des_m_s if v_1d_m_s is None else v_1d_m_s
    delta = check_range("delta_m", delta_m, 0.0, lo_open=True)
    values = {
        "v_des_m_s": check_range("v_des_m_s", v_des_m_s, 0.0, lo_open=True),
        "v_1d_m_s": check_range("v_1d_m_s", v_1d, 0.0, lo_open=True),
        "delta_m": delta,
        "rearm_m": check_range("rearm_m", rearm_m, float(np.max(delta))),
        "travel_z_m": check_range("travel_z_m", travel_z_m),
        "reach_tol_m": check_range("reach_tol_m", reach_tol_m, 0.0, lo_open=True),
        "reach_tol_ori": check_range("reach_tol_ori", reach_tol_ori, 0.0, lo_open=True),
    }
    leaves, shape = broadcast_leaves(
        values, {"abort_at_start": check_bool("abort_at_start", abort_at_start)}, dtype
    )
    q2d = seed_quaternion("user_2d") if quat_2d is None else check_range("quat_2d", quat_2d)
    if q2d.shape != (4,) or abs(np.linalg.norm(q2d) - 1) > 1e-6:
        raise InvalidParameter("quat_2d", q2d.tolist(), "must be a unit quaternion (w, x, y, z)")
    lo, hi = check_range("workspace_min_m", workspace_min_m), check_range("workspace_max_m", workspace_max_m)
    if lo.shape != (2,) or hi.shape != (2,) or not np.all(lo < hi):
        raise InvalidParameter(
            "workspace_min_m", (lo.tolist(), hi.tolist()), "must be 2-vectors with min < max"
        )
    for name, v in (("quat_2d", q2d), ("workspace_min_m", lo), ("workspace_max_m", hi)):
        leaves[name] = jnp.asarray(np.broadcast_to(v, (*shape, v.size)), dtype)
    return PolicyParams(**leaves)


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
    object_m: jax.Array  # (3,) m, position of the object's grasp point
    armed: jax.Array  # () bool, entering the sphere starts the task (False after an abort)
    done: jax.Array  # () bool, every task completed
    time_s: jax.Array  # () s, time since the start
    done_time_s: jax.Array  # () s, time at which the last task completed (inf before)
    since_switch_s: jax.Array  # () s, time since the mode or the phase last changed
    aborts: jax.Array  # () int32, tasks aborted so far
    switches: jax.Array  # () int32, mode changes so far


def init(params: PolicyParams, tasks: TaskSequence, p_ee_m: jax.Array, object_m: jax.Array) -> PolicyState:
    """User 2-D control on the first task, the reference at the current end-effector position."""
    dtype = params.v_des_m_s.dtype
    zero_i = jnp.asarray(0, jnp.int32)
    return PolicyState(
        mode=jnp.asarray(Mode.USER_2D, jnp.int32),
        phase=jnp.asarray(Phase.NONE, jnp.int32),
        task=zero_i,
        s=jnp.asarray(0.0, dtype),
        advanced=jnp.asarray(False),
        p_des_m=jnp.asarray(p_ee_m, dtype),
        quat_des=params.quat_2d,
        holding=jnp.asarray(False),
        object_m=jnp.asarray(object_m, dtype),
        armed=jnp.asarray(True),
        done=jnp.asarray(False),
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
    """Centre of the sphere that starts the current task: its target lifted to the travel height."""
    target = _task(tasks, state.task).target_m
    return target.at[2].set(params.travel_z_m)


def robot_goal(params: PolicyParams, tasks: TaskSequence, state: PolicyState) -> tuple[jax.Array, jax.Array]:
    """Goal pose ``(p, quat)`` of the current robot phase."""
    t = _task(tasks, state.task)
    p_ini = t.target_m + t.approach_m
    p_exit = t.target_m + t.exit_m
    goals = jnp.stack(
        [p_ini, p_ini, p_exit, p_exit.at[2].set(params.travel_z_m), p_ini.at[2].set(params.travel_z_m)]
    )
    quats = jnp.stack([t.quat, t.quat, t.quat, params.quat_2d, params.quat_2d])
    return goals[state.phase], quats[state.phase]


def _user_2d(params, tasks, state, command, p_ee_m, R_ee, dt_s):
    v = params.v_des_m_s
    vx = jnp.where(command == Command.RIGHT, v, jnp.where(command == Command.LEFT, -v, 0.0))
    vy = jnp.where(command == Command.FORWARD, v, jnp.where(command == Command.BACKWARD, -v, 0.0))
    xy = jnp.clip(
        state.p_des_m[:2] + jnp.stack([vx, vy]) * dt_s, params.workspace_min_m, params.workspace_max_m
    )
    distance = jnp.linalg.norm(p_ee_m - trigger_point(params, tasks, state))
    start = state.armed & (distance <= params.delta_m)
    armed = state.armed | (distance > params.rearm_m)
    state = state._replace(p_des_m=state.p_des_m.at[:2].set(xy), armed=armed)
    robot = state._replace(
        mode=jnp.asarray(Mode.ROBOT, jnp.int32), phase=jnp.asarray(Phase.APPROACH, jnp.int32)
    )
    return jax.tree.map(lambda a, b: jnp.where(start, a, b), robot, state)


def _robot(params, tasks, state, command, p_ee_m, R_ee, dt_s):
    p_goal, q_goal = robot_goal(params, tasks, state)
    R_goal = quaternion.to_matrix(q_goal)
    reached = (jnp.linalg.norm(p_ee_m - p_goal) <= params.reach_tol_m) & (
        jnp.linalg.norm(quaternion.orientation_error(R_goal, R_ee)) <= params.reach_tol_ori
    )
    n_tasks = tasks.kind.shape[0]
    last = state.task + 1 >= n_tasks
    phase = state.phase
    next_phase = jnp.select(
        [phase == Phase.APPROACH, phase == Phase.COMPLETE], [Phase.NONE, Phase.RETURN], Phase.NONE
    ).astype(jnp.int32)
    next_mode = jnp.where(phase == Phase.APPROACH, Mode.USER_1D, Mode.USER_2D)
    next_mode = jnp.where(phase == Phase.COMPLETE, Mode.ROBOT, next_mode).astype(jnp.int32)
    finished_task = phase == Phase.RETURN
    after = state._replace(
        mode=next_mode,
        phase=next_phase,
        s=jnp.zeros_like(state.s),
        advanced=jnp.zeros_like(state.advanced),
        task=state.task + finished_task.astype(jnp.int32),
        done=state.done | (finished_task & last),
        done_time_s=jnp.where(finished_task & last, state.time_s, state.done_time_s),
    )
    moving = state._replace(p_des_m=p_goal, quat_des=q_goal)
    return jax.tree.map(lambda a, b: jnp.where(reached, a, b), after, moving)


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
    grasp = t.kind == TaskKind.GRASP
    state = state._replace(s=s, advanced=state.advanced | (s > 0), p_des_m=p_des, quat_des=t.quat)
    robot = jnp.asarray(Mode.ROBOT, jnp.int32)
    completed = state._replace(
        mode=robot,
        phase=jnp.asarray(Phase.COMPLETE, jnp.int32),
        holding=grasp,
        object_m=jnp.where(grasp, state.object_m, t.target_m),  # a release leaves the object on its place
    )
    aborted = state._replace(
        mode=robot,
        phase=jnp.asarray(Phase.ABORT, jnp.int32),
        armed=jnp.asarray(False),
        aborts=state.aborts + 1,
    )
    out = jax.tree.map(lambda a, b: jnp.where(abort, a, b), aborted, state)
    return jax.tree.map(lambda a, b: jnp.where(complete, a, b), completed, out)


def step(
    params: PolicyParams,
    tasks: TaskSequence,
    state: PolicyState,
    command: jax.Array,
    p_ee_m: jax.Array,
    R_ee: jax.Array,
    dt_s: jax.Array,
) -> PolicyState:
    """One control period ``dt_s``: the filter's ``command`` (Command value, -1 none) and the measured
    end-effector pose (base frame) in, the next machine state (and reference pose) out."""
    command = jnp.asarray(command, jnp.int32)
    new = jax.lax.switch(
        state.mode, (_user_2d, _robot, _user_1d), params, tasks, state, command, p_ee_m, R_ee, dt_s
    )
    new = jax.tree.map(lambda a, b: jnp.where(state.done, a, b), state, new)  # done: frozen
    changed = (new.mode != state.mode) | (new.phase != state.phase)
    object_m = jnp.where(new.holding, p_ee_m, new.object_m)  # a held object moves with the gripper
    return new._replace(
        object_m=object_m,
        time_s=state.time_s + dt_s,
        since_switch_s=jnp.where(changed, 0.0, state.since_switch_s + dt_s),
        switches=state.switches + (new.mode != state.mode).astype(jnp.int32),
    )
