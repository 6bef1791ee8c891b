"""Whole-arm clearance geometry against MuJoCo C (mj_geomDistance), a NumPy sampling reference and FD."""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from arm_configs import random_configs
from segment_reference import reference_distance

from bcijax.errors import InvalidParameter
from bcijax.ik.clearance import (
    BOX,
    CAPSULE,
    PAIR_ORDER,
    PLANE,
    SUPPORT,
    add_obstacles,
    build_pairs,
    clearance,
)
from bcijax.ik.kinematics import from_model
from bcijax.robots import load_model

N_CONFIGS = 24
N_SHALLOW = 8  # of which chosen (by MuJoCo C) to put some geom less than its radius into an obstacle
SCENES = ("jaco2_table", "wam_board")


@functools.lru_cache
def capsule_model(name):
    """The scene with every cylinder obstacle turned into the capsule bcijax uses for it."""
    model = load_model(name)
    for obstacle in build_pairs(model).obstacles:
        if model.geom_type[obstacle.geom_id] == mujoco.mjtGeom.mjGEOM_CYLINDER:
            model.geom_type[obstacle.geom_id] = mujoco.mjtGeom.mjGEOM_CAPSULE
    return model


def test_only_the_table_the_arm_stands_on_is_a_support_with_its_top_as_local_z():
    for name in SCENES:
        m = load_model(name)
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        for o in build_pairs(m).obstacles:
            g = o.geom_id
            np.testing.assert_allclose(o.pos, d.geom_xpos[g], atol=1e-12)  # where MuJoCo has it
            if o.name == "table":  # the Jaco2's base stands on its top face, z = 0
                assert o.kind == SUPPORT
                np.testing.assert_allclose(o.rot[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
                np.testing.assert_allclose(o.size, m.geom_size[g], atol=1e-12)
                assert abs(o.pos[2] + o.size[2]) < 1e-12
            else:
                assert o.kind != SUPPORT


def test_a_capsule_past_a_thin_tables_mid_plane_is_pushed_up_through_the_top():
    """The gradient flip: inside a box the nearest face decides, so in a 1 cm table a capsule whose axis
    is more than 5 mm below the top would be pushed down through the bottom. A support pushes it up:
    wherever the closest axis point is inside the table, past the mid-plane and nearer the top than any
    side, the normal is +z and the distance is the axis point's height minus the radius. Under the
    table (outside it) the distance is the box's, as mj_geomDistance has it."""
    model = load_model("jaco2_table")
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table")
    model.geom_size[g][2], model.geom_pos[g][2] = 0.005, -0.005  # a 1 cm table, top still at z = 0
    kin = from_model(model)
    pairs = build_pairs(model, kin)
    rows = np.array([i for i, n in enumerate(pairs.names) if n.endswith("|table")])
    qs = random_configs(model, 3000, 5)
    out = jax.jit(jax.vmap(lambda q: clearance(kin, pairs, q)))(jnp.asarray(qs))
    r = pairs.geom_radius[pairs.pair_geom[rows]]
    dist = np.asarray(out.distance_m)[:, rows]
    normal = np.asarray(out.normal)[:, rows]
    axis = np.asarray(out.point_arm)[:, rows] + r[None, :, None] * normal  # closest axis point p*
    side = np.minimum(0.5 - np.abs(axis[..., 0] + 0.4), 0.6 - np.abs(axis[..., 1]))  # to the nearest side
    z = axis[..., 2]
    deep = (z < -0.005) & (z > -0.01 + 1e-6) & (side > 1e-6 - z)
    assert deep.sum() >= 10
    np.testing.assert_allclose(normal[deep], np.broadcast_to([0.0, 0.0, 1.0], normal[deep].shape), atol=1e-12)
    np.testing.assert_allclose(dist[deep], (z - r[None])[deep], atol=1e-9)
    # the capsule wholly under the table top's plane and separated: MuJoCo's box distance
    under = np.flatnonzero(np.any((dist > 1e-3) & (z < -0.01), axis=1))[:20]
    assert len(under) >= 5
    for k in under:
        mj = mujoco_distances(model, pairs, qs[k])[0][rows]
        sep = dist[k] > 1e-3
        np.testing.assert_allclose(dist[k][sep], mj[sep], atol=1e-9)


@functools.lru_cache
def scene(name):
    model = load_model(name)
    kin = from_model(model)
    pairs = build_pairs(model, kin)
    run = jax.jit(jax.vmap(lambda q: clearance(kin, pairs, q)))
    qs = random_configs(model, N_CONFIGS - N_SHALLOW, seed=SCENES.index(name) + 1)
    qs = np.concatenate([qs, shallow_penetrations(name, pairs, N_SHALLOW)])
    return model, kin, pairs, run, qs, run(jnp.asarray(qs))


def shallow_penetrations(name, pairs, n):
    """n random configurations where mj_geomDistance puts some arm geom 0-radius into an obstacle."""
    model = capsule_model(name)
    radius = pairs.geom_radius[pairs.pair_geom]
    chosen = []
    for q in random_configs(model, 4000, seed=11):
        dist = mujoco_distances(model, pairs, q)[0]
        if np.any((dist < -1e-3) & (dist > -0.8 * radius)):
            chosen.append(q)
            if len(chosen) == n:
                return np.array(chosen)
    raise AssertionError(f"only {len(chosen)} shallow penetrations found")


def mujoco_distances(model, pairs, q):
    """(P,) signed distances and (P, 6) fromto from mj_geomDistance at q."""
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    dist, fromto = np.zeros(len(pairs.names)), np.zeros((len(pairs.names), 6))
    for i, (g, o) in enumerate(zip(pairs.pair_geom, pairs.pair_obstacle, strict=True)):
        dist[i] = mujoco.mj_geomDistance(
            model, data, int(pairs.geom_id[g]), int(pairs.obstacles[o].geom_id), 10.0, fromto[i]
        )
    return dist, fromto, data


def segment_ends(model, pairs, q):
    """(P, 2, 3) world end points of each pair's arm segment, from MuJoCo's geom_xpos and geom_xmat."""
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    out = np.zeros((len(pairs.names), 2, 3))
    for i, g in enumerate(pairs.pair_geom):
        gid = int(pairs.geom_id[g])
        centre, axis = data.geom_xpos[gid], data.geom_xmat[gid].reshape(3, 3)[:, 2]
        half = model.geom_size[gid][1] if model.geom_type[gid] != mujoco.mjtGeom.mjGEOM_SPHERE else 0.0
        out[i] = centre - half * axis, centre + half * axis
    return out


def numpy_reference(model, data, pairs, n_samples=20001):
    """Independent distances (P,) twice: the arm segment from MuJoCo's geom_xpos/xmat, sampled densely in
    t; and refined to rounding (tests/segment_reference.py: samples, then golden section)."""
    out, exact = np.zeros(len(pairs.names)), np.zeros(len(pairs.names))
    t = np.linspace(0.0, 1.0, n_samples)
    for i, (g, o) in enumerate(zip(pairs.pair_geom, pairs.pair_obstacle, strict=True)):
        gid = int(pairs.geom_id[g])
        centre, axis = data.geom_xpos[gid], data.geom_xmat[gid].reshape(3, 3)[:, 2]
        half = model.geom_size[gid][1] if model.geom_type[gid] != mujoco.mjtGeom.mjGEOM_SPHERE else 0.0
        pts = centre - half * axis + (2 * half * t)[:, None] * axis
        ob = pairs.obstacles[o]
        local = (pts - ob.pos) @ ob.rot
        if ob.kind == PLANE:
            sdf = local[:, 2]
        elif ob.kind in (BOX, SUPPORT):
            excess = np.abs(local) - ob.size
            if ob.kind == SUPPORT:  # inside: the sides and the top (local +z) only
                inner = np.maximum(np.maximum(excess[:, 0], excess[:, 1]), local[:, 2] - ob.size[2])
            else:
                inner = excess.max(axis=1)
            outside = np.linalg.norm(np.maximum(excess, 0), axis=1)
            sdf = np.where(outside > 0, outside, np.minimum(inner, 0))
        else:
            z = np.clip(local[:, 2], -ob.size[1], ob.size[1])
            sdf = np.linalg.norm(local - np.outer(z, [0, 0, 1]), axis=1) - ob.size[0]
        out[i] = sdf.min() - model.geom_size[gid][0]
        a_l, d_l = (pts[0] - ob.pos) @ ob.rot, (pts[-1] - pts[0]) @ ob.rot
        size = ob.size[None] if ob.kind != PLANE else np.zeros((1, 3))
        exact[i] = reference_distance(ob.kind, a_l[None], d_l[None], size)[0] - model.geom_size[gid][0]
    return out, exact


@pytest.mark.parametrize("name", SCENES)
def test_pairs_and_exclusions(name):
    _, _, pairs, *_ = scene(name)
    excluded = {g for g, _ in pairs.excluded if "|" not in g}
    expected = {"jaco2_table": {"base", "link1"}, "wam_board": {"base", "link1"}}[name]
    assert excluded == expected
    # every other arm geom against every obstacle
    obstacles = {"jaco2_table": ["table", "bottle"], "wam_board": ["floor", "board"]}[name]
    assert sorted(o.name for o in pairs.obstacles) == sorted(obstacles)
    constant_pairs = {n for n, _ in pairs.excluded if "|" in n}
    assert constant_pairs == {"jaco2_table": set(), "wam_board": {"link2|floor"}}[name]
    assert len(pairs.names) == len(pairs.geom_names) * len(obstacles) - len(constant_pairs)
    order = [PAIR_ORDER.index(k) for k in pairs.kind]  # planes, boxes, supports, capsules
    assert order == sorted(order)
    # measured independently with MuJoCo C: the excluded geoms' distances do not depend on q
    mj = capsule_model(name)
    ids = {mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_GEOM, g): g for g in range(mj.ngeom)}
    data = mujoco.MjData(mj)
    checks = [(g, o) for g in expected for o in obstacles] + [tuple(p.split("|")) for p in constant_pairs]
    kept = tuple(pairs.names[0].split("|"))  # a kept pair does move: the rule is not vacuous
    values, checks = [], [*checks, kept]
    for q in random_configs(mj, 8, seed=5):
        data.qpos[:] = q
        mujoco.mj_kinematics(mj, data)
        values.append([mujoco.mj_geomDistance(mj, data, ids[g], ids[o], 10, None) for g, o in checks])
    spread = np.ptp(np.array(values), axis=0)
    assert spread[:-1].max() < 1e-12 and spread[-1] > 1e-3


@pytest.mark.parametrize("name", SCENES)
def test_distances_and_points_match_mujoco(name):
    """Separated and shallow penetration (capsule axis outside the obstacle): mj_geomDistance exactly."""
    _, _, pairs, _, qs, out = scene(name)
    model = capsule_model(name)
    radius = pairs.geom_radius[pairs.pair_geom]
    n_checked = n_penetrating = 0
    for k, q in enumerate(qs):
        dist, fromto, _ = mujoco_distances(model, pairs, q)
        ours = np.asarray(out.distance_m[k])
        shallow = ours > -radius
        np.testing.assert_allclose(ours[shallow], dist[shallow], atol=1e-9)
        gap = np.linalg.norm(np.asarray(out.point_arm[k] - out.point_obstacle[k]), axis=1)
        np.testing.assert_allclose(gap, np.abs(ours), atol=1e-9)
        # closest points agree with MuJoCo's where they are unique: strictly separated, and not a capsule
        # parallel to a plane (a whole side of it is closest; MuJoCo and bcijax may pick different ends)
        normal = np.asarray(out.normal[k])
        ends = segment_ends(model, pairs, q)
        parallel = (pairs.kind == PLANE) & (np.abs(np.sum(normal * (ends[:, 1] - ends[:, 0]), axis=1)) < 1e-9)
        sep = (ours > 1e-3) & ~parallel
        np.testing.assert_allclose(np.asarray(out.point_arm[k])[sep], fromto[sep, :3], atol=1e-6)
        np.testing.assert_allclose(np.asarray(out.point_obstacle[k])[sep], fromto[sep, 3:], atol=1e-6)
        n_checked += shallow.sum()
        n_penetrating += (shallow & (ours < 0)).sum()
    assert n_penetrating >= N_SHALLOW and n_checked > 0.5 * out.distance_m.size


@pytest.mark.parametrize("name", SCENES)
def test_distances_match_numpy_sampling_including_deep_penetration(name):
    _, _, pairs, _, qs, out = scene(name)
    model = capsule_model(name)
    radius = pairs.geom_radius[pairs.pair_geom]
    n_deep = 0
    for k, q in enumerate(qs):
        _, _, data = mujoco_distances(model, pairs, q)
        sampled, exact = numpy_reference(model, data, pairs)
        ours = np.asarray(out.distance_m[k])
        # sampling step 5e-5 of a segment <= 0.5 m: the samples are at most 3e-5 m above the minimum
        assert np.all(ours <= sampled + 1e-9) and np.all(ours >= sampled - 3e-5)
        np.testing.assert_allclose(ours, exact, atol=1e-9, rtol=0)
        n_deep += (ours <= -radius).sum()
    assert n_deep >= 3


@functools.lru_cache
def single(name):
    _, kin, pairs, *_ = scene(name)
    return jax.jit(lambda q: clearance(kin, pairs, q).distance_m)


def smooth_central_fd(f, q, h):
    """Central differences (nv, P) and a mask of entries where f is smooth (one-sided slopes agree)."""
    cols, ok = [], []
    f0 = f(q)
    for j in range(len(q)):
        e = np.zeros_like(q)
        e[j] = h
        fp, fm = f(q + e), f(q - e)
        cols.append((fp - fm) / (2 * h))
        ok.append(np.abs((fp - f0) - (f0 - fm)) < 1e-3 * h)
    return np.array(cols).T, np.array(ok).T


def kink(pairs, out, k, radius):
    """(P,) bool: box and support pairs whose deepest axis point is inside, equally deep below two faces
    (a ridge; two opposite faces: on a box's mid-plane, the distance locally constant), or a support's on
    its bottom plane (a segment through the whole table: the cut moves with the segment; the distance is
    locally constant, minus the thickness minus r, where the top is the nearest face there)."""
    normal = np.asarray(out.normal[k])
    axis = np.asarray(out.point_arm[k]) + radius[:, None] * normal  # p*
    local = np.einsum("pji,pj->pi", pairs.obs_rot, axis - pairs.obs_pos)
    depth = np.abs(local) - pairs.obs_size  # below each face pair (<= 0 inside)
    depth[:, 2] = np.where(pairs.kind == SUPPORT, local[:, 2] - pairs.obs_size[:, 2], depth[:, 2])
    top2 = np.sort(depth, axis=1)[:, 1:]
    inside = np.all(np.abs(local) < pairs.obs_size, axis=1)
    on_bottom = (pairs.kind == SUPPORT) & (np.abs(local[:, 2] + pairs.obs_size[:, 2]) < 1e-9)
    nearest = np.argmax(depth, axis=1)
    mid = (np.abs(local[np.arange(len(local)), nearest]) < 1e-9) & ((pairs.kind == BOX) | (nearest < 2))
    on_ridge = inside & ((np.abs(top2[:, 1] - top2[:, 0]) < 1e-9) | mid)
    return np.isin(pairs.kind, (BOX, SUPPORT)) & (on_ridge | on_bottom)


@pytest.mark.parametrize("name", SCENES)
def test_jacobian_matches_fd_of_own_distance_and_of_mujoco(name):
    _, _, pairs, _, qs, out = scene(name)
    model = capsule_model(name)
    own = single(name)
    radius = pairs.geom_radius[pairs.pair_geom]
    n_smooth = 0
    for k, q in enumerate(qs[:8]):
        jac = np.asarray(out.jacobian[k])
        fd_own, ok_own = smooth_central_fd(lambda x: np.asarray(own(jnp.asarray(x))), q, 1e-6)
        # inside a box, on a ridge the distance mixes two faces' gradients, and where a segment crosses
        # the whole table it is locally constant; the row is one face's (clearance.py's docstring)
        ok_own &= ~kink(pairs, out, k, radius)[:, None]
        np.testing.assert_allclose(jac[ok_own], fd_own[ok_own], atol=2e-6)
        fd_mj, ok_mj = smooth_central_fd(lambda x: mujoco_distances(model, pairs, x)[0], q, 1e-6)
        shallow = np.asarray(out.distance_m[k]) > -pairs.geom_radius[pairs.pair_geom]
        ok = ok_mj & shallow[:, None]
        np.testing.assert_allclose(jac[ok], fd_mj[ok], atol=2e-6)
        n_smooth += ok.sum()
    assert n_smooth > 0.5 * 8 * jac.size


@pytest.mark.parametrize("name", SCENES)
def test_vmap_equals_single_and_float32(name):
    _, kin, pairs, run, qs, out = scene(name)
    one = jax.jit(lambda q: clearance(kin, pairs, q))
    for k in (0, 5):
        single_out = one(jnp.asarray(qs[k]))
        for a, b in zip(single_out, out, strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b[k]), atol=1e-12)
    # the batch-last layout (nv, B) -> (P, ..., B) gives the same numbers
    last = jax.jit(lambda q: clearance(kin, pairs, q))(jnp.asarray(qs.T))
    for a, b in zip(last, out, strict=True):
        np.testing.assert_allclose(np.moveaxis(np.asarray(a), -1, 0), np.asarray(b), atol=1e-12)
    out32 = run(jnp.asarray(qs, jnp.float32))
    assert out32.distance_m.dtype == jnp.float32
    # closed-form closest points: 2.2e-7 m measured (the golden section's 2e-5 tolerance before)
    np.testing.assert_allclose(np.asarray(out32.distance_m), np.asarray(out.distance_m), atol=1e-6)
    # the Jacobian follows the closest point, which float32 rounding may move along a flat minimum (a
    # capsule parallel to a face) or switch at a tie: compare where the points agree to 0.1 mm (all of
    # them here, measured; more than 0.9 with the search)
    same = (np.linalg.norm(np.asarray(out32.point_arm) - np.asarray(out.point_arm), axis=-1) < 1e-4) & (
        np.sum(np.asarray(out32.normal) * np.asarray(out.normal), axis=-1) > 1 - 1e-6
    )
    assert same.mean() > 0.99
    # float32 against float64: 6.6e-7 measured at the suite's optimisation level 0 (2.0e-4 with the search)
    np.testing.assert_allclose(np.asarray(out32.jacobian)[same], np.asarray(out.jacobian)[same], atol=3e-6)


def test_degenerate_inputs_give_no_nan_and_the_hand_computed_values():
    """Sphere on a capsule axis, box centred on a segment end, zero-length segments, parallel planes."""
    model, kin, pairs, *_ = scene("wam_board")
    q0 = np.zeros(kin.nv)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    gid = {n: int(pairs.geom_id[i]) for i, n in enumerate(pairs.geom_names)}
    link5_centre = data.geom_xpos[gid["link5"]].copy()
    wrist = data.geom_xpos[gid["wrist"]].copy()  # a sphere arm geom: zero-length segment
    extra = add_obstacles(
        pairs,
        spheres=[{"name": "on_axis", "pos": link5_centre, "radius": 0.02}],
        boxes=[{"name": "at_wrist", "pos": wrist, "half_size": [0.01, 0.02, 0.03]}],
        planes=[{"name": "ceiling", "point": [0, 0, 3.0], "normal": [0, 0, -1.0]}],
    )
    f = jax.jit(lambda q: clearance(kin, extra, q))
    out = f(jnp.asarray(q0))
    for leaf in out:
        assert np.all(np.isfinite(np.asarray(leaf)))
    grad = jax.jit(jax.grad(lambda q: jnp.sum(clearance(kin, extra, q).distance_m)))(jnp.asarray(q0))
    assert np.all(np.isfinite(np.asarray(grad)))
    d = dict(zip(extra.names, np.asarray(out.distance_m), strict=True))
    assert d["link5|on_axis"] == pytest.approx(-(0.045 + 0.02), abs=1e-12)
    assert d["wrist|at_wrist"] == pytest.approx(-(0.05 + 0.01), abs=1e-12)
    # ceiling (normal down): distance = 3 - highest end point - radius, computed from MuJoCo's geoms
    assert "link2|ceiling" in {n for n, _ in extra.excluded}  # horizontal, spun only by J1: constant
    for name in extra.geom_names:
        if name == "link2":
            continue
        g = gid[name]
        centre, axis = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)[:, 2]
        half = model.geom_size[g][1] if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_SPHERE else 0.0
        top = max((centre + half * axis)[2], (centre - half * axis)[2])
        assert d[f"{name}|ceiling"] == pytest.approx(3.0 - top - model.geom_size[g][0], abs=1e-12)
    # q = 0 puts the WAM straight up: segments parallel to the floor's normal, the floor plane tied
    assert np.all(np.isfinite(np.asarray(extra.obs_rot)))
    kinds = set(extra.kind.tolist())
    assert kinds == {PLANE, BOX, CAPSULE}  # no support: the WAM stands on the floor plane


def test_exclude_and_bad_obstacles():
    model = load_model("jaco2_table")
    kin = from_model(model)
    pairs = build_pairs(model, kin, exclude=("bottle", ("hand", "table")))
    assert not any(n.endswith("|bottle") for n in pairs.names) and "hand|table" not in pairs.names
    assert "link4|table" in pairs.names
    with pytest.raises(InvalidParameter, match="radius"):
        add_obstacles(pairs, spheres=[{"name": "s", "pos": [0, 0, 0], "radius": -0.1}])
    with pytest.raises(InvalidParameter, match="nonzero"):
        add_obstacles(pairs, planes=[{"name": "p", "point": [0, 0, 0], "normal": [0, 0, 0]}])
    with pytest.raises(InvalidParameter, match="rotation"):
        add_obstacles(
            pairs, boxes=[{"name": "b", "pos": [0, 0, 0], "half_size": [1, 1, 1], "rot": 2 * np.eye(3)}]
        )
    with pytest.raises(InvalidParameter, match="unique"):
        add_obstacles(pairs, spheres=[{"name": "table", "pos": [0, 0, 0], "radius": 0.1}])
    with pytest.raises(InvalidParameter, match="shape"):
        clearance(kin, pairs, jnp.zeros(3))
    with pytest.raises(InvalidParameter, match="shape"):
        clearance(kin, pairs, jnp.zeros(()))


def test_plain_data_obstacles_and_param_spheres_as_set_tasks_match_mujoco():
    """ik_model's obstacles= (plain data: a box with a quaternion, a sphere, a plane) and IKParams'
    spheres (against every arm geom) give the set tasks' distances of MuJoCo C: the same obstacles added
    to the MJCF with MjSpec, mj_geomDistance minus the margin (spheres: their radius holds it)."""
    from bcijax.ik import reference_tasks, srmtp
    from bcijax.robots import model_path

    quat = np.array([np.cos(0.3), 0.0, np.sin(0.3), 0.0])  # (w, x, y, z): 0.6 rad about y
    box = {"name": "crate", "pos": [-0.4, 0.2, 0.2], "size": [0.05, 0.1, 0.08], "quat": quat.tolist()}
    ball = {"name": "ball", "pos": [-0.2, -0.25, 0.35], "radius": 0.06}
    wall = {"name": "wall", "point": [0.0, -0.5, 0.0], "normal": [0.0, 1.0, 0.0]}
    model = srmtp.ik_model(
        load_model("jaco2"), "grasp", obstacles={"boxes": [box], "spheres": [ball], "planes": [wall]}
    )
    centre, rho = np.array([-0.3, 0.0, 0.45]), 0.07  # a sphere of the parameters
    params = srmtp.ik_params(
        dtype=jnp.float64, clearance_m=0.01, sphere_centers_m=[centre], sphere_radii_m=[rho]
    )
    spec = mujoco.MjSpec.from_file(str(model_path("jaco2")))
    add = spec.worldbody.add_geom
    add(name="crate", type=mujoco.mjtGeom.mjGEOM_BOX, pos=box["pos"], size=box["size"], quat=quat)
    add(name="ball", type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=ball["pos"], size=[ball["radius"], 0, 0])
    to_y = [np.sqrt(0.5), -np.sqrt(0.5), 0.0, 0.0]  # -90 deg about x: the plane's z axis onto +y
    add(name="wall", type=mujoco.mjtGeom.mjGEOM_PLANE, pos=wall["point"], size=[0, 0, 1], quat=to_y)
    add(name="param_sphere", type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=centre, size=[rho, 0, 0])
    mj = spec.compile()
    ids = {mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_GEOM, g): g for g in range(mj.ngeom)}
    layout = srmtp.task_layout(model, 1)
    tasks = jax.jit(lambda q: srmtp.set_tasks(model, params, q).sigma)
    data = mujoco.MjData(mj)
    n_close = 0
    for q in random_configs(mj, 12, seed=21):
        sigma = np.asarray(tasks(jnp.asarray(q)))
        data.qpos[:] = q
        mujoco.mj_kinematics(mj, data)
        far = None
        for row, name in enumerate(layout.names):
            if "|" not in name:
                continue  # a joint limit
            geom, obstacle = name.split("|")
            if geom.endswith("@far"):  # a capsule's far end: the MuJoCo oracle's end spheres
                if far is None:
                    far = reference_tasks.set_tasks(load_model("jaco2"), model, params, q)[0]
                if far[row] >= 0:
                    assert sigma[row] == pytest.approx(far[row], abs=1e-9), (name, q)
                continue
            other = "param_sphere" if obstacle == "sphere0" else obstacle
            d = mujoco.mj_geomDistance(mj, data, ids[geom], ids[other], 10.0, None)
            if d <= -mj.geom_size[ids[geom]][0]:
                continue  # the axis inside the obstacle: MuJoCo's box penetration differs (module docs)
            margin = 0.0 if obstacle == "sphere0" else 0.01
            assert sigma[row] == pytest.approx(d - margin, abs=1e-9), (name, q)
            n_close += d < 0.1
    assert n_close >= 10  # some pairs were compared near contact
