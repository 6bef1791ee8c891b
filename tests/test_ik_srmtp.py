"""Set-based task-priority IK: pseudo-inverse limit, strict priority, convergence and safety."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bcijax.errors import InvalidParameter
from bcijax.ik import clearance, kinematics, srmtp
from bcijax.robots import arm_limits, load_model

JACO = load_model("jaco2_table")
LIMITS = arm_limits(JACO)
LO = np.where(LIMITS.limited, LIMITS.lower_rad, 0.0)
HI = np.where(LIMITS.limited, LIMITS.upper_rad, 2 * np.pi)


POSE, SPLIT = ("pose",), ("position", "orientation")


@functools.lru_cache
def model(levels=POSE, law="srmtp", box=False, solver="svd", clearance=False):
    """The Jaco2 on the table; the whole-arm clearance tasks only with ``clearance``."""
    return srmtp.ik_model(
        JACO, "grasp", levels=levels, law=law, workspace_box=box, clearance=clearance, solver=solver
    )


def free_params(**kwargs):
    return srmtp.ik_params(dtype=jnp.float64, **kwargs)


def mid_configs(n, seed, margin=0.4):
    return np.random.default_rng(seed).uniform(LO + margin, HI - margin, size=(n, 7))


@pytest.mark.parametrize("solver", ["svd", "cholesky"])
@pytest.mark.parametrize("levels", [POSE, SPLIT])
def test_no_damping_no_set_task_is_the_pseudo_inverse_solution(levels, solver):
    m = model(levels, solver=solver)
    params = free_params(damping_max=0.0)
    step = jax.jit(lambda q, pt, Rt: srmtp.step(m, params, q, pt, Rt))
    for q in mid_configs(5, seed=40):
        q = jnp.asarray(q)
        p, R, J = kinematics.site_jacobian(m.kin, q, m.tool_site)
        p_target = p + jnp.array([0.01, -0.005, 0.008])
        R_target = R @ jnp.asarray(_small_rotation())
        out = step(q, p_target, R_target)
        assert not np.any(out.active)
        xp = 2.0 * np.asarray(p_target - p)
        xo = 2.0 * np.asarray(srmtp.quaternion.orientation_error(R_target, R))
        Jn = np.asarray(J)
        if levels == POSE:
            expected = np.linalg.pinv(Jn) @ np.concatenate([xp, xo])
        else:
            Jp, Jo = Jn[:3], Jn[3:]
            expected = (
                np.linalg.pinv(Jp) @ xp + (np.eye(7) - np.linalg.pinv(Jp) @ Jp) @ np.linalg.pinv(Jo) @ xo
            )
        expected /= max(1.0, np.max(np.abs(expected) / np.asarray(m.vmax)))  # the same saturation
        np.testing.assert_allclose(out.qdot, expected, atol=1e-9)


def _small_rotation():
    c, s = np.cos(0.02), np.sin(0.02)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@pytest.mark.parametrize("solver", ["svd", "cholesky"])
@pytest.mark.parametrize("law", ["srmtp", "recursive"])
def test_strict_priority_with_a_frozen_joint(law, solver):
    m = model(POSE, law, solver=solver)
    params = free_params()
    q = mid_configs(1, seed=41)[0]
    q[1] = LIMITS.lower_rad[1] + 0.01  # joint 2 inside its activation band
    q = jnp.asarray(q)
    p, R, J = kinematics.site_jacobian(m.kin, q, m.tool_site)
    # a target that needs joint 2 to move towards its lower limit
    grad = np.asarray(J[:3, 1])
    p_target = p - 0.05 * grad / np.linalg.norm(grad)
    out = jax.jit(lambda *a: srmtp.step(m, params, *a))(q, p_target, R)
    index = 0 + list(m.limited).index(1)  # lower-limit task of joint 2
    assert bool(out.active[index])
    assert abs(float(out.qdot[1])) < 1e-10  # the frozen task's velocity (0) is achieved exactly
    if law == "recursive":  # 6 free joints for a 6-D pose: the pose velocity is still achieved
        xdot = np.concatenate([2.0 * np.asarray(p_target - p), np.zeros(3)])
        np.testing.assert_allclose(np.asarray(J) @ np.asarray(out.qdot), xdot, atol=1e-8)


@functools.lru_cache
def rollout_fn(levels, law, n_steps, box=False, solver="svd", clearance=False):
    m = model(levels, law, box, solver, clearance)

    @jax.jit
    def run(params, q0, p_target, R_target):
        q, log = srmtp.rollout(m, params, q0, p_target, R_target, n_steps)
        return q, (log.pos_error_m, log.ori_error, log.sigma, log.q)

    return jax.vmap(run, in_axes=(None, 0, 0, 0))


@pytest.mark.parametrize(
    "levels,law,solver",
    [(POSE, "srmtp", "svd"), (SPLIT, "recursive", "svd"), (POSE, "recursive", "cholesky")],
)
def test_converges_to_reachable_targets(levels, law, solver):
    m = model(levels, law, solver=solver)
    starts = mid_configs(16, seed=42)
    goals = mid_configs(16, seed=43)
    pose = jax.jit(jax.vmap(lambda q: kinematics.site_pose(m.kin, q, m.tool_site)))
    p_t, R_t = pose(jnp.asarray(goals))
    _, (pos_err, ori_err, _, _) = rollout_fn(levels, law, 1500, solver=solver)(
        free_params(), jnp.asarray(starts), p_t, R_t
    )
    pos_err, ori_err = np.asarray(pos_err), np.asarray(ori_err)
    converged = (pos_err[:, -1] < 1e-4) & (ori_err[:, -1] < 1e-4)
    assert converged.mean() >= 0.9, (pos_err[:, -1], ori_err[:, -1])
    # the error decreases: every run ends at least 100x below its start, and late errors do not grow
    assert np.all(pos_err[converged, -1] < pos_err[converged, 0] / 100)
    assert np.all(np.diff(pos_err[converged, -200:], axis=1) <= 1e-9)


@pytest.mark.parametrize("solver", ["svd", "cholesky"])
def test_never_violates_joint_limits_or_table(solver):
    m = model(POSE, "srmtp", solver=solver, clearance=True)
    params = srmtp.ik_params(dtype=jnp.float64, clearance_m=0.05)
    n = 64
    rng = np.random.default_rng(44)
    candidates = jnp.asarray(mid_configs(20 * n, seed=45))
    sigma0 = np.asarray(jax.jit(jax.vmap(lambda q: srmtp.set_tasks(m, params, q).sigma))(candidates))
    starts = candidates[np.flatnonzero(sigma0.min(axis=1) > 0.05)[:n]]  # start inside every set
    assert starts.shape[0] == n
    pose = jax.jit(jax.vmap(lambda q: kinematics.site_pose(m.kin, q, m.tool_site)))
    _, R_t = pose(starts)
    # targets below the table, or far beyond reach (forcing joints to their limits)
    p_t = np.column_stack([rng.uniform(-0.8, 0.8, n), rng.uniform(-0.8, 0.8, n), rng.uniform(-0.4, -0.05, n)])
    p_t[::2] *= np.array([3.0, 3.0, -3.0])
    _, (_, _, sigma, qs) = rollout_fn(POSE, "srmtp", 600, solver=solver, clearance=True)(
        params, starts, jnp.asarray(p_t), R_t
    )
    sigma = np.asarray(sigma)
    assert sigma.min() > -2e-3, sigma.min()  # no limit and no clearance violated by more than 2 mm / mrad
    qs = np.asarray(qs)
    limited = np.asarray(m.limited)
    assert np.all(qs[..., limited] >= np.asarray(m.lower) - 2e-3)
    assert np.all(qs[..., limited] <= np.asarray(m.upper) + 2e-3)


def test_saturation_keeps_direction_and_bounds():
    m = model()
    params = free_params(k_pos=50.0)
    q = jnp.asarray(mid_configs(1, seed=46)[0])
    p, R, _ = kinematics.site_jacobian(m.kin, q, m.tool_site)
    out = srmtp.step(m, params, q, p + jnp.array([0.3, 0.2, 0.1]), R)
    ratio = np.abs(np.asarray(out.qdot)) / np.asarray(m.vmax)
    assert ratio.max() == pytest.approx(1.0)


def test_validation():
    with pytest.raises(InvalidParameter, match="k_pos"):
        srmtp.ik_params(k_pos=0.0)
    with pytest.raises(InvalidParameter, match="levels"):
        srmtp.ik_model(JACO, "grasp", levels=("pose", "position"))  # position twice
    with pytest.raises(InvalidParameter, match="levels"):
        srmtp.ik_model(JACO, "grasp", levels=("elbow",))
    with pytest.raises(InvalidParameter, match="solver"):
        srmtp.ik_model(JACO, "grasp", solver="qr")
    with pytest.raises(InvalidParameter, match="law"):
        srmtp.ik_model(JACO, "grasp", law="qp")


def _axis_inside_an_obstacle(m):
    """A jitted test of ``q``: some arm geom deeper in an obstacle than its radius (its axis inside the
    table slab)."""
    depth = jnp.asarray(-m.pairs.geom_radius[m.pairs.pair_geom])
    return jax.jit(lambda q: jnp.any(clearance.clearance(m.kin, m.pairs, q).distance_m <= depth))


@pytest.mark.parametrize(
    "levels,law,box",
    [
        (POSE, "srmtp", True),
        (SPLIT, "srmtp", False),
        (SPLIT, "recursive", True),
        (("orientation",), "recursive", False),
    ],
)
def test_matches_numpy_reference_step_for_step(levels, law, box):
    """Against bcijax.ik.reference (NumPy + MuJoCo C kinematics), with set tasks active and inactive."""
    from bcijax.ik import reference

    m = model(levels, law, box, clearance=True)
    params = srmtp.ik_params(  # the whole-arm table clearance and a sphere by the arm: they often engage
        dtype=jnp.float64,
        joint_margin_rad=0.02,
        sphere_centers_m=[[0.3, 0.0, 0.5]],
        sphere_radii_m=[0.15],
    )
    step = jax.jit(lambda q, pt, Rt: srmtp.step(m, params, q, pt, Rt))
    pose = jax.jit(lambda q: kinematics.site_pose(m.kin, q, m.tool_site))
    inside = _axis_inside_an_obstacle(m)
    rng = np.random.default_rng(47)
    n_active = 0
    for q in mid_configs(40, seed=48, margin=0.0):
        q[rng.integers(0, 7)] = rng.uniform(LO.min(), HI.max())  # sometimes at or past a limit
        p, R = pose(jnp.asarray(q))
        p_target = np.asarray(p) + rng.normal(0, 0.2, 3)
        R_target = np.asarray(R) @ _small_rotation()
        if bool(inside(jnp.asarray(q))):  # mj_geomDistance differs from ours there (docs/ik.md)
            continue
        out = step(jnp.asarray(q), jnp.asarray(p_target), jnp.asarray(R_target))
        qdot, active = reference.step(JACO, m, params, q, p_target, R_target)
        np.testing.assert_array_equal(out.active, active)
        np.testing.assert_allclose(out.qdot, qdot, atol=1e-7)  # FD Jacobians of mj_geomDistance
        n_active += int(active.any())
    assert n_active >= 5  # the comparison covered active set-based tasks


@pytest.mark.parametrize("solver", ["svd", "cholesky"])
def test_sphere_obstacle_is_never_entered(solver):
    m = model(POSE, "recursive", solver=solver)
    center, radius = np.array([0.45, 0.0, 0.35]), 0.12
    params = srmtp.ik_params(dtype=jnp.float64, sphere_centers_m=[center], sphere_radii_m=[radius])
    candidates = jnp.asarray(mid_configs(400, seed=49))
    pose = jax.jit(jax.vmap(lambda q: kinematics.site_pose(m.kin, q, m.tool_site)))
    p0, R0 = pose(candidates)
    sigma0 = np.asarray(jax.jit(jax.vmap(lambda q: srmtp.set_tasks(m, params, q).sigma))(candidates))
    keep = np.flatnonzero(sigma0.min(axis=1) > 0.05)[:32]
    # aim straight through the sphere: the target is the start mirrored about its centre
    p_t = 2 * center - np.asarray(p0)[keep]
    _, (_, _, sigma, _) = rollout_fn(POSE, "recursive", 400, solver=solver)(
        params, candidates[keep], jnp.asarray(p_t), R0[keep]
    )
    sphere_sigma = np.asarray(sigma)[..., srmtp.task_layout(m, 1).rows("spheres")]  # every arm geom
    assert sphere_sigma.min() > -2e-3, sphere_sigma.min()
    assert sphere_sigma.min() < 0.05  # the obstacle was actually approached


@pytest.mark.parametrize("solver", ["svd", "cholesky"])
def test_workspace_box_is_never_left(solver):
    m = model(POSE, "recursive", True, solver)
    params = srmtp.ik_params(dtype=jnp.float64, box_min_m=(-0.5, -0.5, 0.1), box_max_m=(0.5, 0.5, 0.9))
    candidates = jnp.asarray(mid_configs(400, seed=50))
    sigma0 = np.asarray(jax.jit(jax.vmap(lambda q: srmtp.set_tasks(m, params, q).sigma))(candidates))
    keep = np.flatnonzero(sigma0.min(axis=1) > 0.05)[:32]
    assert keep.size >= 16
    rng = np.random.default_rng(51)
    p_t = rng.normal(0, 1.5, (keep.size, 3))  # mostly outside the box
    _, R0 = jax.jit(jax.vmap(lambda q: kinematics.site_pose(m.kin, q, m.tool_site)))(candidates[keep])
    _, (_, _, sigma, _) = rollout_fn(POSE, "recursive", 400, True, solver)(
        params, candidates[keep], jnp.asarray(p_t), R0
    )
    box_sigma = np.asarray(sigma)[..., -6:]
    assert box_sigma.min() > -2e-3, box_sigma.min()
    assert box_sigma.min() < 0.05  # the faces were reached
