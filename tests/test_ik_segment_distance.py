"""Closed-form segment-obstacle closest points (bcijax.ik.segment_distance) against an independent NumPy
reference (dense sampling + golden section, float64), MuJoCo C's mj_geomDistance, finite differences and
float32, on random and adversarial configurations."""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from segment_reference import pointwise_sdf, reference_distance

from bcijax.ik import obstacles, segment_distance

PLANE, BOX, CAPSULE, SUPPORT = obstacles.PLANE, obstacles.BOX, obstacles.CAPSULE, obstacles.SUPPORT
H = np.array([0.3, 0.2, 0.1])  # box and support half-sizes
SIZES = {
    PLANE: np.zeros(3),
    BOX: H,
    SUPPORT: H,
    CAPSULE: np.array([0.05, 0.15, 0.0]),
    "sphere": np.array([0.07, 0, 0]),
}
R_ARM = 0.02  # the arm capsule's radius in the MuJoCo comparison


def test_the_reference_uses_the_documented_kinds():
    import segment_reference as ref

    assert (ref.PLANE, ref.BOX, ref.CAPSULE, ref.SUPPORT) == (PLANE, BOX, CAPSULE, SUPPORT)


def configurations(kind, seed=0, n_random=1500):
    """(a, d) (N, 3) each: random segments plus adversarial ones for ``kind``'s obstacle (local frame)."""
    rng = np.random.default_rng(seed)
    size = SIZES[kind] if kind in SIZES else SIZES[CAPSULE]
    scale = 0.6
    a = rng.uniform(-scale, scale, (n_random, 3))
    b = rng.uniform(-scale, scale, (n_random, 3))
    segs = [(a, b - a)]
    n = 200
    a = rng.uniform(-scale, scale, (n, 3))
    segs.append((a, np.zeros_like(a)))  # zero-length segments
    for axis in range(3):  # parallel to a face pair (d_axis = 0) and to an axis (two components 0)
        a, b = rng.uniform(-scale, scale, (2, n, 3))
        b[:, axis] = a[:, axis]
        segs.append((a, b - a))
        b = a.copy()
        b[:, axis] += rng.uniform(-0.8, 0.8, n)
        segs.append((a, b - a))
    if kind in (BOX, SUPPORT):
        h = size
        for axis in range(3):  # an end exactly on a face, the other anywhere (inside or out)
            for sign in (1.0, -1.0):
                a = rng.uniform(-1, 1, (n, 3)) * h
                a[:, axis] = sign * h[axis]
                b = rng.uniform(-scale, scale, (n, 3))
                segs.append((a, b - a))
                c = rng.uniform(-1, 1, (n, 3)) * h  # both ends on the face: lying in it
                c[:, axis] = sign * h[axis]
                segs.append((a, c - a))
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        for k in range(3):  # through an edge (mid-point on an edge line) and through a corner
            e = corners[rng.integers(0, 8, n)].copy()
            e[:, k] = rng.uniform(-1, 1, n) * h[k]
            u = rng.normal(size=(n, 3)) * 0.2
            segs.append((e - u, 2 * u))
        v = corners[rng.integers(0, 8, n)]
        u = rng.normal(size=(n, 3)) * 0.2
        segs.append((v - u, 2 * u))
        segs.append((v, u))  # starting at a corner
        a = rng.uniform(-1, 1, (n, 3)) * h * 0.99  # wholly inside
        b = rng.uniform(-1, 1, (n, 3)) * h * 0.99
        segs.append((a, b - a))
        a = rng.uniform(-1, 1, (n, 3)) * h  # straight through the slab, top to bottom and beyond
        a[:, 2] = rng.uniform(-0.5, 0.5, n)
        b = a.copy()
        b[:, 2] = rng.uniform(-0.5, 0.5, n)
        b[:, :2] += rng.normal(size=(n, 2)) * 0.01
        segs.append((a, b - a))
        a = rng.uniform(-1.2, 1.2, (n, 3)) * h  # an end exactly on the bottom plane
        a[:, 2] = -h[2]
        segs.append((a, rng.uniform(-scale, scale, (n, 3)) - a))
        # parallel to a face at a distance, overlapping it (a flat minimum) and at the face's height
        a = rng.uniform(-1.5, 1.5, (n, 3)) * h
        a[:, 2] = h[2] + rng.choice([0.0, 0.01, 0.1], n)
        b = rng.uniform(-1.5, 1.5, (n, 3)) * h
        b[:, 2] = a[:, 2]
        segs.append((a, b - a))
    if kind == CAPSULE:
        radius, half = size[0], size[1]
        z = rng.uniform(-2 * half, 2 * half, (n, 2))  # parallel to the axis, at an offset
        off = rng.normal(size=(n, 2)) * rng.choice([0.0, 0.01, 0.1], (n, 1))
        a = np.concatenate([off, z[:, :1]], 1)
        b = np.concatenate([off, z[:, 1:]], 1)
        segs.append((a, b - a))
        c = np.zeros((n, 3))  # crossing the axis exactly (distance 0 to it: -radius)
        c[:, 2] = rng.uniform(-half, half, n)
        u = rng.normal(size=(n, 3)) * 0.2
        u[:, 2] = np.where(rng.random(n) < 0.5, 0.0, u[:, 2])
        segs.append((c - u, 2 * u))
        e = np.zeros((n, 3))  # an end on the capsule's surface
        e[:, 0] = radius
        e[:, 2] = rng.uniform(-half, half, n)
        segs.append((e, rng.uniform(-scale, scale, (n, 3)) - e))
    if kind == PLANE:
        a = rng.uniform(-scale, scale, (n, 3))
        a[:, 2] = rng.choice([0.0, 0.01, -0.01], n)
        b = rng.uniform(-scale, scale, (n, 3))
        b[:, 2] = np.where(rng.random(n) < 0.5, a[:, 2], -a[:, 2])
        segs.append((a, b - a))
    a = np.concatenate([s[0] for s in segs])
    d = np.concatenate([s[1] for s in segs])
    return a, d


def kind_of(name):
    return CAPSULE if name == "sphere" else name


KINDS = (PLANE, BOX, SUPPORT, CAPSULE, "sphere")


@functools.lru_cache
def closest_fn(kind, dtype):
    def f(a, d, size):
        return segment_distance.segment_closest(kind, tuple(a.T), tuple(d.T), tuple(size.T))

    return jax.jit(f)


def run(name, a, d, dtype=jnp.float64):
    kind = kind_of(name)
    size = np.broadcast_to(SIZES[name], a.shape)
    out = closest_fn(kind, dtype)(jnp.asarray(a, dtype), jnp.asarray(d, dtype), jnp.asarray(size, dtype))
    return np.asarray(out.t), np.asarray(out.distance), np.stack([np.asarray(v) for v in out.normal], 1)


@functools.lru_cache
def results(name):
    a, d = configurations(kind_of(name), seed=KINDS.index(name))
    t, s, n = run(name, a, d)
    ref = reference_distance(kind_of(name), a, d, np.broadcast_to(SIZES[name], a.shape))
    return a, d, t, s, n, ref


@pytest.mark.parametrize("name", KINDS)
def test_distance_matches_the_numpy_reference_to_1e_9(name):
    a, d, t, s, n, ref = results(name)
    assert np.all(np.isfinite(s)) and np.all((t >= 0) & (t <= 1))
    np.testing.assert_allclose(s, ref, atol=1e-9, rtol=0)
    # the value is attained: s_O (the reference's, point by point) at our closest point is our distance
    p = (a + t[:, None] * d)[:, None]
    at_t = pointwise_sdf(kind_of(name), p, np.broadcast_to(SIZES[name], a.shape))[:, 0]
    if kind_of(name) == SUPPORT:  # the bottom plane itself belongs to the arm's side (rounding of t)
        on_bottom = np.abs(p[:, 0, 2] + H[2]) < 1e-12
        at_t = np.where(on_bottom, s, at_t)
    np.testing.assert_allclose(at_t, s, atol=1e-12, rtol=0)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    assert (s < 0).sum() > 100 and (s > 0).sum() > 100  # both regimes covered


def mujoco_scene(name):
    """A model with an arm capsule, an arm sphere (zero-length segments) and the obstacle at the origin."""
    spec = mujoco.MjSpec()
    add = spec.worldbody.add_geom
    size = SIZES[name]
    if name == PLANE:
        add(name="obstacle", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1])
    elif name in (BOX, SUPPORT):
        add(name="obstacle", type=mujoco.mjtGeom.mjGEOM_BOX, size=size)
    elif name == CAPSULE:
        add(name="obstacle", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[size[0], size[1], 0])
    else:
        add(name="obstacle", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[size[0], 0, 0])
    for geom, gtype in (("arm", mujoco.mjtGeom.mjGEOM_CAPSULE), ("arm_sphere", mujoco.mjtGeom.mjGEOM_SPHERE)):
        body = spec.worldbody.add_body(name=geom, mocap=True)
        body.add_geom(name=geom, type=gtype, size=[R_ARM, 0.1, 0], contype=0, conaffinity=0)
    return spec.compile()


def mujoco_distance(model, a, d):
    """mj_geomDistance between the arm capsule A B (radius R_ARM) and the obstacle, for each row."""
    data = mujoco.MjData(model)
    out = np.zeros(len(a))
    arm, sphere = model.geom("arm").id, model.geom("arm_sphere").id
    for i, (ai, di) in enumerate(zip(a, d, strict=True)):
        length = np.linalg.norm(di)
        g = arm if length > 0 else sphere
        mocap = model.body_mocapid[model.geom_bodyid[g]]
        data.mocap_pos[mocap] = ai + 0.5 * di
        if length > 0:
            mujoco.mju_quatZ2Vec(data.mocap_quat[mocap], di / length)
            model.geom_size[g][1] = 0.5 * length
        mujoco.mj_kinematics(model, data)
        out[i] = mujoco.mj_geomDistance(model, data, g, model.geom("obstacle").id, 10.0, None)
    return out


@pytest.mark.parametrize("name", KINDS)
def test_distance_matches_mujoco_where_the_axis_is_outside(name):
    """Outside (the capsule's axis outside the obstacle, its surface possibly into it): mj_geomDistance to
    1e-9; a support is a box there. Zero-length segments are MuJoCo spheres."""
    a, d, _, s, _, _ = results(name)
    rows = np.flatnonzero(s > 0)[::3]
    mj = mujoco_distance(mujoco_scene(name), a[rows], d[rows])
    np.testing.assert_allclose(s[rows] - R_ARM, mj, atol=1e-9, rtol=0)
    assert len(rows) > 300


def smooth_fd(f, x, h=1e-6):
    """Central differences of f (N,) in each of x's 6 columns, and where f is smooth (one-sided agree)."""
    f0 = f(x)
    cols, ok = [], []
    for j in range(x.shape[1]):
        e = np.zeros_like(x)
        e[:, j] = h
        fp, fm = f(x + e), f(x - e)
        cols.append((fp - fm) / (2 * h))
        ok.append(np.abs((fp - f0) - (f0 - fm)) < 1e-4 * h)
    return np.stack(cols, 1), np.stack(ok, 1)


@pytest.mark.parametrize("name", KINDS)
def test_gradient_is_the_envelope_theorems_and_matches_fd(name):
    """d s / d (A, B) = ((1 - t) n, t n) (what distance_jacobian builds on), from jax.grad too, and equal
    to central differences wherever s is smooth, except on a box's inside ridges (two faces, adjacent or
    opposite, equally deep: the documented cases)."""
    a, d, t, s, n, _ = results(name)
    a, d, t, s, n = a[:1500], d[:1500], t[:1500], s[:1500], n[:1500]
    envelope = np.concatenate([(1 - t)[:, None] * n, t[:, None] * n], 1)
    kind = kind_of(name)
    size = jnp.asarray(np.broadcast_to(SIZES[name], a.shape))

    def total(ab):
        A, B = ab[:, :3], ab[:, 3:]
        out = segment_distance.segment_closest(kind, tuple(A.T), tuple((B - A).T), tuple(size.T))
        return jnp.sum(out.distance)

    grad = np.array(jax.jit(jax.grad(total))(jnp.asarray(np.concatenate([a, a + d], 1))))
    assert np.all(np.isfinite(grad))

    def dist(ab):
        return run(name, ab[:, :3], ab[:, 3:] - ab[:, :3])[1]

    fd, ok = smooth_fd(dist, np.concatenate([a, a + d], 1))
    if kind in (BOX, SUPPORT):  # inside, on a ridge: the row is one face's (documented)
        p = a + t[:, None] * d
        depth = np.abs(p) - H
        if kind == SUPPORT:
            depth[:, 2] = p[:, 2] - H[2]
        top2 = np.sort(depth, axis=1)[:, 1:]
        nearest = np.argmax(depth, axis=1)  # across a mid-plane, equally deep below two opposite faces
        mid = (np.abs(p[np.arange(len(p)), nearest]) < 1e-9) & ((kind == BOX) | (nearest < 2))
        # a support's deepest point on its bottom plane: the cut moves with the segment (module docs)
        on_bottom = (kind == SUPPORT) & (np.abs(p[:, 2] + H[2]) < 1e-9)
        ridge = (s < 0) & ((np.abs(top2[:, 1] - top2[:, 0]) < 1e-9) | mid | on_bottom)
        ok &= ~ridge[:, None]
        # jax.grad splits a tie of the inside maximum evenly between the faces
        grad[ridge] = envelope[ridge]
    np.testing.assert_allclose(grad, envelope, atol=1e-12)
    np.testing.assert_allclose(envelope[ok], fd[ok], atol=1e-6)
    assert ok.mean() > 0.6


def test_no_nan_in_values_or_gradients_in_degenerate_cases():
    """Zero-length segments, d_i = 0, ends exactly on faces and distance exactly 0."""
    h = H
    cases = np.array(
        [
            [0, 0, 0, 0, 0, 0],  # a point at the centre
            [h[0], 0, 0, 0, 0, 0],  # a point on a face: distance exactly 0
            [h[0], h[1], h[2], 0, 0, 0],  # a point on a corner
            [h[0], 0, 0, 0, 0.1, 0],  # in a face, parallel to it
            [h[0], -h[1], h[2], 0, 2 * h[1], 0],  # along an edge
            [0, 0, -h[2], 0, 0, 0],  # on the support's bottom plane
            [0, 0, -1, 0, 0, 2],  # through the whole slab, from below
            [0, 0, 0, 0, 0, 0.1],  # on the capsule's axis
        ]
    )
    for name in KINDS:
        kind = kind_of(name)
        size = jnp.asarray(np.broadcast_to(SIZES[name], (len(cases), 3)))

        def total(ab, kind=kind, size=size):
            A, B = ab[:, :3], ab[:, :3] + ab[:, 3:]
            out = segment_distance.segment_closest(kind, tuple(A.T), tuple((B - A).T), tuple(size.T))
            return jnp.sum(out.distance + sum(out.normal) + out.t)

        for dtype in (jnp.float64, jnp.float32):
            x = jnp.asarray(cases, dtype)
            value, grad = jax.jit(jax.value_and_grad(total))(x)
            assert np.isfinite(float(value)) and np.all(np.isfinite(np.asarray(grad))), (name, dtype)


@pytest.mark.parametrize("name", KINDS)
def test_float32_agrees_with_float64(name):
    """Rounding in float32 (eps 6e-8 of coordinates up to 0.6 m): distances agree to 1e-6 m everywhere,
    at the boundary (|s| < 1e-4) too, where the inside LP and the outside quadratic meet."""
    a, d, _, s, _, _ = results(name)
    a32, d32 = a.astype(np.float32), d.astype(np.float32)
    _, s32, n32 = run(name, a32, d32, jnp.float32)
    assert s32.dtype == np.float32
    # the float64 answer for the float32-rounded input, so that only the arithmetic differs
    _, s64, _ = run(name, a32.astype(np.float64), d32.astype(np.float64))
    if kind_of(name) == SUPPORT:  # the documented jump at the bottom face: rounding decides the side
        z = np.stack([a[:, 2], a[:, 2] + d[:, 2]], 1)
        jump = np.any(np.abs(z + H[2]) < 1e-6, axis=1) | (np.abs(d[:, 2]) < 1e-6)
        jump &= np.abs(s32 - s64) > 1e-6
        assert jump.mean() < 0.1
        s32, s64, s, n32 = s32[~jump], s64[~jump], s[~jump], n32[~jump]
    np.testing.assert_allclose(s32, s64, atol=1e-6, rtol=0)
    near = np.abs(s64) < 1e-4
    np.testing.assert_allclose(s32[near], s64[near], atol=3e-7, rtol=0)
    np.testing.assert_allclose(np.linalg.norm(n32, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(s64, s, atol=1e-6)  # the inputs' rounding itself
