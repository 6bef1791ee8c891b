"""Whole-arm clearance geometry: surface distances, closest points and distance Jacobians, in JAX.

:func:`build_pairs` (:mod:`bcijax.ik.clearance_pairs`) reads the arm's collision geoms and the scene's
obstacles (:mod:`bcijax.ik.obstacles`) from the same ``MjModel`` as
:func:`bcijax.ik.kinematics.from_model` and returns :class:`ClearancePairs`, a fixed-shape static
description (NumPy arrays) of every (arm geom, obstacle) pair that is a task. :func:`clearance` then
gives, for joint angles ``q``, every pair's signed surface distance, closest points, unit normal and
distance Jacobian; it is pure, jit- and vmap-able, and reuses :func:`bcijax.ik.kinematics.forward` for
the body poses. This module re-exports the public names of the other two.

**Geometry.** Every arm geom is a capsule: a segment ``A B`` on its body plus a radius ``r`` (a sphere is a
segment of length 0; a cylinder is replaced by the capsule of the same radius and half-length, which
contains it). An obstacle is a convex set ``O`` with signed distance ``s_O`` (plane: the half-space below
the plane; box; sphere or capsule; *support*: a box the arm stands on, e.g. the table, whose inside
distance leaves out the face opposite the arm, see :func:`bcijax.ik.obstacles.as_support`). The pair's
surface distance is::

    d(q) = min_{t in [0, 1]} s_O(A(q) + t (B(q) - A(q))) - r

found in closed form (:mod:`bcijax.ik.segment_distance`: the lower end for a plane, segment-segment for
a capsule, a 1-D LP inside and a piecewise quadratic outside for a box), exact up to rounding.
Separated, ``d`` is the exact distance between the two surfaces; penetrating, ``-d`` is the depth of the
capsule's deepest axis point below the obstacle surface plus ``r`` (for planes, spheres and capsules this
is the penetration depth MuJoCo reports; for a box it is when the deepest point's nearest face is the one
the capsule must leave through; for a support the deepest point leaves through the top or a side, never
the bottom, so past a thin table's mid-plane this is deeper than MuJoCo's reading). A support's
``s_O`` is the box's on the far side of its bottom plane and the slab's (the box extended without end
away from the arm) on the near side, convex on each but not across the bottom face (0 outside, minus
the thickness inside): the segment is cut at that plane and the lower of the two minima is taken.
Inside a box the deepest axis point is, unless it is a segment end, on a ridge (equally deep below two
faces: where the LP's increasing and decreasing face lines meet); there the Jacobian row is one face's
(x before y before z), while ``d`` is the ridge's (smooth along the segment's motion, its gradient a mix of
both faces'). Where a segment crosses a whole support from beyond its bottom face, the deepest point
sits on the bottom plane and ``d`` is locally constant (minus the thickness, minus ``r``): the row is the
top face's, the way out. Where the minimum is not unique (a segment parallel to a plane, a face or a
capsule's axis), ``p*`` is one of the minimisers.

**Jacobian.** With ``p*`` the minimising axis point and ``n = grad s_O(p*)`` (unit, pointing away from the
obstacle), the envelope theorem gives ``dd/dq = n^T J_p(p*)``, with ``J_p`` the point Jacobian of the arm
body: column ``j`` is ``u_j x (p* - a_j)`` for each hinge ``j`` above the body (axis ``u_j``, anchor
``a_j``), 0 otherwise. Closest points: arm surface ``p* - r n``, obstacle surface ``p* - s_O(p*) n``.
(``jax.grad`` of ``d`` gives the same: the minimiser carries no gradient.)

**Shapes.** ``q`` is (nv, ...): one configuration or a batch with its axes last (nv, B), as in
:mod:`bcijax.ik.kinematics` (the fast layout on CPU; ``jax.vmap`` over a leading axis works too).
Outputs have the pair axis first (P = ``len(pairs.names)``) and the batch axes last.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.ik.clearance_pairs import PAIR_ORDER, ClearancePairs, add_obstacles, build_pairs
from bcijax.ik.kinematics import Kinematics, forward
from bcijax.ik.obstacles import BOX, CAPSULE, KIND_NAMES, PLANE, SUPPORT, SUPPORT_GAP_M, Obstacle
from bcijax.ik.segment_distance import point_distance, segment_closest

__all__ = [
    "BOX",
    "CAPSULE",
    "KIND_NAMES",
    "PAIR_ORDER",
    "PLANE",
    "SUPPORT",
    "SUPPORT_GAP_M",
    "Clearance",
    "ClearancePairs",
    "Obstacle",
    "add_obstacles",
    "build_pairs",
    "clearance",
    "clearance_with_far_ends",
    "distance_jacobian",
    "far_end_pairs",
    "segment_ends",
]


class Clearance(NamedTuple):
    """Output of :func:`clearance` (pair axis first, batch axes ``...`` last)."""

    distance_m: jax.Array  # (P, ...) m, surface distance, negative = penetration
    point_arm: jax.Array  # (P, 3, ...) m, closest point on the arm geom's surface (world)
    point_obstacle: jax.Array  # (P, 3, ...) m, closest point on the obstacle's surface (world)
    normal: jax.Array  # (P, 3, ...), unit, obstacle -> arm (direction of increasing distance)
    jacobian: jax.Array  # (P, nv, ...) m/rad, d distance_m / d q


def clearance(kin: Kinematics, pairs: ClearancePairs, q: jax.Array, frames=None) -> Clearance:
    """Surface distance, closest points, normal and Jacobian of every pair at joint angles ``q``.

    ``q`` is (nv, ...): one configuration (nv,) or a batch with its axes last (nv, B), as in
    :mod:`bcijax.ik.kinematics` (``jax.vmap`` over a leading axis works too); the outputs then carry
    the same trailing batch axes: distance (P, ...), points and normal (P, 3, ...), Jacobian (P, nv, ...).
    ``frames``: :func:`bcijax.ik.kinematics.forward` at ``q``, when the caller has computed it.
    """
    return _clearance(kin, pairs, q, frames, far_ends=False)[0]


def clearance_with_far_ends(kin: Kinematics, pairs: ClearancePairs, q: jax.Array, frames=None):
    """``(pairs' Clearance, far ends' Clearance)``: :func:`clearance`, and in the same pass, for every
    pair of :func:`far_end_pairs`, the same for the *far end* of its capsule: of the segment's two
    ends, the one farther from the obstacle (the obstacle's signed distance there minus the radius;
    the normal and the Jacobian at that end; a tie goes to end ``A``). Rows in :func:`far_end_pairs`
    order.

    Why: a pair's distance is a minimum over the segment and its row is that of the witness point
    only. Against a face, a capsule lying nearly flat has its two ends nearly equally close: freezing
    the pair fixes the witness end's rate while the other end can go down, pass below it within one
    step and become the witness, frozen in turn while the first end goes down: a ratchet into the
    obstacle that the pair's one-step look-ahead never sees. Where the witness is an end, the pair
    and its far end are the two ends, and both are set-based tasks. A far end's distance is never
    below its pair's (it is a point of the segment), so its row excludes no state of the pair's set.
    """
    return _clearance(kin, pairs, q, frames, far_ends=True)


#: The obstacle kinds whose pairs get a far-end row: those with faces, along which a capsule can lie
#: flat (against a capsule or a sphere the distance along a segment has a unique minimum, but for
#: exactly parallel axes).
END_KINDS = (PLANE, BOX, SUPPORT)


def far_end_pairs(pairs: ClearancePairs) -> np.ndarray:
    """(E,) int, increasing: the pairs with a far-end row (:func:`clearance_with_far_ends`): those of an
    arm geom of nonzero length against an obstacle with faces (:data:`END_KINDS`)."""
    long = np.any(pairs.geom_a != pairs.geom_b, axis=1)[pairs.pair_geom]  # (P,)
    return np.flatnonzero(long & np.isin(pairs.kind, END_KINDS))


def _empty(kin: Kinematics, batch, dtype) -> Clearance:
    z = jnp.zeros((0, *batch), dtype)
    three = jnp.zeros((0, 3, *batch), dtype)
    return Clearance(z, three, three, three, jnp.zeros((0, kin.nv, *batch), dtype))


def _clearance(kin: Kinematics, pairs: ClearancePairs, q: jax.Array, frames, far_ends: bool):
    q = jnp.asarray(q)
    if q.ndim == 0 or q.shape[0] != kin.nv:
        raise InvalidParameter("q", q.shape, f"must have shape ({kin.nv}, ...): one angle per hinge first")
    if not jnp.issubdtype(q.dtype, jnp.floating):
        q = q.astype(jnp.result_type(float))
    dtype, batch = q.dtype, q.shape[1:]
    nb = len(batch)
    if frames is None:
        frames = forward(kin, q)  # x (nbody, 3, ...), R (nbody, 3, 3, ...), anchor, axis

    def c(a, lead):  # a constant (lead axes) broadcastable against the batch axes
        a = jnp.asarray(a, dtype)
        return a.reshape(a.shape[:lead] + (1,) * nb + a.shape[lead:])

    seg = segment_ends(pairs, frames)
    A, B = seg[0][pairs.pair_geom], seg[1][pairs.pair_geom]  # (P, 3, ...)
    r = c(pairs.geom_radius[pairs.pair_geom], 1)  # (P, 1...)
    far = far_end_pairs(pairs) if far_ends else np.zeros(0, int)

    out_s, out_n, out_p = [], [], []  # the pairs' closest points
    end_s, end_n, end_p = [], [], []  # the far ends'
    for kind in PAIR_ORDER:
        idx = np.flatnonzero(pairs.kind == kind)
        if idx.size == 0:
            continue
        rot = pairs.obs_rot[idx]  # (Pk, 3, 3) constants
        rel = [A[idx, i] - c(pairs.obs_pos[idx, i], 1) for i in range(3)]
        ab = [B[idx, i] - A[idx, i] for i in range(3)]
        a_l = tuple(sum(c(rot[:, j, i], 1) * rel[j] for j in range(3)) for i in range(3))  # R^T (A - pos)
        ab_l = tuple(sum(c(rot[:, j, i], 1) * ab[j] for j in range(3)) for i in range(3))
        sz = tuple(c(pairs.obs_size[idx, i], 1) for i in range(3))

        def world(n_l, rot):
            return jnp.stack([sum(c(rot[:, i, j], 1) * n_l[j] for j in range(3)) for i in range(3)], axis=1)

        t, s, n_l = segment_closest(kind, a_l, ab_l, sz)
        out_s.append(s)
        out_n.append(world(n_l, rot))
        out_p.append(A[idx] + t[:, None] * (B[idx] - A[idx]))
        sel = np.flatnonzero(np.isin(idx, far))
        if sel.size:  # this kind's far ends
            pick = (lambda x: x) if sel.size == idx.size else (lambda x, sel=sel: x[sel])
            sz_e = tuple(map(pick, sz))
            s_a, n_a = point_distance(kind, tuple(map(pick, a_l)), sz_e)
            s_b, n_b = point_distance(kind, tuple(pick(x + y) for x, y in zip(a_l, ab_l, strict=True)), sz_e)
            at_b = s_b > s_a
            end_s.append(jnp.where(at_b, s_b, s_a))
            end_n.append(world(tuple(jnp.where(at_b, y, x) for x, y in zip(n_a, n_b, strict=True)), rot[sel]))
            end_p.append(jnp.where(at_b[:, None], B[idx[sel]], A[idx[sel]]))
    if not out_s:
        return _empty(kin, batch, dtype), _empty(kin, batch, dtype)
    s, n, p = jnp.concatenate(out_s), jnp.concatenate(out_n), jnp.concatenate(out_p)
    geoms = pairs.pair_geom
    pair_out = Clearance(
        s - r, p - r[:, None] * n, p - s[:, None] * n, n, distance_jacobian(pairs, frames, geoms, p, n)
    )
    if not far.size:
        return pair_out, _empty(kin, batch, dtype)
    s_e, n_e, p_e, r_e = jnp.concatenate(end_s), jnp.concatenate(end_n), jnp.concatenate(end_p), r[far]
    jac_e = distance_jacobian(pairs, frames, geoms[far], p_e, n_e)
    return pair_out, Clearance(s_e - r_e, p_e - r_e[:, None] * n_e, p_e - s_e[:, None] * n_e, n_e, jac_e)


def segment_ends(pairs: ClearancePairs, frames) -> tuple[jax.Array, jax.Array]:
    """``(A, B)``, each (G, 3, ...) m: the world segment ends of every arm geom, for the
    :func:`bcijax.ik.kinematics.forward` ``frames`` (trailing batch axes allowed)."""
    Rg, xg = frames.R[pairs.geom_body], frames.x[pairs.geom_body]  # (G, 3, 3, ...), (G, 3, ...)
    nb = xg.ndim - 2
    return tuple(
        xg + jnp.sum(Rg * jnp.asarray(e, xg.dtype).reshape(e.shape[0], 1, 3, *(1,) * nb), axis=2)
        for e in (pairs.geom_a, pairs.geom_b)
    )


def distance_jacobian(pairs: ClearancePairs, frames, geoms: np.ndarray, p: jax.Array, n: jax.Array):
    """(R, nv, ...) m/rad: ``n^T J_p(p)`` for R points ``p`` (R, 3, ...) fixed on the arm geoms ``geoms``
    (R,) int, with unit directions ``n`` (R, 3, ...): column ``j`` is ``n . (u_j x (p - a_j))`` for
    each hinge above the geom's body, 0 for the others (the envelope theorem's distance gradient)."""
    u = frames.axis[pairs.dof_body]  # (nv, 3, ...)
    lever = p[:, None] - frames.anchor[pairs.dof_body][None]  # (R, nv, 3, ...)

    def cross(k):  # (u x lever)_k
        i, j = (k + 1) % 3, (k + 2) % 3
        return u[None, :, i] * lever[:, :, j] - u[None, :, j] * lever[:, :, i]

    jac = sum(n[:, None, k] * cross(k) for k in range(3))
    mask = jnp.asarray(pairs.geom_dof_mask[geoms], p.dtype)  # (R, nv)
    return jac * mask.reshape(mask.shape + (1,) * (p.ndim - 2))
