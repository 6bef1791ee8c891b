"""Set-based singularity-robust multiple task-priority (SRMTP) differential IK (first, reference form).

Seed 000 moves its arm with the set-based task-priority IK of Moe et al. 2016 ("Set-based tasks within
the singularity-robust multiple task-priority inverse kinematics framework"). This module implements
it for one arm, as a pure function of the joint angles and the targets; vmap it over arms and over
every field of :class:`IKParams`.

**Hierarchy** (strict priorities, highest first)::

    level 0: the active set-based tasks (joint limits, distances)       A qdot = xdot_A
    then the equality tasks ``IKModel.levels``, by default the pose     J qdot = [k_p (p_d - p);
             as one level (6 rows); or e.g. position (3), then                    k_o e_o(R_d, R)]
             orientation (3): ``levels=("position", "orientation")``
    SRMTP (default, Moe et al. 2016 / Antonelli):  qdot = A^# xdot_A + sum_k N_{k-1} J_k^# xdot_k
    recursive (``law="recursive"``, Siciliano-Slotine):
        qdot_k = qdot_{k-1} + (J_k N_{k-1})^# (xdot_k - J_k qdot_{k-1})
    N_{k-1} = I - J_{A,k-1}^+ J_{A,k-1}, with J_{A,k-1} = [A; J_1; ...; J_{k-1}] (augmented projectors)

With the pose as one level the two laws coincide whenever no set-based task is active. With position
above orientation, SRMTP can stall the orientation at a non-zero error (an equilibrium where
``J_o^# e_o`` lies in the row space of the position task), which the recursive law avoids; both
keep strict priority.

``^#`` is a damped pseudo-inverse with variable damping per singular value (Nakamura & Hanafusa,
Chiaverini): ``lambda^2 = lambda_max^2 (1 - (s / eps)^2)`` for ``s < eps``, else 0; ``^+`` is the exact
pseudo-inverse (singular values below ``rank_tol`` dropped), so priorities stay strict.

**Set-based tasks.** Each is a scalar ``sigma_j(q) >= 0`` with gradient row ``g_j``: the distance of
joint i to its lower (``q_i - lower_i - margin``) and upper (``upper_i - margin - q_i``) limit; for
every moving collision geom of the arm (a capsule) and every static obstacle of the scene or the user
(:func:`bcijax.ik.clearance.build_pairs`), their surface distance minus ``clearance_m``, with the
distance Jacobian ``n^T J_p(p*)`` at the closest point; every arm geom's surface distance to each
spherical obstacle of the parameters (radius including the clearance); optionally (``workspace_box``)
the tool's distance to each face of a box. :func:`task_layout` names every row.

Following Moe et al., a set-based task is inactive while it is inside its set. It is *activated* when
it is within its activation threshold ``a_j`` and the current solution would move it out of the set
(``g_j qdot < 0``), or when one step of the velocity the current solution commands (the saturated
``qdot``) would cross the boundary. At most one limit of a joint is active: the one the joint moves
towards when both would activate in one pass, and none while the other is active (two active limits
would freeze the joint from both sides; the old rule could select that mode and move the joint
*against* the task). An active task is frozen (``xdot_j = 0``), or driven back at rate
``k_p * (-sigma_j)`` if it is already outside.

Mode selection (:mod:`bcijax.ik.modes`) is Moe et al.'s ordered search: the candidates are the tasks
within their threshold (``(1 + activation_hysteresis) a_j`` for a task active in the previous step);
the modes over the first ``modes.MAX_CANDIDATES`` of them are tried with the fewest frozen tasks first
(then by priority), starting with none active, and the first whose commanded velocity keeps every free
candidate in its set (``g_j qdot >= 0`` and the one-step look-ahead) is taken; greedy passes then
handle the candidates beyond the cap and the look-ahead of the other tasks. Fixed shapes (one
``while_loop`` for both); with no violated task, one solve. ``IKModel.mode_search = "greedy"`` selects the old
rule (every violated task activated in each pass, never released): admissible too, but not Moe's
first admissible mode, and it can freeze tasks that Moe's leaves free.

**Saturation.** The result is scaled as a whole (direction kept) so that ``|qdot_i| <= vmax_i``;
scaling does not change the sign of any task velocity, so admissibility is kept.

The shared parts (parameters, model, set tasks, validation, mode selection, saturation) live in
:mod:`bcijax.ik.priority` and are re-exported here. This is the reference form (``solver="svd"``):
it uses SVDs (skipped for the set-based level while
only joint-limit tasks are active) and is written for clarity. ``bcijax.ik.reference`` reimplements
it in NumPy. ``solver="cholesky"`` selects :mod:`bcijax.ik.fast`: the same algorithm with Gram
solves, uniform damping and batch-last shapes, equal to this form wherever no singular value is below
``damping_eps``. ``benchmarks/bench_ik.py`` and ``benchmarks/compare_ik.py`` compare both with mink
and pink (``docs/ik.md``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from bcijax.ik import fast, kinematics, native_batch, quaternion  # noqa: F401  (kinematics, quaternion: re-exported)
from bcijax.ik.priority import (  # noqa: F401  (re-exported: the public names of the IK)
    LEVELS,
    ROTATION_TOL,
    IKModel,
    IKOutput,
    IKParams,
    Opening,
    SetTasks,
    TaskLayout,
    check_levels,
    check_target,
    drive_gain,
    finish,
    ik_model,
    ik_params,
    opening,
    saturate,
    select_mode,
    set_tasks,
    task_layout,
    valid_inputs,
)
from bcijax.sim.plant import KINEMATIC, Plant


def pinv_and_projector(
    M: jax.Array, damping_max: jax.Array, eps: jax.Array, tol: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """``(M^#, I - M^+ M)`` from one SVD.

    ``M^#``: variable damping per singular value, ``lambda^2 = damping_max^2 (1 - (s / eps)^2)`` for
    ``s < eps``; singular values ``<= tol`` give 0. The projector uses the exact pseudo-inverse (rank by
    ``tol``), so the levels below stay strictly in the null space.
    """
    U, s, Vt = jnp.linalg.svd(M, full_matrices=True)
    m, n = M.shape[-2], M.shape[-1]
    r = min(m, n)
    s = s[:r]
    pinv = (Vt[:r].T * _damped_inverse(s, damping_max, eps, tol)) @ U[:, :r].T
    projector = jnp.eye(n, dtype=M.dtype) - (Vt[:r].T * (s > tol).astype(M.dtype)) @ Vt[:r]
    return pinv, projector


def damped_pinv(M: jax.Array, damping_max: jax.Array, eps: jax.Array, tol: jax.Array) -> jax.Array:
    """``M^#`` as in :func:`pinv_and_projector`, from a thin SVD (no projector needed)."""
    U, s, Vt = jnp.linalg.svd(M, full_matrices=False)
    return (Vt.T * _damped_inverse(s, damping_max, eps, tol)) @ U.T


def _damped_inverse(s: jax.Array, damping_max: jax.Array, eps: jax.Array, tol: jax.Array) -> jax.Array:
    """``s / (s^2 + lambda^2(s))`` with the variable damping; 0 for ``s <= tol`` (no NaN either way)."""
    keep = s > tol
    lam2 = jnp.where(s < eps, damping_max**2 * (1 - (s / eps) ** 2), 0.0)
    return jnp.where(keep, s / jnp.where(keep, s * s + lam2, 1.0), 0.0)


def null_projector(M: jax.Array, tol: jax.Array) -> jax.Array:
    """``I - M^+ M``: the orthogonal projector onto the null space of ``M`` (rank by ``tol``)."""
    one = jnp.ones((), M.dtype)
    return pinv_and_projector(M, 0 * one, one, tol)[1]


def _solve(model: IKModel, params: IKParams, active, tasks, levels, level_pinvs):
    """The task-priority solution for one mode as its parts (n_levels + 1, nv): the set-based level's
    velocity, then what each of ``levels`` adds, in order.

    ``level_pinvs`` holds ``J_k^#`` of every level: under SRMTP they do not depend on the mode, so
    :func:`step` computes them once, outside the mode selection.
    """
    p = params
    all_free = active is None  # known statically: nothing frozen, the projector is I
    if all_free:
        active = jnp.zeros(tasks.sigma.shape, bool)
    A = tasks.G * active[:, None].astype(tasks.G.dtype)
    xdot_A = jnp.where(active, drive_gain(p) * jnp.maximum(-tasks.sigma, 0.0), 0.0)
    joints = task_layout(model, p.sphere_radii_m.shape[-1]).joints

    def joint_rows_only(A):
        # the active rows are distinct +-unit vectors (select_mode never activates both limits of a
        # joint): A^+ = A^T exactly (singular values 1, never damped) and I - A^T A is diagonal, its
        # entries clipped at 0 so that the projector is one even then
        return A.T, jnp.diag(1.0 - jnp.minimum(jnp.sum(A * A, axis=0), 1.0))

    def general(A):
        return pinv_and_projector(A, p.damping_max, p.damping_eps, p.rank_tol)

    # the SVD is needed only when a Cartesian set-based task is active (on one arm the branch not
    # taken costs nothing; under vmap both run)
    if all_free:
        A_pinv, N = joint_rows_only(A)
    else:
        A_pinv, N = jax.lax.cond(jnp.any(active[joints.stop :]), general, joint_rows_only, A)
    qdot = A_pinv @ xdot_A
    parts = [qdot]
    stacked = A
    for k, ((J, xdot), J_pinv) in enumerate(zip(levels, level_pinvs, strict=True)):
        if k > 0:
            N = null_projector(stacked, p.rank_tol)
        if model.law == "srmtp":
            part = N @ (J_pinv @ xdot)
        else:  # recursive: the level's own velocity, corrected for what the levels above already do
            part = damped_pinv(J @ N, p.damping_max, p.damping_eps, p.rank_tol) @ (xdot - J @ qdot)
        qdot = qdot + part
        parts.append(part)
        stacked = jnp.concatenate([stacked, J])
    return jnp.stack(parts)


def step(
    model: IKModel,
    params: IKParams,
    q: jax.Array,
    p_target: jax.Array,
    R_target: jax.Array,
    frame: tuple[jax.Array, jax.Array, jax.Array] | None = None,
    previous: IKOutput | None = None,
) -> IKOutput:
    """Joint velocities moving the tool towards ``(p_target, R_target)`` (world frame) under the set tasks.

    ``frame``: the tool's ``kinematics.site_jacobian`` at ``q``, when the caller has computed it.
    ``previous``: the output of the last step (its ``qdot`` and ``active``), None at the first.
    ``model.solver == "cholesky"`` runs :func:`bcijax.ik.fast.step` instead.

    Invalid input (``q`` or ``p_target`` not finite, ``R_target`` not a rotation, see
    :func:`~bcijax.ik.priority.valid_inputs`): called on concrete values, :func:`check_target` raises
    :class:`~bcijax.errors.InvalidParameter`; traced (inside jit), the step returns ``qdot = 0`` and
    ``invalid = True``, with the errors measured to the current pose.
    """
    if model.solver == "cholesky":  # batch-last under jax.vmap (bcijax.ik.native_batch)
        return native_batch.step(model, params, q, p_target, R_target, frame, previous)
    o = opening(model, params, q, p_target, R_target, frame)
    if model.law == "srmtp":  # J_k^# does not depend on the mode: once per step
        level_pinvs = [
            damped_pinv(Jk, params.damping_max, params.damping_eps, params.rank_tol) for Jk, _ in o.levels
        ]
    else:  # the recursive law pseudo-inverts J_k N_{k-1}, which does
        level_pinvs = [None] * len(o.levels)
    return finish(
        model,
        params,
        o,
        lambda ctx, a: _solve(model, ctx.params, a, ctx.tasks, ctx.levels, ctx.extra),
        lambda ctx, v: ctx.tasks.G @ v,
        previous,
        extra=level_pinvs,
    )


class RolloutLog(NamedTuple):
    """Per-step log of a closed-loop kinematic rollout (leading axis: time)."""

    q: jax.Array  # (T, nv) rad, joint angles at the start of each step
    sigma: jax.Array  # (T, n_set) set-based task values at q (>= 0 inside every set)
    active: jax.Array  # (T, n_set) bool, the selected mode
    pos_error_m: jax.Array  # (T,) m
    ori_error: jax.Array  # (T,)
    invalid: jax.Array  # (T,) bool, the step's input was invalid (qdot = 0)


def rollout(
    model: IKModel,
    params: IKParams,
    q0: jax.Array,
    p_target: jax.Array,
    R_target: jax.Array,
    n_steps: int,
    plant: Plant = KINEMATIC,
) -> tuple[jax.Array, RolloutLog]:
    """Closed loop of :func:`step` and a :class:`~bcijax.sim.plant.Plant` for ``n_steps`` control periods.

    The default plant is the kinematic one (ideal velocity tracking, ``q <- q + qdot dt``).

    Returns the final ``q`` and the log; vmap over starts and targets for a batch of runs. On concrete
    (not traced) targets, :func:`check_target` validates them first.
    """
    if not any(isinstance(x, jax.core.Tracer) for x in (p_target, R_target)):
        check_target(p_target, R_target)

    def body(carry, _):
        state, previous = carry
        q = plant.position(state)
        out = step(model, params, q, p_target, R_target, previous=previous)
        log = RolloutLog(q, out.sigma, out.active, out.pos_error_m, out.ori_error, out.invalid)
        return (plant.step(state, out.qdot, params.dt_s), out), log

    shapes = jax.eval_shape(lambda: step(model, params, q0, p_target, R_target))
    at_rest = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)  # first "previous": nothing active
    (state, _), log = jax.lax.scan(body, (plant.init(q0), at_rest), None, length=n_steps)
    return plant.position(state), log
