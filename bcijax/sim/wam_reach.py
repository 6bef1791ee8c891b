"""Seed 001's WAM reaching task with the arm in the loop (sections 3.2-3.4, Algorithms 1-2).

The Barrett WAM points with its gimbal "pointer" at the cells of a 5x5 grid on a vertical board
(:func:`bcijax.robots.grid_cells`, scene ``wam_board``). The protocol executes one action every
``action_period_s`` (1.5 s, section 4): up, down, left or right moves the pointer to the neighbouring
cell, goal-reached is a beep without motion (here: a move from a cell to itself, i.e. a hold). Per
action, with control period ``dt_s``:

    reference   p_ref(t) = profile.segment(target(from), target(to), t, move_s)   (section 3.4), then
                held at target(to) for the rest of the period
    IK          qdot = srmtp.step(q, p_ref + v_ref / k_pos, R_point)      (set-based tasks: Table 1)
    plant       x <- plant.step(x, qdot, dt_s),  q = plant.position(x)   (default: kinematic,
                                                                           q <- q + qdot dt_s)

The commanded position carries the reference velocity as a feed-forward term, ``p_ref + v_ref /
k_pos``: the IK's position law is ``xdot = k_pos (p_cmd - p)``, so the closed loop becomes ``e' = -k_pos
e`` for the tracking error ``e = p_ref - p``, and a move that starts on target stays on it (without
it the pointer lags ``v_ref / k_pos`` behind: 3 cm at the 0.16 m/s peak speed of a one-cell move
with the default ``k_pos = 5`` 1/s).

**Pointing.** The target of cell (r, c) is ``cells_m[r, c] - (standoff_m, 0, 0)``, the pointer tip in
front of the board, and the pointer (the tool's z axis) is perpendicular to the board, pointing +x.
The roll is fixed to that of the seed's initial configuration ``[0, 0.69, 0, 1.57, 0, -0.69, 0]``
(section 3.2), where the tool's x axis points down (-z) and its y axis to the robot's left (+y):
:data:`R_POINT`. Hence the rotation about the pointer never has to change across the grid.

**Go back and forth** (Algorithm 2, after convergence): the seed's signalling positions "are the same,
except that they are further from the plexiglas board and closer to the robot base" (section 3.3).
Here the pointer first backs off ``back_off_m`` along -x from the cell it is at, then points at the
inferred goal (a straight move from the backed-off position to the goal's target), each move in one
action period.

**Reachability.** The ``wam_board`` scene's board stands at x = 0.80 m, where the seed's initial
configuration points (``docs/errp.md``); the default back-off is 0.10 m.

Everything is written for one episode; vmap over episodes (states, goals, start configurations) and
over the leaves of :class:`ReachParams` (with one shared number of control steps per action).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.errors import BcijaxError, InvalidParameter, check_range
from bcijax.ik import kinematics, quaternion, srmtp
from bcijax.papers import jaquier
from bcijax.params import Nested, ParamSpec, Real, Rule
from bcijax.robots import TOOL_SITE, grid_cells, load_model, wam_experiment_limits
from bcijax.sim import profile
from bcijax.sim.plant import KINEMATIC, Plant

#: Seed 001, Algorithms 1-2: the WAM's initial joint position (rad).
INITIAL_Q_RAD = jaquier.INITIAL_Q_RAD

#: Pointing orientation (world frame; columns = tool x, y, z axes): z (the pointer) along +x, towards
#: the board; x down (-z); y = z cross x = +y. The roll of the tool at :data:`INITIAL_Q_RAD`.
R_POINT = ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0))

#: Centre cell of the 5x5 grid (row, column; 0-based): the "start location" pointed at from the start.
CENTRE_RC = (2, 2)


class ReachParams(NamedTuple):
    """Timing and geometry of the reaching task; every leaf is traced (vmap over any of them)."""

    action_period_s: jax.Array  # () s, one action per period (seed section 4: 1.5 s), > 0
    move_s: jax.Array  # () s, duration of the move within the period (the rest: hold), in (0, period]
    standoff_m: jax.Array  # () m, distance of the pointer tip in front of the board face, >= 0
    back_off_m: jax.Array  # () m, extra distance towards the base (-x) of the "go back" pose, >= 0
    dt_s: jax.Array  # () s, control period (plant and IK; equal to ik.dt_s), > 0
    cells_m: jax.Array  # (rows, cols, 3) m, cell centres on the board face (world); row 0 = top
    ik: srmtp.IKParams  # gains and thresholds of the set-based IK


class ReachLog(NamedTuple):
    """Per control step log of a move (leading axes: (steps,) or (actions, steps)); state at step start."""

    time_s: jax.Array  # (...,) s, since the start of the first move
    p_ref_m: jax.Array  # (..., 3) m, reference pointer position (profile, world frame)
    p_pointer_m: jax.Array  # (..., 3) m, pointer position at q (world frame)
    q_rad: jax.Array  # (..., nv) rad, joint angles
    sigma_min: jax.Array  # (...,) rad, smallest set-based task value (joint-limit margin; >= 0 inside)
    ori_error: jax.Array  # (...,) |e_o| = sin(half the angle) between the tool and R_POINT


#: The rules of :class:`ReachParams`.
REACH_SPEC = ParamSpec(
    ReachParams,
    {
        "action_period_s": Real(0.0, lo_open=True),
        "move_s": Real(0.0, lo_open=True),
        "standoff_m": Real(0.0),
        "back_off_m": Real(0.0),
        "dt_s": Real(0.0, lo_open=True),
        "cells_m": Real(shape=(None, None, 3)),
        "ik": Nested(srmtp.IKParams),
    },
    rules=[
        Rule(("move_s", "action_period_s"), lambda m, p: m <= p, "move_s must be <= action_period_s"),
        Rule(("dt_s", "move_s"), lambda d, m: d <= m, "dt_s must be <= move_s"),
        Rule(
            ("dt_s", "ik.dt_s"),
            lambda d, i: np.abs(d - i) <= 1e-6 * d,
            "ik.dt_s must equal dt_s (relative 1e-6)",
        ),
    ],
)


def reach_params(
    action_period_s: float = jaquier.ACTION_PERIOD_S,
    move_s: float = 1.0,
    standoff_m: float = 0.05,
    back_off_m: float = 0.10,
    dt_s: float = 0.01,
    cells_m=None,
    ik: srmtp.IKParams | None = None,
    dtype: jnp.dtype = jnp.float32,
) -> ReachParams:
    """Validated :class:`ReachParams` (scalars or arrays that broadcast to one batch shape).

    Rules: :data:`REACH_SPEC`. ``cells_m`` ((rows, cols, 3) m, finite) defaults to the
    cells of the ``wam_board`` scene; ``ik`` to ``srmtp.ik_params`` with ``k_pos = k_ori = 5`` 1/s and
    ``dt_s``. A given ``ik`` must have ``ik.dt_s == dt_s`` (relative 1e-6).
    """
    if ik is None:
        dt = REACH_SPEC.fields["dt_s"].check("dt_s", dt_s)
        ik = srmtp.ik_params(k_pos=5.0, k_ori=5.0, dt_s=dt, dtype=dtype)
    values = {
        "action_period_s": action_period_s,
        "move_s": move_s,
        "standoff_m": standoff_m,
        "back_off_m": back_off_m,
        "dt_s": dt_s,
        "cells_m": board_cells_m() if cells_m is None else cells_m,
        "ik": ik,
    }
    return REACH_SPEC.build(values, dtype)


def action_steps(params: ReachParams) -> int:
    """Control steps per action, ``round(action_period_s / dt_s)`` (concrete params; one for a batch)."""
    ratio = np.asarray(params.action_period_s, np.float64) / np.asarray(params.dt_s, np.float64)
    steps = np.unique(np.rint(ratio).astype(np.int64))
    if steps.size != 1 or steps[0] < 1:
        raise InvalidParameter(
            "action_period_s", steps.tolist(), "action_period_s / dt_s must round to one count >= 1"
        )
    return int(steps[0])


@functools.lru_cache(maxsize=1)
def board_cells_m() -> np.ndarray:
    """(5, 5, 3) m cell centres of the ``wam_board`` scene (row 0 = top, column 0 = the robot's left)."""
    return grid_cells(load_model("wam_board"))


@functools.lru_cache(maxsize=1)
def reach_model() -> srmtp.IKModel:
    """The WAM's IK model for the task: pointer site, recursive law, fast solver, Table 1 limits.

    ``srmtp.ik_model`` reads the model's (manufacturer's) joint ranges; the joint-limit set tasks here
    use seed 001's Table 1 limits (:func:`bcijax.robots.wam_experiment_limits`, never wider). Whole-arm
    clearance to the floor and the board, except the pointer against the board it points at (it starts
    12.9 mm into it).
    """
    mj = load_model("wam_board")
    model = srmtp.ik_model(
        mj, TOOL_SITE["wam"], law="recursive", exclude=(("pointer", "board"),), solver="cholesky"
    )
    limits = wam_experiment_limits(mj)
    return dataclasses.replace(
        model,
        lower=tuple(float(limits.lower_rad[i]) for i in model.limited),
        upper=tuple(float(limits.upper_rad[i]) for i in model.limited),
    )


def cell_target_m(params: ReachParams, rc: jax.Array) -> jax.Array:
    """(3,) m pointer target of cell ``rc = (row, col)``: ``cells_m[r, c] - (standoff_m, 0, 0)``.

    Indices are clipped into the grid (validate them beforehand with :func:`check_episode`).
    """
    rows, cols = params.cells_m.shape[-3:-1]
    r = jnp.clip(rc[0], 0, rows - 1)
    c = jnp.clip(rc[1], 0, cols - 1)
    offset = jnp.stack(
        [params.standoff_m, jnp.zeros_like(params.standoff_m), jnp.zeros_like(params.standoff_m)]
    )
    return params.cells_m[r, c] - offset


def reach_step(
    model: srmtp.IKModel,
    params: ReachParams,
    q: jax.Array,
    p_from_m: jax.Array,
    p_to_m: jax.Array,
    k: jax.Array,
    t0_s: jax.Array,
) -> tuple[jax.Array, ReachLog]:
    """Control step ``k`` of a move ``p_from -> p_to`` at the measured joints ``q``: the IK's joint
    velocities (nv,) rad/s and the step's :class:`ReachLog` row (the in-graph moves and the
    host-stepped runner share it)."""
    dtype = params.dt_s.dtype
    R_target = jnp.asarray(R_POINT, dtype)
    t = k * params.dt_s
    p_ref, v_ref, _ = profile.segment(p_from_m, p_to_m, t, params.move_s)
    frame = kinematics.site_jacobian(model.kin, q, model.tool_site)  # shared with the IK
    out = srmtp.step(model, params.ik, q, p_ref + v_ref / params.ik.k_pos, R_target, frame)
    return out.qdot, ReachLog(t0_s + t, p_ref, frame[0], q, jnp.min(out.sigma), out.ori_error)


def _move(
    model: srmtp.IKModel,
    params: ReachParams,
    plant: Plant,
    plant_state,
    p_from_m: jax.Array,
    p_to_m: jax.Array,
    steps: int,
    t0_s: jax.Array,
):
    """:func:`move` on a plant state: returns the final plant state and the (steps,) log."""
    dtype = params.dt_s.dtype
    p_from_m, p_to_m = jnp.asarray(p_from_m, dtype), jnp.asarray(p_to_m, dtype)

    def body(x, k):
        qdot, log = reach_step(model, params, plant.position(x).astype(dtype), p_from_m, p_to_m, k, t0_s)
        return plant.step(x, qdot, params.dt_s), log

    return jax.lax.scan(body, plant_state, jnp.arange(steps, dtype=dtype))


def move(
    model: srmtp.IKModel,
    params: ReachParams,
    q_rad: jax.Array,
    p_from_m: jax.Array,
    p_to_m: jax.Array,
    steps: int,
    t0_s: jax.Array = 0.0,
    plant: Plant = KINEMATIC,
) -> tuple[jax.Array, ReachLog]:
    """One profiled move of the pointer ``p_from -> p_to`` ((3,) m each) over ``move_s``, then a hold:
    ``steps`` (static) control steps from joint angles ``q_rad`` (nv,) rad.

    The IK tracks ``p_ref + v_ref / k_pos`` with the orientation :data:`R_POINT`; ``plant`` (static,
    :class:`bcijax.sim.plant.Plant`, default the kinematic ``q <- q + qdot dt_s``) turns the IK's joint
    velocities into the next state: ``x = plant.init(q_rad)``, ``x <- plant.step(x, qdot, dt_s)``, ``q
    = plant.position(x)``. Returns the final ``q`` (nv,) and the (steps,) log (``time_s`` from ``t0_s``).
    """
    dtype = params.dt_s.dtype
    x, log = _move(model, params, plant, plant.init(jnp.asarray(q_rad, dtype)), p_from_m, p_to_m, steps, t0_s)
    return plant.position(x), log


def execute_action(
    model: srmtp.IKModel,
    params: ReachParams,
    q_rad: jax.Array,
    from_rc: jax.Array,
    to_rc: jax.Array,
    steps: int,
    t0_s: jax.Array = 0.0,
    plant: Plant = KINEMATIC,
) -> tuple[jax.Array, ReachLog]:
    """One action of the protocol: from cell ``from_rc`` to the neighbouring ``to_rc`` (int (2,) each).

    ``from_rc == to_rc`` is goal-reached: the reference holds (no motion; the seed's beep). ``steps``
    (static) is :func:`action_steps`, ``plant`` (static) as in :func:`move`. Returns the new ``q`` (nv,)
    and a (steps,) :class:`ReachLog`.
    """
    from_m, to_m = cell_target_m(params, from_rc), cell_target_m(params, to_rc)
    return move(model, params, q_rad, from_m, to_m, steps, t0_s, plant)


def arm_episode(
    model: srmtp.IKModel,
    params: ReachParams,
    q_rad: jax.Array,
    states_rc: jax.Array,
    n_steps: jax.Array,
    goal_rc: jax.Array,
    steps: int,
    plant: Plant = KINEMATIC,
) -> tuple[jax.Array, ReachLog]:
    """The arm through a whole episode: ``T`` actions, then "go back and forth" (Algorithm 2).

    ``states_rc`` (T+1, 2) int: the visited grid states (row, col), state k+1 after action k; the first
    ``n_steps`` (() int) actions are executed, the later ones are holds at ``states_rc[n_steps]``. Then
    the pointer backs off ``back_off_m`` along -x from that state's target and points at ``goal_rc``
    ((2,) int), one action period each. ``q_rad`` (nv,) is the start (pointing at ``states_rc[0]``,
    e.g. :func:`start_configuration` for the centre cell), ``steps`` (static) :func:`action_steps`;
    ``plant`` (static, :func:`move`) keeps its state across the moves.

    Returns the final ``q`` and a :class:`ReachLog` shaped (T + 2, steps, ...): row k < T is action k,
    row T the back-off, row T + 1 the pointing at the goal.
    """
    p_from, p_to = episode_moves(params, states_rc, n_steps, goal_rc)
    q, log, _ = moves(model, params, q_rad, p_from, p_to, steps, plant)
    return q, log


def moves(
    model: srmtp.IKModel,
    params: ReachParams,
    q_rad: jax.Array,
    p_from_m: jax.Array,
    p_to_m: jax.Array,
    steps: int,
    plant: Plant = KINEMATIC,
):
    """``M`` profiled moves ``p_from -> p_to`` ((M, 3) m each), one action period (``steps`` control
    steps, static) each, on one plant state from ``q_rad``: the final ``q``, the (M, steps) log and the
    plant's :class:`~bcijax.sim.plant.PlantEvents`."""
    period_s = steps * params.dt_s

    def one(x, move_k):
        i, a, b = move_k
        return _move(model, params, plant, x, a, b, steps, i * period_s)

    index = jnp.arange(p_from_m.shape[0], dtype=params.dt_s.dtype)
    x0 = plant.init(jnp.asarray(q_rad, params.dt_s.dtype))
    x, log = jax.lax.scan(one, x0, (index, p_from_m, p_to_m))
    return plant.position(x).astype(params.dt_s.dtype), log, plant.events(x)


def episode_moves(
    params: ReachParams, states_rc: jax.Array, n_steps: jax.Array, goal_rc: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """The ``T + 2`` moves of :func:`arm_episode`: ``(p_from, p_to)``, (T+2, 3) m each (the actions,
    the back-off, the pointing at the goal)."""
    states_rc = jnp.asarray(states_rc, jnp.int32)
    T = states_rc.shape[0] - 1
    n = jnp.clip(jnp.asarray(n_steps, jnp.int32), 0, T)
    k = jnp.arange(T)
    targets = jax.vmap(lambda rc: cell_target_m(params, rc))(states_rc)  # (T+1, 3)
    last = targets[n]
    back = last - jnp.stack([params.back_off_m, 0 * params.back_off_m, 0 * params.back_off_m])
    goal = cell_target_m(params, jnp.asarray(goal_rc, jnp.int32))
    p_from = jnp.concatenate([targets[jnp.minimum(k, n)], last[None], back[None]])  # (T+2, 3)
    p_to = jnp.concatenate([targets[jnp.minimum(k + 1, n)], back[None], goal[None]])
    return p_from, p_to


def check_episode(states_rc, n_steps, goal_rc, rows: int = 5, cols: int = 5):
    """Validated ``(states_rc (T+1, 2), n_steps, goal_rc (2,))``, int32 NumPy, for :func:`arm_episode`.

    Cells inside the grid, ``0 <= n_steps <= T``, and every executed action a move to a 4-neighbour or
    a goal-reached (the same cell).
    """
    states = np.asarray(states_rc)
    if states.ndim != 2 or states.shape[0] < 1 or states.shape[1] != 2:
        raise InvalidParameter("states_rc", states.shape, "must be (T+1, 2) (row, col) grid states")
    check_range("states_rc", states[:, 0], 0, rows - 1)
    check_range("states_rc", states[:, 1], 0, cols - 1)
    goal = np.asarray(goal_rc)
    if goal.shape != (2,) or not (0 <= goal[0] < rows and 0 <= goal[1] < cols):
        raise InvalidParameter(
            "goal_rc", goal.tolist(), f"must be a (row, col) cell of the {rows}x{cols} grid"
        )
    n = int(check_range("n_steps", n_steps, 0, states.shape[0] - 1))
    if n != n_steps:
        raise InvalidParameter("n_steps", n_steps, "must be an integer")
    jumps = np.abs(np.diff(states[: n + 1], axis=0)).sum(axis=1)
    if np.any(jumps > 1):
        k = int(np.flatnonzero(jumps > 1)[0])
        raise InvalidParameter(
            "states_rc", states[k : k + 2].tolist(), f"action {k} must move to a 4-neighbour or stay"
        )
    return states.astype(np.int32), np.int32(n), goal.astype(np.int32)


def start_configuration(
    params: ReachParams | None = None, tol_m: float = 1e-4, tol_ori: float = 1e-3
) -> jax.Array:
    """Joint angles (nv,) rad pointing at the centre cell, from the seed's initial joint position.

    "Go to Start location" (Algorithms 1-2): from :data:`INITIAL_Q_RAD` the pointer moves with the
    profile to the centre cell's target in the pointing orientation, and holds for a second period.
    Raises :class:`bcijax.errors.BcijaxError` if the pose is not reached within ``tol_m`` (position)
    and ``tol_ori`` (``|e_o|``) or a Table 1 limit was crossed (by more than 1e-3 rad).
    """
    params = reach_params() if params is None else params
    if np.ndim(params.dt_s):
        raise InvalidParameter("params", np.shape(params.dt_s), "start_configuration takes one set of params")
    model = reach_model()
    q0 = jnp.asarray(INITIAL_Q_RAD, params.dt_s.dtype)
    p0, _ = kinematics.site_pose(model.kin, q0, model.tool_site)
    target = cell_target_m(params, jnp.asarray(CENTRE_RC))
    q, log = _start_fn(model, 2 * action_steps(params))(params, q0, p0, target)
    p, R = kinematics.site_pose(model.kin, q, model.tool_site)
    pos_error = float(jnp.linalg.norm(p - target))
    ori_error = float(jnp.linalg.norm(quaternion.orientation_error(jnp.asarray(R_POINT, R.dtype), R)))
    sigma_min = float(jnp.min(log.sigma_min))
    if not (pos_error <= tol_m and ori_error <= tol_ori and sigma_min >= -1e-3):
        raise BcijaxError(
            f"the WAM did not reach the centre cell from {INITIAL_Q_RAD}: position error {pos_error:.3g} m, "
            f"orientation error {ori_error:.3g}, smallest joint-limit margin {sigma_min:.3g} rad"
        )
    return q


@functools.lru_cache(maxsize=4)
def _start_fn(model: srmtp.IKModel, steps: int):
    return jax.jit(lambda params, q, a, b: move(model, params, q, a, b, steps))
