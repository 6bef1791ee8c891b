"""The fast path under ``jax.vmap``: a batching rule that runs the batch in its native batch-last layout.

:func:`bcijax.ik.fast.step` takes a batch on trailing axes (``q`` (nv, B)), where XLA fuses the whole
step over the batch and :func:`bcijax.ik.priority.finish` runs the mode search only on the arms that
need one (the compaction). Code written for one arm (a pick-and-place trial, a WAM reach, a closed
loop) is batched with ``jax.vmap`` instead, which would put the batch first and run every arm's
search as long as the batch's longest. :func:`step` is :func:`bcijax.ik.fast.step` for one arm and,
under ``jax.vmap``, a custom batching rule (``jax.custom_batching.custom_vmap``) that moves the
vmapped axis of every batched argument to the end, calls the fast path once on the batch-last batch
and moves the outputs' batch axis back to the front. Arguments that are not batched stay shared:
the targets and ``q`` are broadcast over the batch; an :class:`~bcijax.ik.model.IKParams` leaf stays
as it is (shared by every arm) unless it is batched.

A batched *scalar* parameter (a gain per arm) becomes a (B,) array, which the batch-last path takes.
A batched *vector* parameter that the step reads (per-arm spheres ``sphere_centers_m``/``sphere_radii_m``,
or box corners with ``workspace_box``) has no batch-last form (the fast path shares obstacles over its
batch), so then the rule vmaps the fast path over one arm, as plain ``jax.vmap`` would; one that the
step does not read (no spheres, no workspace box) is taken from the first arm. The outputs are those
of the fast path on each arm: to rounding the same as the vmapped path, see
``tests/test_ik_native_batch.py``.

The rule does not support reverse-mode differentiation (``custom_vmap`` does not); nothing in bcijax
differentiates through the IK.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from bcijax.ik import fast
from bcijax.ik.model import IKModel, IKParams
from bcijax.ik.priority import IKOutput


def step(
    model: IKModel,
    params: IKParams,
    q: jax.Array,
    p_target: jax.Array,
    R_target: jax.Array,
    frame=None,
    previous: IKOutput | None = None,
) -> IKOutput:
    """:func:`bcijax.ik.fast.step`, batch-last under ``jax.vmap`` (see the module docstring).

    Called on concrete values (no transformation), this is the fast path itself, so that a bad
    concrete target is a named error (:func:`bcijax.ik.priority.opening`): the batching rule's
    wrapper would trace the values first."""
    args = (params, q, p_target, R_target, frame, previous)
    if not any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(args)):
        return fast.step(model, *args)
    return _batched_step(model)(*args)


@functools.lru_cache(maxsize=64)
def _batched_step(model: IKModel):
    def plain(params, q, p_target, R_target, frame, previous):
        return fast.step(model, params, q, p_target, R_target, frame, previous)

    one = jax.custom_batching.custom_vmap(plain)

    @one.def_vmap
    def rule(axis_size, in_batched, params, q, p_target, R_target, frame, previous):
        params, params_batched = _drop_unused_batches(model, params, in_batched[0])
        in_batched = (params_batched, *in_batched[1:])
        if any(b and jnp.ndim(v) > 1 for v, b in zip(params, params_batched, strict=True)):
            axes = jax.tree.map(lambda b: 0 if b else None, in_batched)
            out = jax.vmap(plain, in_axes=axes)(params, q, p_target, R_target, frame, previous)
            return out, jax.tree.map(lambda _: True, out)

        def last(x, batched):  # the vmapped axis to the end; a shared array broadcast over the batch
            x = jnp.asarray(x)
            if batched:
                return jnp.moveaxis(x, 0, -1)
            return jnp.broadcast_to(x[..., None], (*x.shape, axis_size))

        args = (q, p_target, R_target, frame, previous)
        moved = jax.tree.map(last, args, tuple(in_batched[1:]))
        out = fast.step(model, params, *moved)
        out = jax.tree.map(lambda a: jnp.moveaxis(a, -1, 0), out)
        return out, jax.tree.map(lambda _: True, out)

    return one


def _drop_unused_batches(model: IKModel, params: IKParams, batched: IKParams) -> tuple[IKParams, IKParams]:
    """``(params, batched)`` with the batch axis dropped from the vector leaves the step does not read:
    the spheres when there are none (``sphere_radii_m`` (B, 0)), the box corners without
    ``model.workspace_box``. A per-trial batch of parameters (every leaf batched) then keeps the
    batch-last path."""
    unused = []
    if jnp.shape(params.sphere_radii_m)[-1] == 0:
        unused += ["sphere_centers_m", "sphere_radii_m"]
    if not model.workspace_box:
        unused += ["box_min_m", "box_max_m"]
    values, flags = params._asdict(), batched._asdict()
    for name in unused:
        if flags[name]:
            values[name], flags[name] = values[name][0], False
    return IKParams(**values), IKParams(**flags)
