"""``ik-safety``'s closed loop: SHORT_STEPS-step segments of the set-based IK on the kinematic plant,
vmapped (SVD) or batch-last (the Cholesky fast path), one compiled segment per solver and law."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.ik import quaternion, srmtp
from bcijax.ik.model import IKParams
from bcijax.sim.plant import KINEMATIC
from bcijax.studies.ik_safety_scenarios import GAIN_RANGES, JUMP_BOX_M, SHORT_STEPS, ik_params


def _segment(model, params, state, previous, p_t, R_t, jump, key, t0):
    """SHORT_STEPS closed-loop steps of one run from ``(state, previous)``; a jumping run draws a new
    target every step from ``key`` and the step index. Returns the new carry and the (q, qdot) log."""
    lo, hi = (jnp.asarray(b, p_t.dtype) for b in JUMP_BOX_M)

    def body(carry, t):
        state, previous, engaged = carry
        q = KINEMATIC.position(state)
        kp, kr = jax.random.split(jax.random.fold_in(key, t))
        quat = jax.random.normal(kr, (4,), p_t.dtype)
        p = jnp.where(jump, lo + (hi - lo) * jax.random.uniform(kp, (3,), p_t.dtype), p_t)
        R = jnp.where(jump, quaternion.to_matrix(quat / jnp.linalg.norm(quat)), R_t)
        out = srmtp.step(model, params, q, p, R, previous=previous)
        engaged = engaged | out.active
        return (KINEMATIC.step(state, out.qdot, params.dt_s), out, engaged), (q, out.qdot, out.invalid)

    engaged = jnp.zeros(previous.active.shape, bool)
    (state, previous, engaged), (q, qdot, invalid) = jax.lax.scan(
        body, (state, previous, engaged), t0 + jnp.arange(SHORT_STEPS)
    )
    return state, previous, engaged, q, qdot, invalid.any(), previous.pos_error_m


def _segment_batch_last(model, params, q, previous, p_t, R_t, jump, key, t0):
    """:func:`_segment` for a batch on the trailing axis (the fast path's layout): ``q`` (nv, B),
    ``p_t`` (3, B), ``R_t`` (3, 3, B), ``jump`` (B,), ``key`` (B, 2), ``t0`` (B,); params leaves (B,).
    Returns the same as the vmapped :func:`_segment` (runs first)."""
    lo, hi = (jnp.asarray(b, p_t.dtype)[:, None] for b in JUMP_BOX_M)

    def draw(key, t):
        kp, kr = jax.random.split(jax.random.fold_in(key, t))
        quat = jax.random.normal(kr, (4,), p_t.dtype)
        return jax.random.uniform(kp, (3,), p_t.dtype), quaternion.to_matrix(quat / jnp.linalg.norm(quat))

    def body(carry, t):
        q, previous, engaged = carry
        u, Rj = jax.vmap(draw)(key, t0 + t)  # (B, 3), (B, 3, 3)
        p = jnp.where(jump, lo + (hi - lo) * u.T, p_t)
        R = jnp.where(jump, jnp.moveaxis(Rj, 0, -1), R_t)
        out = srmtp.step(model, params, q, p, R, previous=previous)
        engaged = engaged | out.active
        return (KINEMATIC.step(q, out.qdot, params.dt_s), out, engaged), (q, out.qdot, out.invalid)

    engaged = jnp.zeros(previous.active.shape, bool)
    (q, previous, engaged), (qs, qdot, invalid) = jax.lax.scan(
        body, (q, previous, engaged), jnp.arange(SHORT_STEPS)
    )
    qs, qdot = jnp.moveaxis(qs, -1, 0), jnp.moveaxis(qdot, -1, 0)  # (T, nv, B) -> (B, T, nv)
    return q, previous, engaged.T, qs, qdot, invalid.any(0), previous.pos_error_m


@functools.lru_cache(maxsize=8)
def _runner(model):
    if model.solver == "cholesky":  # the fast path runs batch-last (its layout), the SVD vmapped
        return jax.jit(functools.partial(_segment_batch_last, model))
    return jax.jit(jax.vmap(functools.partial(_segment, model)))


def _at_rest(model, params, q0, p, R):
    """The first step's ``previous``: zeros shaped like one step's output (as srmtp.rollout starts)."""
    spec = lambda a: jax.ShapeDtypeStruct(jnp.shape(a), jnp.result_type(a))  # noqa: E731
    shapes = _step_shapes(model, jax.tree.map(spec, (params, q0, p, R)))
    return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)


@functools.lru_cache(maxsize=16)
def _step_shapes(model, args):
    """The shapes of one step's output for the argument shapes ``args`` (traced once per chunk shape and
    configuration, not per chunk)."""
    params, q0, p, R = args
    step = lambda pr, q, pt, Rt: srmtp.step(model, pr, q, pt, Rt)  # noqa: E731
    return jax.eval_shape(step if model.solver == "cholesky" else jax.vmap(step), params, q0, p, R)


def closed_loop(model, base: IKParams, sc, rows: np.ndarray, steps: int, chunk: int):
    """Run the scenarios ``rows`` (padded to ``chunk``) for ``steps`` with ``base``'s IK parameters and
    the scenarios' gains: (q, qdot) (k, steps, nv), engaged (k, n_set), invalid (k,), final position
    error (k,)."""
    k = len(rows)
    index = np.concatenate([rows, np.full(chunk - k, rows[-1])]) if k < chunk else rows
    f32 = lambda a: jnp.asarray(a[index], jnp.float32)  # noqa: E731
    params = ik_params(base, **{name: sc[name][index] for name in GAIN_RANGES})
    q0, p, R = f32(sc["q0"]), f32(sc["p"]), f32(sc["R"])
    if model.solver == "cholesky":  # batch-last: the fast path's layout (obstacle arrays unbatched)
        q0, p, R = q0.T, p.T, jnp.moveaxis(R, 0, -1)
        params = params._replace(
            sphere_centers_m=params.sphere_centers_m[0],
            sphere_radii_m=params.sphere_radii_m[0],
            box_min_m=params.box_min_m[0],
            box_max_m=params.box_max_m[0],
        )
        state = q0
    else:
        state = jax.vmap(KINEMATIC.init)(q0)
    previous = _at_rest(model, params, q0, p, R)
    run = _runner(model)
    qs, qdots, engaged, invalid = [], [], None, None
    for t0 in range(0, steps, SHORT_STEPS):
        state, previous, e, q, qdot, inv, err = run(
            params,
            state,
            previous,
            p,
            R,
            jnp.asarray(sc["jump"][index]),
            jnp.asarray(sc["key"][index]),
            jnp.full(len(index), t0, jnp.int32),
        )
        qs.append(np.asarray(q)[:k])
        qdots.append(np.asarray(qdot)[:k])
        engaged = np.asarray(e)[:k] if engaged is None else engaged | np.asarray(e)[:k]
        invalid = np.asarray(inv)[:k] if invalid is None else invalid | np.asarray(inv)[:k]
    return np.concatenate(qs, axis=1), np.concatenate(qdots, axis=1), engaged, invalid, np.asarray(err)[:k]
