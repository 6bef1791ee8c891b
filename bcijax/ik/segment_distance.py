"""Closed-form closest points of a segment to a plane, box, support or capsule, in the obstacle's frame.

For a segment ``p(t) = a + t d``, ``t in [0, 1]`` (local coordinates of the obstacle), each function here
returns the ``t`` that minimises the obstacle's signed distance ``s_O(p(t))`` (the semantics of
:mod:`bcijax.ik.clearance`), that distance, and the unit outward normal at ``p(t)``. No search: each
minimum is found exactly from a fixed, small set of candidates, so the result is exact up to rounding.

- **Plane** (``s_O = z``): linear in ``t``, the lower end (``t = 0`` on a tie: parallel to the plane).
- **Capsule / sphere** (radius ``R``, half-length ``L`` on local z; a sphere has ``L = 0``): ``s_O + R``
  is the distance to the axis segment, whose square ``f(t) = x^2 + y^2 + (z - clip(z, -L, L))^2`` is a
  convex piecewise quadratic with kinks where ``z(t) = +-L``; see :func:`_piecewise_quadratic_min`.
  Parallel segments (a flat minimum) give one of its minimisers.
- **Box** (half-sizes ``h``): inside, ``s_O = g = max_i (|p_i| - h_i)``, the maximum of 6 lines in ``t``
  (``+-p_i(t) - h_i``); its minimum over ``[0, 1]`` is a 1-D LP, attained at an end or where an increasing
  line meets a decreasing one (9 pairs, :func:`_max_of_lines_min`). If that minimum is negative the
  segment penetrates and it is the answer; else the segment stays outside, where ``s_O = sqrt(f)`` with
  ``f = sum_i (p_i - clip(p_i, -h_i, h_i))^2`` (kinks where ``p_i(t) = +-h_i``).
- **Support** (a box whose face opposite the arm, local ``z = -h_z``, is never the way out): the segment is
  cut at that bottom plane. On the arm's side, the slab's distance (the box extended without end below):
  5 lines inside (the sides and the top), ``f`` without the bottom bound outside; on the far side, the box's
  (outside the box there). The lower of the two.

:func:`_piecewise_quadratic_min` uses that ``f'`` is continuous, non-decreasing and linear between the
kinks: the largest kink (or end) with ``f' <= 0`` and the smallest with ``f' > 0`` bracket the minimum with
no kink in between, where ``f'`` is interpolated linearly to 0. No sorting, no loop, no division by zero:
every quotient is guarded (a zero-length segment or ``d_i = 0`` only adds harmless candidates).

The returned ``t`` carries no gradient (:func:`jax.lax.stop_gradient`): by the envelope theorem the
distance's gradient is that of ``s_O(p)`` at the fixed minimiser, which is what
:func:`bcijax.ik.clearance.distance_jacobian` computes; differentiating through the candidate selection
would add nothing but possible NaN.

Everything is component-wise (a point is a tuple of three arrays, the sizes broadcast against them), with
no trailing axis of 3, so that batch axes (trailing, or vmapped) vectorise.
"""

from __future__ import annotations

from functools import reduce
from typing import NamedTuple

import jax
import jax.numpy as jnp

from bcijax.ik.obstacles import BOX, CAPSULE, PLANE, SUPPORT

Vec = tuple[jax.Array, jax.Array, jax.Array]  # (x, y, z) components, each (...) broadcastable


class SegmentClosest(NamedTuple):
    """The closest axis point of a segment to an obstacle (local coordinates, components (...))."""

    t: jax.Array  # (...) in [0, 1]: the minimiser of s_O(a + t d) (no gradient, see the module docs)
    distance: jax.Array  # (...) m, s_O at that point (negative inside)
    normal: Vec  # 3 x (...), unit outward normal of s_O at that point (direction of increasing distance)


def point_distance(kind: int, p: Vec, size: Vec) -> tuple[jax.Array, Vec]:
    """(signed distance, unit outward normal) of local points ``p`` to the obstacle of ``size``.

    BOX and SUPPORT: half-sizes; outside, the Euclidean distance to the box; inside, ``max_i(|p_i| - h_i)``
    (a SUPPORT: ``max(|x| - h_x, |y| - h_y, z - h_z)``, never the bottom face), the normal that of the
    nearest face (x before y before z on ties). CAPSULE: (radius, half-length, 0), the normal local x on
    the axis itself. PLANE: ``z``, normal +z.
    """
    # One materialised point: XLA may otherwise recompute it in several fusions, rounded differently
    # (with or without FMA), and a point within rounding of the surface could then be outside for the
    # value and inside for the normal.
    px, py, pz = jax.lax.optimization_barrier(tuple(p))
    one, zero = jnp.ones_like(px), jnp.zeros_like(px)
    if kind == PLANE:
        return pz, (zero, zero, one)
    tiny = jnp.finfo(px.dtype).tiny  # sqrt(max(sq, tiny)): no NaN gradient at 0, continuous value
    sx, sy, sz = (jnp.where(v >= 0, one, -one) for v in (px, py, pz))
    if kind in (BOX, SUPPORT):
        hx, hy, hz = size
        dx, dy, dz = jnp.abs(px) - hx, jnp.abs(py) - hy, jnp.abs(pz) - hz
        ox, oy, oz = jnp.maximum(dx, 0.0), jnp.maximum(dy, 0.0), jnp.maximum(dz, 0.0)
        sq = ox * ox + oy * oy + oz * oz
        is_out = jnp.maximum(jnp.maximum(dx, dy), dz) > 0
        outside = jnp.sqrt(jnp.maximum(sq, tiny))
        if kind == SUPPORT:  # inside: the sides and the face towards the arm (local +z) only
            dz, sz_in = pz - hz, one
        else:
            sz_in = sz
        inside = jnp.maximum(jnp.maximum(dx, dy), dz)  # <= 0 where not is_out
        safe = outside
        in_x = (dx >= dy) & (dx >= dz)  # inside: the face nearest the point (first on ties)
        in_y = ~in_x & (dy >= dz)
        in_z = ~in_x & ~in_y
        n = tuple(
            jnp.where(is_out, sgn * o / safe, jnp.where(face, sgn_in, zero))
            for sgn, sgn_in, o, face in ((sx, sx, ox, in_x), (sy, sy, oy, in_y), (sz, sz_in, oz, in_z))
        )
        return jnp.where(is_out, outside, inside), n
    radius, half, _ = size  # capsule sizes: (radius, half-length, 0)
    vz = pz - jnp.clip(pz, -half, half)
    sq = px * px + py * py + vz * vz
    ok = sq > 0
    dist = jnp.where(ok, jnp.sqrt(jnp.maximum(sq, tiny)), 0.0)
    safe = jnp.sqrt(jnp.maximum(sq, tiny))
    # on the axis itself (a degenerate point): local x, a direction perpendicular to the axis
    n = (jnp.where(ok, px / safe, one), jnp.where(ok, py / safe, zero), jnp.where(ok, vz / safe, zero))
    return dist - radius, n


def _div(num, den):
    """``num / den``, 0 where ``den`` is 0 (no NaN, no gradient trouble)."""
    nonzero = den != 0
    return jnp.where(nonzero, num / jnp.where(nonzero, den, 1.0), 0.0)


def _at(a: Vec, d: Vec, t) -> Vec:
    return tuple(ai + t * di for ai, di in zip(a, d, strict=True))


def _piecewise_quadratic_min(a: Vec, d: Vec, lo, hi, kinks, t0, t1) -> jax.Array:
    """argmin over ``t in [t0, t1]`` of ``f(t) = sum_i (p_i - clip(p_i, lo_i, hi_i))^2``, ``p = a + t d``.

    ``lo``/``hi``: per axis a bound or None (unbounded); ``kinks``: per axis whether its bounds are kinks
    of ``f`` (False for a bound pair ``lo = hi = 0``, whose term ``p_i^2`` is smooth). ``f'`` is continuous,
    non-decreasing and linear between the kinks; see the module docstring.
    """

    def slope(t):  # f'(t) / 2
        terms = []
        for ai, di, low, high in zip(a, d, lo, hi, strict=True):
            p = ai + t * di
            c = p if low is None else jnp.maximum(p, low)
            c = c if high is None else jnp.minimum(c, high)
            terms.append(di * (p - c))
        return reduce(jnp.add, terms)

    knots = [
        jnp.clip(_div(bound - ai, di), t0, t1)
        for ai, di, low, high, kink in zip(a, d, lo, hi, kinks, strict=True)
        if kink
        for bound in (low, high)
        if bound is not None
    ]
    slopes = [slope(k) for k in knots]
    s0, s1 = slope(t0), slope(t1)
    t_lo, s_lo, t_hi, s_hi = t0, s0, t1, s1
    for k, s in zip([*knots, t1], [*slopes, s1], strict=True):  # the last point with f' <= 0
        take = (s <= 0) & (k > t_lo)
        t_lo, s_lo = jnp.where(take, k, t_lo), jnp.where(take, s, s_lo)
    for k, s in zip([*knots, t0], [*slopes, s0], strict=True):  # the first point with f' > 0
        take = (s > 0) & (k < t_hi)
        t_hi, s_hi = jnp.where(take, k, t_hi), jnp.where(take, s, s_hi)
    den = s_hi - s_lo
    ratio = jnp.where(den > 0, jnp.clip(_div(-s_lo, den), 0.0, 1.0), 0.0)
    return t_lo + (t_hi - t_lo) * ratio


def _max_of_lines_min(lines, pairs, t0, t1) -> tuple[jax.Array, jax.Array]:
    """(argmin, min) over ``t in [t0, t1]`` of ``g(t) = max_k (alpha_k + beta_k t)``, ``lines`` the
    (alpha_k, beta_k): a 1-D LP, whose minimum is at an end or where the lines ``pairs`` (index pairs,
    one increasing and one decreasing line each) meet."""

    def g(t):
        return reduce(jnp.maximum, [alpha + beta * t for alpha, beta in lines])

    candidates = [t0, t1] + [
        jnp.clip(_div(lines[m][0] - lines[k][0], lines[k][1] - lines[m][1]), t0, t1) for k, m in pairs
    ]
    best_t, best_g = t0, g(t0)
    for t in candidates[1:]:
        value = g(t)
        better = value < best_g
        best_t, best_g = jnp.where(better, t, best_t), jnp.where(better, value, best_g)
    return best_t, best_g


def _face_lines(ai, di, hi):
    """The lines ``+-p_i(t) - h_i`` of one axis as (increasing, decreasing) (alpha, beta) pairs. Where
    ``d_i = 0`` both are flat and the larger, ``|a_i| - h_i``, counts as the increasing one (so that the
    LP's vertex pairs stay one increasing and one decreasing line)."""
    sign = jnp.where(di > 0, 1.0, jnp.where(di < 0, -1.0, jnp.where(ai >= 0, 1.0, -1.0)))
    return (sign * ai - hi, sign * di), (-sign * ai - hi, -sign * di)


def _settled(t):
    """The minimiser, without gradient (envelope theorem) and materialised once (its copies in several
    fusions must not round differently: the closest point, the distance and the normal share it)."""
    return jax.lax.optimization_barrier(jax.lax.stop_gradient(t))


def plane_closest(a: Vec, d: Vec) -> SegmentClosest:
    """The lower end of the segment (``t = 0`` when parallel to the plane)."""
    t = jnp.where(d[2] < 0, jnp.ones_like(a[2]), jnp.zeros_like(a[2]))
    s, n = point_distance(PLANE, _at(a, d, t), (None, None, None))
    return SegmentClosest(t, s, n)


def capsule_closest(a: Vec, d: Vec, size: Vec) -> SegmentClosest:
    """Segment to capsule (radius, half-length ``L`` on local z, 0): segment to segment, squared."""
    zero = jnp.zeros_like(a[0])
    t0, t1 = zero, zero + 1.0
    half = size[1]
    t = _piecewise_quadratic_min(a, d, (0.0, 0.0, -half), (0.0, 0.0, half), (False, False, True), t0, t1)
    t = _settled(t)
    s, n = point_distance(CAPSULE, _at(a, d, t), size)
    return SegmentClosest(t, s, n)


def box_closest(a: Vec, d: Vec, size: Vec) -> SegmentClosest:
    """Segment to box (half-sizes): the LP of the 6 face lines if it is negative, else the outside
    distance's piecewise quadratic."""
    zero = jnp.zeros_like(a[0])
    t0, t1 = zero, zero + 1.0
    (ix, dx), (iy, dy), (iz, dz) = (_face_lines(ai, di, hi) for ai, di, hi in zip(a, d, size, strict=True))
    lines = (ix, iy, iz, dx, dy, dz)  # increasing 0-2, decreasing 3-5
    t_in, g = _max_of_lines_min(lines, [(k, m) for k in range(3) for m in range(3, 6)], t0, t1)
    neg = tuple(-h for h in size)
    t_out = _piecewise_quadratic_min(a, d, neg, size, (True, True, True), t0, t1)
    t = _settled(jnp.where(g < 0, t_in, t_out))
    s, n = point_distance(BOX, _at(a, d, t), size)
    return SegmentClosest(t, s, n)


def support_closest(a: Vec, d: Vec, size: Vec) -> SegmentClosest:
    """Segment to support: cut at the bottom plane ``z = -h_z``; the slab on the arm's side (5 lines inside,
    no bottom bound outside), the box on the far side; the lower."""
    hx, hy, hz = size
    zero = jnp.zeros_like(a[0])
    bottom = -hz
    az, dz = a[2], d[2]
    rising, falling = dz > 0, dz < 0
    cut = jnp.clip(_div(bottom - az, dz), 0.0, 1.0)
    near = (jnp.where(rising, cut, zero), jnp.where(falling, cut, zero + 1.0))
    far = (jnp.where(falling, cut, zero), jnp.where(rising, cut, zero + 1.0))
    near_ok = jnp.maximum(az, az + dz) >= bottom
    far_ok = jnp.minimum(az, az + dz) < bottom

    (ix, dx), (iy, dy) = _face_lines(a[0], d[0], hx), _face_lines(a[1], d[1], hy)
    top = (az - hz, dz)
    lines = (ix, iy, dx, dy, top)
    pairs = [(0, 2), (0, 3), (1, 2), (1, 3), (4, 0), (4, 1), (4, 2), (4, 3)]
    t_in, g = _max_of_lines_min(lines, pairs, *near)
    t_slab = _piecewise_quadratic_min(a, d, (-hx, -hy, None), size, (True, True, True), *near)
    t_near = _settled(jnp.where(g < 0, t_in, t_slab))
    px, py, pz = _at(a, d, t_near)
    s_near, n_near = point_distance(SUPPORT, (px, py, jnp.maximum(pz, bottom)), size)

    neg = (-hx, -hy, bottom)
    t_far = _piecewise_quadratic_min(a, d, neg, size, (True, True, True), *far)
    t_far = _settled(t_far)
    px, py, pz = _at(a, d, t_far)
    s_far, n_far = point_distance(BOX, (px, py, jnp.minimum(pz, bottom)), size)

    use_near = near_ok & (~far_ok | (s_near <= s_far))
    t, s, n = jax.lax.optimization_barrier(  # one choice for all three (see _settled)
        (
            jnp.where(use_near, t_near, t_far),
            jnp.where(use_near, s_near, s_far),
            tuple(jnp.where(use_near, u, v) for u, v in zip(n_near, n_far, strict=True)),
        )
    )
    return SegmentClosest(t, s, n)


def segment_closest(kind: int, a: Vec, d: Vec, size: Vec) -> SegmentClosest:
    """The closest axis point of the segments ``a + t d`` to obstacles of one ``kind`` (static)."""
    if kind == PLANE:
        return plane_closest(a, d)
    if kind == BOX:
        return box_closest(a, d, size)
    if kind == SUPPORT:
        return support_closest(a, d, size)
    if kind == CAPSULE:
        return capsule_closest(a, d, size)
    raise ValueError(f"unknown obstacle kind {kind}")
