"""The judge's screen (bcijax.sim.arm_screen): its forward kinematics against MuJoCo C, and its bounds
proven conservative against ``mj_geomDistance`` at random configurations near and inside the table."""

import mujoco
import numpy as np
import pytest

from bcijax.robots import load_model
from bcijax.sim import arm_check, arm_screen

# a slide + hinge arm (a capsule and a sphere) over a tilted box, a cylinder, a capsule and an ellipsoid
TOY = """<mujoco><worldbody>
<geom name="slab" type="box" size="0.4 0.3 0.02" pos="0.1 0 0" euler="0.2 -0.3 0.5"/>
<geom name="post" type="cylinder" size="0.05 0.2" pos="-0.3 0.2 0.1" euler="0.4 0 0"/>
<geom name="pill" type="capsule" size="0.04 0.1" pos="0.3 -0.3 0.15" euler="0 1 0.3"/>
<geom name="egg" type="ellipsoid" size="0.1 0.05 0.08" pos="-0.2 -0.3 0.2"/>
<body name="arm" pos="0 0 0.3"><inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
  <joint name="z" type="slide" axis="0 0 1" range="-0.5 0.5" ref="0.05"/>
  <body name="link" pos="0.05 0 0" quat="0.9 0.1 0.3 0.2"><joint name="tilt" axis="1 0.5 0" pos="0 0.02 0"/>
    <geom name="cap" type="capsule" size="0.05 0.1" pos="0 0.02 0" euler="1.2 0.3 0"/>
    <geom name="tip" type="sphere" size="0.03" pos="0.1 0.1 0"/>
  </body></body>
</worldbody></mujoco>"""


@pytest.fixture(scope="module")
def jaco():
    return arm_check.arm_check(load_model("jaco2_table"))


@pytest.fixture(scope="module")
def toy():
    return arm_check.arm_check(mujoco.MjModel.from_xml_string(TOY))


def _mujoco_poses(m, qs):
    d = mujoco.MjData(m)
    pos, rot = [], []
    for q in qs:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        pos.append(d.geom_xpos.copy())
        rot.append(d.geom_xmat.reshape(-1, 3, 3).copy())
    return np.array(pos), np.array(rot)


@pytest.mark.parametrize("which", ["jaco", "toy"])
def test_forward_kinematics_matches_mujoco(which, jaco, toy):
    check = {"jaco": jaco, "toy": toy}[which]
    m = check.model
    qs = np.random.default_rng(0).uniform(-7, 7, (40, m.nq))
    pos, rot = arm_screen.geom_poses(m, qs, range(m.ngeom))
    ref_pos, ref_rot = _mujoco_poses(m, qs)
    np.testing.assert_allclose(pos, ref_pos, atol=1e-12)
    np.testing.assert_allclose(rot, ref_rot, atol=1e-12)
    centre, axis = arm_screen.geom_axes(m, qs, range(m.ngeom))
    np.testing.assert_allclose(centre, ref_pos, atol=1e-12)
    np.testing.assert_allclose(axis, ref_rot[..., 2], atol=1e-12)


def _near_table(jaco, n, seed):
    """Configurations whose tool is near or inside the table top: random angles kept where MuJoCo puts
    some arm geom within 5 cm of the table (many inside it)."""
    rng = np.random.default_rng(seed)
    lo = np.where(jaco.model.jnt_limited, jaco.model.jnt_range[:, 0], 0.0)
    hi = np.where(jaco.model.jnt_limited, jaco.model.jnt_range[:, 1], 2 * np.pi)
    q = rng.uniform(lo, hi, (20 * n, 7))
    d = arm_check.distances(jaco, q, distmax_m=1.0)
    return q[d.min(axis=1) < 0.05][:n], d[d.min(axis=1) < 0.05][:n]


def test_bounds_never_exceed_the_distance_near_and_inside_the_table(jaco):
    q, exact = _near_table(jaco, 300, seed=1)
    assert len(q) == 300 and (exact < 0).any() and ((exact > 0) & (exact < 0.05)).any()
    bound = np.minimum(arm_screen.lower_bounds(jaco.model, q, jaco.pairs), 1.0)  # exact: clipped at 1 m
    # the bound is of the distance between the geoms, 0 for any penetration depth
    assert np.all(bound <= np.maximum(exact, 0.0) + 1e-12)
    assert np.all(bound[exact < 0] == 0)  # a penetrating pair's boxes overlap
    far = exact > 0.2
    assert far.any() and np.all(bound[far] > 0.0)  # and the bound is not vacuous far away
    # tight enough to be worth it: most pairs more than 5 cm away are screened out at 5 mm
    assert (bound[exact > 0.05] > 0.005).mean() > 0.8


def test_bounds_for_every_obstacle_shape(toy):
    """Boxes (tilted), cylinders, capsules and ellipsoids, a capsule and a sphere on the arm, slide and
    hinge joints with a reference position: bound <= mj_geomDistance everywhere."""
    m = toy.model
    rng = np.random.default_rng(2)
    q = np.column_stack([rng.uniform(-0.6, 0.6, 3000), rng.uniform(-np.pi, np.pi, 3000)])
    exact = arm_check.distances(toy, q, distmax_m=1.0)
    bound = np.minimum(arm_screen.lower_bounds(m, q, toy.pairs), 1.0)
    assert (exact < 0).any() and np.all(np.isfinite(bound))
    assert np.all(bound <= np.maximum(exact, 0.0) + 1e-12)
    assert (bound > 0.05).mean() > 0.3


def test_plane_obstacles_are_not_screened():
    m = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><geom name="floor" type="plane" size="1 1 0.1"/><body pos="0 0 0.5">'
        '<joint axis="0 1 0"/><geom type="capsule" size="0.05 0.1"/></body></worldbody></mujoco>'
    )
    check = arm_check.arm_check(m)
    assert np.all(arm_screen.lower_bounds(m, np.zeros((3, 1)), check.pairs) == -np.inf)


def test_judge_evaluates_less_and_stays_exact(jaco):
    """Walks that cross the table (the judge's own exactness test's data): exact where at most
    exact_below_m, and the screen leaves fewer exact distance evaluations than the path bound alone."""
    rng = np.random.default_rng(0)
    lo = np.where(jaco.model.jnt_limited, jaco.model.jnt_range[:, 0], 0.0)
    hi = np.where(jaco.model.jnt_limited, jaco.model.jnt_range[:, 1], 2 * np.pi)
    q = rng.uniform(lo, hi, (16, 1, 7)) + np.cumsum(rng.uniform(-0.6, 0.6, (16, 150, 7)) * 0.02, axis=1)
    m = arm_check.judge(jaco, q, np.zeros_like(q))
    plain = arm_check.judge(jaco, q, np.zeros_like(q), screen=False)
    full = np.stack([arm_check.distances(jaco, qi).min(axis=0) for qi in q])
    near = full <= 0.005
    assert near.any() and (~near).any()
    np.testing.assert_allclose(m.distance_m[near], full[near], atol=0)
    np.testing.assert_allclose(plain.distance_m[near], full[near], atol=0)
    assert np.all(m.distance_m[~near] > 0.005) and np.all(m.distance_m <= 0.05)
    assert m.evaluated.sum() < 0.5 * plain.evaluated.sum()
