"""The batched fast path of the set-based IK: the algorithm of :mod:`bcijax.ik.srmtp` without SVDs.

Select it with ``ik_model(..., solver="cholesky")``; :func:`bcijax.ik.srmtp.step` then calls
:func:`step` here. The hierarchy and the laws are those of :mod:`bcijax.ik.srmtp`; the set-based
tasks, the mode selection and the saturation are shared (:mod:`bcijax.ik.priority`); only the linear
algebra differs:

- **Joint-limit tasks select columns.** An active joint-limit row is a signed unit vector, so the
  set-based level fixes that joint's velocity and its null-space projector is the diagonal
  ``D = diag(free joints)``.
- **Cartesian set-based rows, one at a time.** Each active Cartesian row ``g`` (a clearance pair, a
  sphere, a box face), in row order, updates the velocity and the projector by a rank-one (Greville)
  step: ``h = N g``, pivot ``p = g^T N g``, ``qdot <- qdot + h (d - g^T qdot) / (p + lambda^2)``,
  ``N <- N - h h^T / p``, starting from ``qdot`` of the joint rows and ``N = D``. For linearly
  independent rows this is exactly the block solution ``C^+`` of the rows together (on the free
  joints); a row whose pivot is at most ``rank_tol^2 + PIVOT_SLACK * eps * |g|^2`` lies in the span of
  the rows above it and is skipped (the SVD reference solves the block in the least-squares sense
  there). Damping is per row, ``lambda^2 = damping_max^2 (1 - p / eps^2)`` for ``p < eps^2``: for one
  active row ``p`` is its squared singular value, as in the reference. The rows are visited by a
  loop over the indices of those that some arm of the batch has active, in row order (usually none
  or a few), so the set level costs what its active rows cost, not a branch per row.
- **Every level's pseudo-inverse is a Gram solve.** ``M^# = M^T (M M^T + lambda^2 I)^{-1}``, with an
  unrolled Cholesky factorisation of the (at most 6x6) Gram matrix; the projector below a level is
  ``N <- N - M^T (M M^T)^{-1} M`` with ``M = J_k N`` (exact up to a floor, see below).
- **A level's damping is uniform, set by its smallest singular value.** ``lambda^2 = damping_max^2 (1 -
  (s_min / eps)^2)`` if ``s_min < eps``, else 0 (the Nakamura-Hanafusa / Maciejewski-Klein rule),
  applied to every direction. ``s_min^2`` is the Rayleigh quotient after three steps of inverse
  iteration on the Gram matrix, an upper bound of the true value. Hence, wherever every singular
  value is at least ``eps``, no damping is applied and the result equals the SVD reference; below
  ``eps`` the reference damps only the small singular values, this path damps all of them by the same
  (slightly smaller) amount.
- **Floor.** Every Gram matrix gets ``rank_tol^2 + u * trace`` added to its diagonal (``u`` the unit
  roundoff of the dtype) so that the factorisation never fails; in float64 this changes nothing
  measurable, in float32 it treats singular values below about ``3e-4 * |M|`` as zero.
- **Rank-deficient levels.** Where a level's task shares a direction with an active set-based task
  (a clearance task on the tool's body, e.g. the hand against the table, lies in the row space of the
  6-D pose Jacobian), ``M = J_k N`` is exactly rank-deficient and the
  floor alone does not remove that direction: the row of ``M`` left by the floor is of the floor's
  size ``f`` and its Gram solve returns ``~1/f``, so their product stays of order one (-0.46 m/s of
  the tool's table task at ``damping_max = 0``). The recursive law's step is therefore projected once more,
  ``N (M^T x)``: equal to ``M^T x`` in exact arithmetic (``N`` is a projector), and the leaked
  component is multiplied by ``f`` again, as the SVD reference's dropped singular value does.

**Shapes.** Like :mod:`bcijax.ik.kinematics`, everything may carry trailing batch axes: ``q`` (nv, ...),
``p_target`` (3, ...), ``R_target`` (3, 3, ...); the scalar parameters may be scalars or arrays of the
batch shape. Every matrix product is a broadcast multiply and sum, so XLA fuses a whole step over the
batch instead of calling a small LAPACK or GEMM kernel per arm; :func:`step` is also vmappable (vmap
for per-arm obstacle sets). A batch-last batch runs the mode search only on the arms that need one
(:func:`bcijax.ik.priority.finish`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.ik.priority import (
    IKModel,
    IKOutput,
    IKParams,
    SetTasks,
    drive_gain,
    finish,
    opening,
    task_layout,
)

INVERSE_ITERATIONS = 3


def _start(m: int) -> np.ndarray:
    """Fixed start vector of the inverse iteration: cosines at golden-angle steps (no symmetry)."""
    return np.cos(0.5 + 2.39996 * np.arange(m))


# Products over the leading (structure) axes, written as unrolled sums of broadcast products: XLA:CPU
# fuses them into the surrounding elementwise work, where a reduction over a middle axis does not.


def _mm(A, B):  # (i, j, ...) (j, k, ...) -> (i, k, ...)
    return sum(A[:, j, None] * B[None, j] for j in range(A.shape[1]))


def _mv(A, x):  # (i, j, ...) (j, ...) -> (i, ...)
    return sum(A[:, j] * x[j] for j in range(A.shape[1]))


def _tmv(A, x):  # A^T x: (i, j, ...) (i, ...) -> (j, ...)
    return sum(A[i] * x[i] for i in range(A.shape[0]))


def _gram(M):  # M M^T: (i, k, ...) -> (i, j, ...)
    return sum(M[:, None, k] * M[None, :, k] for k in range(M.shape[1]))


def _tmm(A, B):  # A^T B: (k, i, ...) (k, j, ...) -> (i, j, ...)
    return sum(A[k][:, None] * B[k][None] for k in range(A.shape[0]))


def _eye(m: int, S: jax.Array) -> jax.Array:
    """The (m, m) identity with axes to broadcast against the batch axes of the matrix ``S`` (m', m', ...)."""
    return jnp.eye(m, dtype=S.dtype)[(...,) + (None,) * (S.ndim - 2)]


def cholesky(S: jax.Array) -> list[jax.Array]:
    """Columns of the lower Cholesky factor of the SPD matrix ``S`` (m, m, ...): ``L[:, j]`` for each j.

    Column-oriented (left-looking) and unrolled: each column is one vector expression over (m, ...),
    so a factorisation is a handful of fused kernels rather than one per entry.
    """
    m = S.shape[0]
    below = np.arange(m)[(...,) + (None,) * (S.ndim - 2)]  # row index, broadcast over the batch
    columns: list[jax.Array] = []
    for j in range(m):
        v = S[:, j] - sum(c * c[j] for c in columns)
        d = jnp.sqrt(jnp.maximum(v[j], jnp.finfo(S.dtype).tiny))
        columns.append(jnp.where(below >= j, v / d, 0.0))
    return columns


def cho_solve(L: list[jax.Array], b: jax.Array) -> jax.Array:
    """``S^{-1} b`` from :func:`cholesky`'s columns; ``b`` is (m, ...) or (m, k, ...) (many right sides)."""
    m = len(L)
    extra = (slice(None),) + (None,) * (b.ndim - L[0].ndim)  # L's columns against b's extra axes
    cols = [c[extra] for c in L]
    r, y = b, []
    for j in range(m):  # forward: L y = b, column by column
        y.append(r[j] / cols[j][j])
        r = r - cols[j] * y[j]
    x: list = [None] * m
    for i in reversed(range(m)):  # backward: L^T x = y, row i of L^T is column i of L
        x[i] = (y[i] - sum(cols[i][k] * x[k] for k in range(i + 1, m))) / cols[i][i]
    return jnp.stack(x)


def _floor(S: jax.Array, params: IKParams) -> jax.Array:
    trace = sum(S[i, i] for i in range(S.shape[0]))
    return params.rank_tol**2 + jnp.finfo(S.dtype).eps * trace


def _inverse_iteration(S: jax.Array, L: list[jax.Array]) -> jax.Array:
    """Rayleigh quotient of ``S`` after :data:`INVERSE_ITERATIONS` steps with the factor ``L`` of ``S``."""
    m = S.shape[0]
    v = jnp.broadcast_to(jnp.asarray(_start(m), S.dtype)[(...,) + (None,) * (S.ndim - 2)], S.shape[1:])
    for _ in range(INVERSE_ITERATIONS):
        v = cho_solve(L, v)
        v = v / jnp.sqrt(jnp.sum(v * v, axis=0))
    return jnp.sum(v * _mv(S, v), axis=0)


def smallest_eigenvalue(S: jax.Array, params: IKParams) -> jax.Array:
    """Upper bound of the smallest eigenvalue of the PSD matrix ``S`` (m, m, ...), by inverse iteration.

    The Rayleigh quotient after :data:`INVERSE_ITERATIONS` steps from a fixed start vector; it is never
    below the true value and converges fastest exactly when the eigenvalue is small and isolated
    (near a singularity).
    """
    return _inverse_iteration(S, cholesky(S + _floor(S, params) * _eye(S.shape[0], S)))


def factor(S: jax.Array, params: IKParams) -> tuple[list[jax.Array], jax.Array]:
    """``(L, floor)``: the Cholesky columns of ``S + floor I`` (the floor of the module docstring), shared
    by :func:`damped_solve` and :func:`exact_solve` on the same ``S``."""
    floor = _floor(S, params)
    return cholesky(S + floor * _eye(S.shape[0], S)), floor


def damped_solve(S: jax.Array, b: jax.Array, params: IKParams, factored=None) -> jax.Array:
    """``(S + lambda^2 I)^{-1} b`` with the uniform damping of the module docstring (``S = M M^T``).

    The factor of the undamped ``S`` (``factored``, from :func:`factor`, or computed here) serves the
    inverse iteration and, where no damping is needed, the solve; the damped matrix is refactored only
    when some arm of the batch needs it (a ``cond``).
    """
    L, floor = factor(S, params) if factored is None else factored
    s2 = _inverse_iteration(S, L)
    eps2 = params.damping_eps**2
    lam2 = jnp.where(s2 < eps2, params.damping_max**2 * (1 - s2 / eps2), 0.0)

    def damped(_):
        return cho_solve(cholesky(S + (lam2 + floor) * _eye(S.shape[0], S)), b)

    return jax.lax.cond(jnp.any(lam2 > 0), damped, lambda _: cho_solve(L, b), None)


def exact_solve(S: jax.Array, b: jax.Array, params: IKParams, factored=None) -> jax.Array:
    """``S^{-1} b`` for the projectors (only the floor added); ``factored`` as in :func:`damped_solve`."""
    L, _ = factor(S, params) if factored is None else factored
    return cho_solve(L, b)


def _set_level(model: IKModel, params: IKParams, active, tasks: SetTasks):
    """Velocity and null-space projector of the set-based level of one mode (``active`` None: the
    all-free mode, velocity 0 and projector I)."""
    nv = model.kin.nv
    if active is None:
        return jnp.zeros((nv, *tasks.sigma.shape[1:]), tasks.G.dtype), _eye(nv, tasks.G)
    idx = np.asarray(model.limited, np.int32)
    layout = task_layout(model, params.sphere_radii_m.shape[-1])
    lo_rows, hi_rows, rest = layout.joint_lower, layout.joint_upper, layout.cartesian
    batch = tasks.sigma.shape[1:]
    drive = jnp.where(active, drive_gain(params) * jnp.maximum(-tasks.sigma, 0.0), 0.0)
    a_lo, a_hi = active[lo_rows], active[hi_rows]
    frozen = jnp.zeros((nv, *batch), bool).at[idx].set(a_lo | a_hi)
    qdot = (
        jnp.zeros((nv, *batch), tasks.sigma.dtype)
        .at[idx]
        .set(jnp.where(a_lo, drive[lo_rows], 0.0) - jnp.where(a_hi, drive[hi_rows], 0.0))
    )
    free = 1.0 - frozen.astype(qdot.dtype)
    N = _eye(nv, tasks.G) * free[None]  # diag(free)
    n_cart = layout.n_set - rest.start
    if n_cart == 0:
        return qdot, N
    # the Cartesian set-based rows, one at a time in row order, only those some arm has active: a loop
    # over their indices (usually none or a few), not a branch per row
    used = jnp.any(active[rest.start :].reshape(n_cart, -1), axis=1)
    rows = rest.start + jnp.nonzero(used, size=n_cart, fill_value=0)[0]

    def row(k, qN):
        r = rows[k]
        pick = lambda a: jax.lax.dynamic_index_in_dim(a, r, axis=0, keepdims=False)  # noqa: E731
        return _cartesian_row(params, pick(active), pick(tasks.G), pick(drive), *qN)

    return jax.lax.fori_loop(0, jnp.sum(used), row, (qdot, N))


#: A Cartesian set-based row counts as dependent on the rows above it when its pivot ``g^T N g`` is at
#: most ``rank_tol^2 + PIVOT_SLACK * eps * |g|^2`` (``eps`` of the dtype): rounding in ``N g``.
PIVOT_SLACK = 64


def _cartesian_row(params: IKParams, active, g, drive, qdot, N):
    """One active Cartesian set-based row ``g`` (nv, ...) on top of ``(qdot, N)``: a rank-one (Greville)
    update, see "Cartesian set-based rows" in the module docstring; inactive arms unchanged."""
    h = _mv(N, g)  # N g: the row's direction in the joints still free
    pivot = jnp.sum(g * h, axis=0)  # g^T N g
    size = jnp.sum(g * g, axis=0)
    independent = active & (pivot > params.rank_tol**2 + PIVOT_SLACK * jnp.finfo(g.dtype).eps * size)
    eps2 = params.damping_eps**2
    lam2 = jnp.where(pivot < eps2, params.damping_max**2 * (1 - pivot / eps2), 0.0)
    safe = jnp.where(independent, pivot, 1.0)
    step = jnp.where(independent, (drive - jnp.sum(g * qdot, axis=0)) / (safe + lam2), 0.0)
    qdot = qdot + h * step[None]
    N = N - jnp.where(independent, 1.0 / safe, 0.0)[None, None] * h[:, None] * h[None, :]
    return qdot, N


def _solve(model: IKModel, params: IKParams, active, tasks, levels, level_steps):
    """The task-priority solution for one mode as its parts (n_levels + 1, nv, ...): the set-based
    level's velocity, then what each level adds (``level_steps``: ``J_k^# xdot_k`` under SRMTP)."""
    qdot, N = _set_level(model, params, active, tasks)
    parts = [qdot]
    for k, (J, xdot) in enumerate(levels):
        M = _mm(J, N)
        S = _gram(M)
        factored = factor(S, params) if model.law != "srmtp" or k + 1 < len(levels) else None
        if model.law == "srmtp":
            part = _mv(N, level_steps[k])
        else:  # N (M^T x), not M^T x: see "Rank-deficient levels" in the module docstring
            part = _mv(N, _tmv(M, damped_solve(S, xdot - _mv(J, qdot), params, factored)))
        qdot = qdot + part
        parts.append(part)
        if k + 1 < len(levels):
            N = N - _tmm(M, exact_solve(S, M, params, factored))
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
    """:func:`bcijax.ik.srmtp.step` with the fast linear algebra; trailing batch axes allowed.

    Invalid input (``q`` or ``p_target`` not finite, ``R_target`` not a rotation): ``qdot = 0`` and
    ``invalid = True`` for that arm, errors measured to its current pose (a named error on concrete
    targets, see :func:`bcijax.ik.priority.opening`).
    """
    o = opening(model, params, q, p_target, R_target, frame)
    if model.law == "srmtp":  # J_k^# xdot_k does not depend on the mode: once per step
        level_steps = [_tmv(Jk, damped_solve(_gram(Jk), xk, params)) for Jk, xk in o.levels]
    else:
        level_steps = None
    return finish(model, params, o, _solve_context(model), _rate, previous, extra=level_steps)


def _solve_context(model: IKModel):
    def solve(ctx, active):
        return _solve(model, ctx.params, active, ctx.tasks, ctx.levels, ctx.extra)

    return solve


def _rate(ctx, v):
    return _mv(ctx.tasks.G, v)
