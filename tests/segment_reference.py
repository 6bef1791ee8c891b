"""An independent float64 NumPy reference for the segment-obstacle distances of bcijax.ik.clearance.

Shares no code with bcijax.ik.segment_distance: the obstacle's signed distance is written out point by
point from the documented semantics, sampled densely along the segment, and the best sample's bracket
refined by 200 golden-section steps (a convex function's minimum lies in the bracket of its best sample;
200 steps shrink it below rounding). A support's segment is cut at its bottom plane and each side is
searched with its own convex function (the slab's on the arm's side, the box's beyond), as documented.
"""

import numpy as np

PLANE, BOX, CAPSULE, SUPPORT = 0, 1, 2, 3  # the kinds' documented values (checked in the tests)
_GOLD = (np.sqrt(5.0) - 1.0) / 2.0


def box_sdf(p, h):
    """(N, S, 3) local points -> (N, S): the box's signed distance."""
    q = np.abs(p) - h[:, None]
    outside = np.sqrt(np.sum(np.maximum(q, 0.0) ** 2, axis=-1))
    return outside + np.minimum(q.max(axis=-1), 0.0)


def slab_sdf(p, h):
    """The box extended without end towards local -z: no bottom face."""
    q = np.stack(
        [np.abs(p[..., 0]) - h[:, None, 0], np.abs(p[..., 1]) - h[:, None, 1], p[..., 2] - h[:, None, 2]], -1
    )
    outside = np.sqrt(np.sum(np.maximum(q, 0.0) ** 2, axis=-1))
    return outside + np.minimum(q.max(axis=-1), 0.0)


def capsule_sdf(p, size):
    """size (N, 3): (radius, half-length, 0), axis local z."""
    z = np.clip(p[..., 2], -size[:, None, 1], size[:, None, 1])
    v = p - np.stack([np.zeros_like(z), np.zeros_like(z), z], -1)
    return np.linalg.norm(v, axis=-1) - size[:, None, 0]


def support_sdf(p, h):
    """Point by point: the box's below the bottom plane, the slab's on and above it."""
    return np.where(p[..., 2] < -h[:, None, 2], box_sdf(p, h), slab_sdf(p, h))


def _refined_min(f, a, d, t0, t1, n_samples=1001, n_golden=200):
    """min over t in [t0, t1] (N,) of the convex f(a + t d) (N,) : dense samples, then golden section."""
    u = np.linspace(0.0, 1.0, n_samples)
    t = t0[:, None] + u[None] * (t1 - t0)[:, None]
    values = f(a[:, None] + t[..., None] * d[:, None])
    k = np.argmin(values, axis=1)
    rows = np.arange(len(a))
    lo, hi = t[rows, np.maximum(k - 1, 0)], t[rows, np.minimum(k + 1, n_samples - 1)]
    best = values[rows, k]

    def at(x):
        return f(a[:, None] + x[:, None, None] * d[:, None])[:, 0]

    c, e = hi - _GOLD * (hi - lo), lo + _GOLD * (hi - lo)
    fc, fe = at(c), at(e)
    for _ in range(n_golden):
        left = fc < fe
        lo, hi = np.where(left, lo, c), np.where(left, e, hi)
        new = np.where(left, hi - _GOLD * (hi - lo), lo + _GOLD * (hi - lo))
        fn = at(new)
        c, e = np.where(left, new, e), np.where(left, c, new)
        fc, fe = np.where(left, fn, fe), np.where(left, fc, fn)
        best = np.minimum(best, fn)
    return np.minimum(best, np.minimum(at(t0), at(t1)))


def reference_distance(kind, a, d, size):
    """(N,) float64: min over t in [0, 1] of s_O(a + t d), a, d, size (N, 3) in the obstacle's frame."""
    a, d, size = (np.asarray(x, np.float64) for x in (a, d, size))
    zero, one = np.zeros(len(a)), np.ones(len(a))
    if kind == PLANE:
        return np.minimum(a[:, 2], a[:, 2] + d[:, 2])
    if kind == BOX:
        return _refined_min(lambda p: box_sdf(p, size), a, d, zero, one)
    if kind == CAPSULE:
        return _refined_min(lambda p: capsule_sdf(p, size), a, d, zero, one)
    # support: the parameter where the segment meets the bottom plane z = -h_z
    bottom = -size[:, 2]
    z0, z1 = a[:, 2], a[:, 2] + d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        cut = np.clip((bottom - z0) / d[:, 2], 0.0, 1.0)
    cut = np.where(d[:, 2] == 0, 0.0, cut)
    up = z1 > z0
    near = (np.where(up, cut, 0.0), np.where(up, 1.0, np.where(d[:, 2] == 0, 1.0, cut)))
    far = (np.where(up, 0.0, np.where(d[:, 2] == 0, 0.0, cut)), np.where(up, cut, 1.0))
    slab = _refined_min(lambda p: slab_sdf(p, size), a, d, *near)
    box = _refined_min(lambda p: box_sdf(p, size), a, d, *far)
    slab = np.where(np.maximum(z0, z1) >= bottom, slab, np.inf)
    box = np.where(np.minimum(z0, z1) < bottom, box, np.inf)
    return np.minimum(slab, box)


def pointwise_sdf(kind, p, size):
    """s_O at points p (N, S, 3) (the support's point by point, with its jump at the bottom face)."""
    if kind == PLANE:
        return p[..., 2]
    if kind == BOX:
        return box_sdf(p, size)
    if kind == CAPSULE:
        return capsule_sdf(p, size)
    return support_sdf(p, size)
