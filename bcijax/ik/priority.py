"""The priority logic that both solvers share (:mod:`bcijax.ik.srmtp`, SVD; :mod:`bcijax.ik.fast`,
Cholesky): input validation, the common opening of a step and its common end (mode selection,
saturation). The algorithm is described in :mod:`bcijax.ik.srmtp`; the solvers differ only in their
linear algebra, passed in as ``solve(active)``.

The IK by concept: :mod:`bcijax.ik.model` (parameters, robot model, hierarchy), :mod:`bcijax.ik.tasks`
(the set-based tasks and their named layout), :mod:`bcijax.ik.clearance` (whole-arm distances),
:mod:`bcijax.ik.modes` (mode selection), :mod:`bcijax.ik.saturation` (joint velocity and acceleration
limits), this module, and the two backends. The names users need are re-exported here and in
:mod:`bcijax.ik.srmtp`.

Shapes follow :mod:`bcijax.ik.kinematics`: ``q`` (nv, ...), ``p_target`` (3, ...), ``R_target``
(3, 3, ...), with optional trailing batch axes (the SVD solver uses none, vmap it instead).

**Solver contract.** ``solve(ctx, active)`` (``ctx`` a :class:`Context`; ``active=None`` the all-free
mode) returns the task-priority solution of one mode as its parts, ``(n_parts, nv, ...)``: part 0 the
set-based level's velocity, part ``k`` the velocity added by the equality level ``k`` (``qdot = sum
of the parts`` before saturation); :func:`finish` hands them to :func:`bcijax.ik.modes.select_mode`
and :func:`bcijax.ik.saturation.command`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.ik import kinematics, modes, quaternion, saturation
from bcijax.ik.model import (  # noqa: F401  (re-exported)
    LEVELS,
    IKModel,
    IKParams,
    check_levels,
    ik_model,
    ik_params,
)
from bcijax.ik.modes import select_mode  # noqa: F401  (re-exported)
from bcijax.ik.saturation import saturate  # noqa: F401  (re-exported)
from bcijax.ik.tasks import SetTasks, TaskLayout, set_tasks, task_layout  # noqa: F401  (re-exported)


class IKOutput(NamedTuple):
    """One IK step."""

    qdot: jax.Array  # (nv,) rad/s, saturated joint velocities
    active: jax.Array  # (n_set,) bool, the set-based tasks of the selected mode
    sigma: jax.Array  # (n_set,) set-based task values at q
    pos_error_m: jax.Array  # () m, |p_d - p|
    ori_error: jax.Array  # () |e_o| (= sin of half the rotation angle to the target)
    invalid: jax.Array  # () bool, q or the target was not valid (see valid_inputs): then qdot = 0


#: Largest entry of ``|R^T R - I|`` and of ``|det R - 1|`` for a target rotation to count as a rotation.
ROTATION_TOL = 1e-4


def valid_inputs(q: jax.Array, p_target: jax.Array, R_target: jax.Array) -> jax.Array:
    """True where ``q`` (nv, ...) and ``p_target`` (3, ...) are finite and ``R_target`` (3, 3, ...) is a
    rotation: ``max |R^T R - I| <= ROTATION_TOL`` and ``|det R - 1| <= ROTATION_TOL`` (jit-safe; trailing
    batch axes allowed, the result has the batch shape)."""
    R = R_target
    gram = sum(R[k][:, None] * R[k][None, :] for k in range(3))  # R^T R, (3, 3, ...)
    eye = jnp.eye(3, dtype=R.dtype)[(...,) + (None,) * (R.ndim - 2)]
    det = (
        R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1])
        - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
        + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0])
    )
    ortho = jnp.max(jnp.abs(gram - eye), axis=(0, 1)) <= ROTATION_TOL  # False if any entry is NaN
    return (
        jnp.all(jnp.isfinite(q), axis=0)
        & jnp.all(jnp.isfinite(p_target), axis=0)
        & ortho
        & (jnp.abs(det - 1) <= ROTATION_TOL)
    )


def check_target(p_target, R_target) -> None:
    """Raise :class:`~bcijax.errors.InvalidParameter` unless ``p_target`` (..., 3) m is finite and
    ``R_target`` (..., 3, 3) is a rotation matrix (within :data:`ROTATION_TOL`); concrete values only."""
    p = np.asarray(p_target, np.float64)
    R = np.asarray(R_target, np.float64)
    if p.shape[-1:] != (3,) or not np.all(np.isfinite(p)):
        raise InvalidParameter("p_target", p.tolist(), "must be a finite 3-vector (m)")
    if R.shape[-2:] != (3, 3) or not np.all(np.isfinite(R)):
        raise InvalidParameter("R_target", R.tolist(), "must be a finite 3x3 rotation matrix")
    gram_err = np.max(np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)), axis=(-2, -1))
    det_err = np.abs(np.linalg.det(R) - 1)
    bad = (gram_err > ROTATION_TOL) | (det_err > ROTATION_TOL)
    if np.any(bad):
        i = np.unravel_index(np.argmax(bad), bad.shape) if bad.ndim else ()
        raise InvalidParameter(
            "R_target",
            R[i].tolist(),
            f"must be a rotation: max |R^T R - I| <= {ROTATION_TOL:g} and |det R - 1| <= {ROTATION_TOL:g}, "
            f"got {float(np.asarray(gram_err)[i]):.3g} and {float(np.asarray(det_err)[i]):.3g}",
        )


def _is_concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


def drive_gain(params: IKParams) -> jax.Array:
    """The rate gain of an active set-based task that is outside its set (``sigma < 0``): it is driven
    back at ``drive_gain * (-sigma)``, with ``drive_gain = max(k_pos, 1 / dt_s)``: at least back to its
    boundary within one step, the one-step look-ahead that a free task must pass. With ``k_pos`` alone
    (``k_pos dt_s`` is 0.04 at the defaults) the second-order motion of a frozen task over a step at
    joint-speed limits settles at a depth of about ``drift / (k_pos dt_s)``, growing as the gain
    falls: in the held-out run of ``tests/test_ik_boundary.py`` (clearance 0, activation 2 mm, 1,000
    steps, both solvers) the worst MuJoCo distance at ``k_pos = 0.1`` was -0.47 mm with ``k_pos``
    alone and -0.02 mm with this gain (docs/ik.md, "No contact at the set boundary")."""
    return jnp.maximum(params.k_pos, 1.0 / params.dt_s)


class Opening(NamedTuple):
    """What a step needs before its mode selection (:func:`opening`); trailing batch axes allowed."""

    valid: jax.Array  # (...) bool, the input passed valid_inputs
    p: jax.Array  # (3, ...) m, tool position
    p_target: jax.Array  # (3, ...) m, the target (the current position where not valid)
    e_o: jax.Array  # (3, ...) orientation error e_o(R_target, R) (0 where not valid)
    tasks: SetTasks  # the set-based tasks at q
    levels: list  # [(J_k (m_k, nv, ...), xdot_k (m_k, ...))] of the equality tasks, highest first
    q: jax.Array | None = None  # (nv, ...) rad, the joint angles (0 where not valid)


def opening(
    model: IKModel,
    params: IKParams,
    q: jax.Array,
    p_target: jax.Array,
    R_target: jax.Array,
    frame: tuple[jax.Array, jax.Array, jax.Array] | None = None,
) -> Opening:
    """The common start of a step: validation, the tool frame, the equality tasks and the set tasks.

    ``xdot = [k_pos (p_target - p); k_ori e_o(R_target, R)]``, split into ``model.levels``. On
    concrete targets :func:`check_target` raises; inside jit an invalid input is replaced by the
    current pose (``q`` by 0) and flagged (``valid``), so that nothing non-finite reaches the solve.
    ``frame``: the tool's ``kinematics.site_jacobian`` at ``q``, when the caller has computed it.
    """
    if _is_concrete(p_target, R_target):
        check_target(p_target, R_target)
    valid = valid_inputs(q, p_target, R_target)
    q = jnp.where(valid[None], q, 0.0)
    p, R, J = kinematics.site_jacobian(model.kin, q, model.tool_site) if frame is None else frame
    p_target = jnp.where(valid[None], p_target, p)
    R_target = jnp.where(valid[None, None], R_target, R)
    e_o = jnp.moveaxis(  # quaternion works batch-first
        quaternion.orientation_error(
            jnp.moveaxis(R_target, (0, 1), (-2, -1)), jnp.moveaxis(R, (0, 1), (-2, -1))
        ),
        -1,
        0,
    )
    xdot = jnp.concatenate([params.k_pos * (p_target - p), params.k_ori * e_o])
    levels = [(J[LEVELS[name]], xdot[LEVELS[name]]) for name in model.levels]
    tasks = set_tasks(model, params, q, tool=(p, J[:3]))
    return Opening(valid, p, p_target, e_o, tasks, levels, q)


class Context(NamedTuple):
    """Everything a solver's ``solve`` and ``rate`` need for one step (trailing batch axes allowed):
    what :func:`finish` passes them, and gathers per arm for the compacted search."""

    params: IKParams
    tasks: SetTasks
    levels: list  # Opening.levels
    q: jax.Array | None  # (nv, ...) rad
    previous: IKOutput | None  # the last step's output, broadcast to the batch (None at the first step)
    extra: object = None  # the solver's own per-step data (e.g. the levels' pseudo-inverse steps)


def _per_arm(ctx: Context, batch: tuple[int, ...]):
    """``(data, rebuild)``: the batch-last leaves of ``ctx`` (the IKParams fields given per arm, every
    other array) and the function that puts a gathered ``data`` back into a :class:`Context`."""
    per_arm = {k: v for k, v in ctx.params._asdict().items() if jnp.shape(v) == batch}
    data = ctx._replace(params=per_arm)

    def rebuild(d: Context) -> Context:
        return d._replace(params=ctx.params._replace(**d.params))

    return data, rebuild


def _broadcast_previous(previous: IKOutput | None, tasks: SetTasks, nv: int) -> IKOutput | None:
    """``previous`` with its ``qdot`` and ``active`` (the only fields a step reads) broadcast to the
    batch, so that every leaf can be gathered per arm; the other fields are placeholders."""
    if previous is None:
        return None
    batch = tasks.sigma.shape[1:]
    qdot = jnp.broadcast_to(jnp.asarray(previous.qdot, tasks.G.dtype), (nv, *batch))
    active = jnp.broadcast_to(jnp.asarray(previous.active, bool), tasks.sigma.shape)
    flag = jnp.zeros(batch, bool)
    zero = jnp.zeros(batch, tasks.G.dtype)
    return IKOutput(qdot, active, tasks.sigma, zero, zero, flag)


def finish(
    model: IKModel,
    params: IKParams,
    o: Opening,
    solve,
    rate,
    previous: IKOutput | None = None,
    extra=None,
) -> IKOutput:
    """The common end of a step: :func:`~bcijax.ik.modes.select_mode`, then
    :func:`~bcijax.ik.saturation.command`; ``qdot = 0`` where the input was not valid.

    ``solve(ctx, active)``: the parts of the solver's task-priority solution of one mode (see the
    module docstring), ``active=None`` for the all-free mode (known statically, so a solver may skip
    its set-based level); ``rate(ctx, v) = G v``; ``ctx`` a :class:`Context`, ``extra`` its solver
    data. ``previous``: the last step's output (None at the first step).

    A batch-last batch (one trailing axis, at least :data:`~bcijax.ik.modes.COMPACT_MIN_BATCH` arms)
    solves the all-free mode for every arm and searches only the arms whose all-free mode violates a
    task, gathered into chunks (:func:`~bcijax.ik.modes.compacted`): the search runs as long as the
    longest arm's, but on a chunk, not on the whole batch.
    """
    layout = task_layout(model, params.sphere_radii_m.shape[-1])
    ctx = Context(params, o.tasks, o.levels, o.q, _broadcast_previous(previous, o.tasks, model.kin.nv), extra)

    def command(c: Context, parts):
        return saturation.command(model, c.params, parts, c.previous, c.q)

    def select(c: Context, start):
        return modes.select_mode(
            c.params,
            c.tasks,
            layout,
            lambda a: solve(c, a),
            lambda p: command(c, p),
            lambda v: rate(c, v),
            c.previous,
            search=model.mode_search,
            start=start,
        )

    free_parts = solve(ctx, None)
    batch = o.tasks.sigma.shape[1:]
    capacity = modes.compaction_capacity(batch)
    if capacity is None:
        active, parts = select(ctx, free_parts)
    else:
        cand = modes.candidates(params, o.tasks, ctx.previous)
        need = modes.needs_search(
            params, o.tasks, cand, lambda p: command(ctx, p), lambda v: rate(ctx, v), free_parts
        )
        data, rebuild = _per_arm(ctx, batch)
        free_active = jnp.zeros(o.tasks.sigma.shape, bool)
        effort = jnp.sum(cand, axis=0)  # the search's length grows with the candidates
        active, parts = modes.compacted(
            lambda d, start: select(rebuild(d), start), data, need, free_active, free_parts, capacity, effort
        )
    qdot = jnp.where(o.valid[None], command(ctx, parts), 0.0)
    pos_error = jnp.sqrt(jnp.sum((o.p_target - o.p) ** 2, axis=0))
    ori_error = jnp.sqrt(jnp.sum(o.e_o * o.e_o, axis=0))
    return IKOutput(qdot, active, o.tasks.sigma, pos_error, ori_error, ~o.valid)
