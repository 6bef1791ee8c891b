"""Whole-arm clearance as set-based tasks of both solvers, judged by MuJoCo C (mj_geomDistance)."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from bcijax.errors import InvalidParameter
from bcijax.ik import kinematics, srmtp
from bcijax.robots import arm_limits, load_model, model_path
from bcijax.sim import pick_place_setup

TABLE_TOP_TARGET_M = (-0.05, -0.1375, 0.0)  # the table-top target
N_STEPS = 640  # 10 s at the pick-and-place control rate (64 Hz)


def arm_geoms(mj):
    """Geom ids of the arm: every geom in the kinematic tree of the first joint's root body."""

    def root(body):
        while mj.body_parentid[body] != 0:
            body = mj.body_parentid[body]
        return body

    arm_root = root(int(mj.jnt_bodyid[0]))
    return [g for g in range(mj.ngeom) if mj.geom_bodyid[g] != 0 and root(int(mj.geom_bodyid[g])) == arm_root]


def worst_distances(mj, obstacle, qs):
    """{arm geom name: smallest mj_geomDistance to geom ``obstacle`` over the configurations qs}."""
    data = mujoco.MjData(mj)
    obstacle_id = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, obstacle)
    worst = {}
    for q in np.asarray(qs, np.float64):
        data.qpos[: len(q)] = q
        mujoco.mj_kinematics(mj, data)
        for g in arm_geoms(mj):
            name = mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_GEOM, g)
            d = mujoco.mj_geomDistance(mj, data, g, obstacle_id, 1.0, None)
            worst[name] = min(worst.get(name, np.inf), d)
    return worst


@functools.lru_cache
def _rollout(model, n_steps):
    return jax.jit(lambda params, q, p, R: srmtp.rollout(model, params, q, p, R, n_steps))


@pytest.mark.parametrize("solver", ["cholesky", "svd"])
def test_table_top_target_from_the_start_keeps_every_arm_geom_out_of_the_table(solver):
    """The issue's reproducer: the seed's IK (recursive law, 64 Hz) from the start configuration to a
    table-top target in the user 2-D orientation. Before the whole-arm clearance (the tool and link 6
    guarded) link 3 ended 31.6 mm and link 4 23.2 mm inside the table (mj_geomDistance)."""
    mj = load_model("jaco2_table")
    model = dataclasses.replace(pick_place_setup.ik_model(), solver=solver)
    params = pick_place_setup._ik_params()
    q0 = jnp.asarray(pick_place_setup.START_Q_RAD, jnp.float32)
    R = srmtp.quaternion.to_matrix(jnp.asarray(pick_place_setup.gillini.quaternion("user_2d"), jnp.float32))
    q_end, log = _rollout(model, N_STEPS)(params, q0, jnp.asarray(TABLE_TOP_TARGET_M, jnp.float32), R)
    worst = worst_distances(mj, "table", np.concatenate([np.asarray(log.q), np.asarray(q_end)[None]]))
    assert min(worst.values()) > -1e-3, worst


# --- both solvers and the NumPy reference with clearance tasks active ----------------------------------


JACO = load_model("jaco2_table")
LIMITS = arm_limits(JACO)
LO = np.where(LIMITS.limited, LIMITS.lower_rad, 0.0)
HI = np.where(LIMITS.limited, LIMITS.upper_rad, 2 * np.pi)
PARAMS64 = srmtp.ik_params(dtype=jnp.float64)


@functools.lru_cache
def _steps(law, levels):
    out = {}
    for solver in ("svd", "cholesky"):
        m = srmtp.ik_model(JACO, "grasp", levels=levels, law=law, solver=solver)
        out[solver] = jax.jit(lambda q, pt, Rt, m=m: srmtp.step(m, PARAMS64, q, pt, Rt))
    return m, out


def _near_table_states(m, n, seed):
    """n configurations with some arm geom 0-3 cm outside its clearance and none deeper than its radius,
    with targets 0.2 m below the tool (pressing the arm towards the table)."""
    rng = np.random.default_rng(seed)
    tasks = jax.jit(jax.vmap(lambda q: srmtp.set_tasks(m, PARAMS64, q).sigma))
    rows = srmtp.task_layout(m).rows("clearance")
    q = rng.uniform(LO, HI, (400, 7))
    sigma = np.asarray(tasks(jnp.asarray(q)))[:, rows]
    ok = (sigma.min(axis=1) > 0.0) & (sigma.min(axis=1) < 0.03)
    q = q[ok][:n]
    assert len(q) == n
    p, R = jax.jit(jax.vmap(lambda qi: kinematics.site_pose(m.kin, qi, m.tool_site)))(jnp.asarray(q))
    p_t = np.asarray(p) + np.array([0.0, 0.0, -0.2]) + rng.normal(0, 0.05, (n, 3))
    return q, p_t, np.asarray(R)


def _well_conditioned(m, q, active, eps):
    """Every matrix the step (pseudo-)inverts has all its singular values >= eps (NumPy, from MuJoCo's
    Jacobian of the tool and the reference's set-task rows): where the fast path equals the SVD solver."""
    from bcijax.ik import reference_tasks

    data = mujoco.MjData(JACO)
    data.qpos[:] = q
    mujoco.mj_kinematics(JACO, data)
    mujoco.mj_comPos(JACO, data)
    jacp, jacr = np.zeros((3, 7)), np.zeros((3, 7))
    mujoco.mj_jacSite(JACO, data, jacp, jacr, m.tool_site)
    A = reference_tasks.set_tasks(JACO, m, PARAMS64, q)[1][np.asarray(active)]
    J = np.vstack([jacp, jacr])[srmtp.LEVELS[m.levels[0]]]  # one equality level in these tests
    N = np.eye(7) - (np.linalg.pinv(A) @ A if A.size else 0)
    mats = ([A] if A.size else []) + [J @ N if m.law == "recursive" else J]
    return all(np.linalg.svd(M, compute_uv=False).min() >= eps for M in mats)


@pytest.mark.parametrize("law,levels", [("srmtp", ("pose",)), ("recursive", ("position",))])
def test_both_solvers_and_the_reference_tasks_agree_with_clearance_tasks_active(law, levels):
    """The set tasks against the NumPy + MuJoCo C reference (bcijax.ik.reference_tasks: mj_geomDistance and
    finite differences) everywhere; the fast path against the SVD solver wherever no singular value is
    below damping_eps (elsewhere its damping is uniform by design)."""
    from bcijax.ik import reference_tasks

    m, steps = _steps(law, levels)
    rows = srmtp.task_layout(m).rows("clearance")
    n_compared = 0
    set_tasks = jax.jit(lambda q: srmtp.set_tasks(m, PARAMS64, q))
    for q, p_t, R in zip(*_near_table_states(m, 12, seed=3), strict=True):
        args = (jnp.asarray(q), jnp.asarray(p_t), jnp.asarray(R))
        svd, fast = steps["svd"](*args), steps["cholesky"](*args)
        sigma_ref, G_ref, threshold_ref = reference_tasks.set_tasks(JACO, m, PARAMS64, q)
        tasks = set_tasks(jnp.asarray(q))
        np.testing.assert_allclose(tasks.sigma, sigma_ref, atol=1e-9)
        np.testing.assert_allclose(tasks.G, G_ref, atol=1e-7)  # FD Jacobians of mj_geomDistance
        np.testing.assert_allclose(tasks.threshold, threshold_ref, atol=0)
        clearance_active = bool(np.any(np.asarray(svd.active)[rows]))
        if np.array_equal(fast.active, svd.active) and _well_conditioned(
            m, q, svd.active, float(PARAMS64.damping_eps)
        ):
            np.testing.assert_allclose(fast.qdot, svd.qdot, atol=1e-9)
            n_compared += int(clearance_active)
    assert n_compared >= 4  # the fast path was compared with clearance tasks active


# --- a user obstacle ------------------------------------------------------------------------------------


CRATE = {"name": "crate", "pos": [-0.5, -0.15, 0.3], "size": [0.15, 0.02, 0.15]}  # a wall across y


def _mujoco_with_crate():
    """The bare Jaco2's MJCF with the crate added as a world box (MuJoCo's own geometry, for the judge)."""
    spec = mujoco.MjSpec.from_file(str(model_path("jaco2")))
    spec.worldbody.add_geom(
        name="crate", type=mujoco.mjtGeom.mjGEOM_BOX, pos=CRATE["pos"], size=CRATE["size"]
    )
    return spec.compile()


@pytest.mark.parametrize("solver", ["svd", "cholesky"])
def test_a_user_box_obstacle_is_avoided(solver):
    mj = load_model("jaco2")  # no table: the crate is the only obstacle
    params = srmtp.ik_params(k_pos=4.0)
    guarded = srmtp.ik_model(mj, "grasp", levels=("position",), obstacles={"boxes": [CRATE]}, solver=solver)
    names = srmtp.task_layout(guarded).names[6:]
    geoms = guarded.pairs.geom_names
    assert names == tuple(f"{g}|crate" for g in geoms) + tuple(f"{g}@far|crate" for g in geoms)
    free = srmtp.ik_model(mj, "grasp", levels=("position",), solver=solver)
    # from the start pose (tool at (-0.55, 0.1, 0.3)) sideways through the wall to y = -0.4
    q0 = jnp.asarray(pick_place_setup.START_Q_RAD, jnp.float32)
    _, R0 = kinematics.site_pose(free.kin, q0, free.tool_site)
    target = jnp.asarray([-0.55, -0.4, 0.3], jnp.float32)
    judge = _mujoco_with_crate()
    worst = {}
    for name, m in (("guarded", guarded), ("free", free)):
        _, log = _rollout(m, 300)(params, q0, target, R0)
        worst[name] = min(worst_distances(judge, "crate", np.asarray(log.q)).values())
    assert worst["free"] < -0.01  # without the obstacle the arm goes through the crate
    # with it the arm stops outside the clearance, within the activation band (0.02 + 0.03 m)
    assert -1e-3 < worst["guarded"] < 0.05, worst


# --- the static description ---------------------------------------------------------------------------


def test_pairs_layout_exclusions_and_jit_cache():
    m = srmtp.ik_model(JACO, "grasp")
    layout = srmtp.task_layout(m, n_spheres=2)
    geoms = ("link2", "link3", "link4", "link5", "link6", "hand")
    assert layout.names[layout.rows("clearance")] == tuple(
        f"{g}|{o}" for o in ("table", "bottle") for g in geoms
    )
    assert layout.names[layout.rows("spheres")] == tuple(f"{g}|sphere{k}" for k in range(2) for g in geoms)
    assert layout.rows("box") == slice(layout.n_set, layout.n_set)
    assert layout.names[layout.rows("far_ends")] == tuple(f"{g}@far|table" for g in geoms)  # a face
    table = [layout.index(f"{g}|table") for g in geoms] + [layout.index(f"{g}@far|table") for g in geoms]
    assert list(layout.obstacle_rows("table")) == table
    held = srmtp.ik_model(JACO, "grasp", exclude=("bottle", ("hand", "table")))
    kept = geoms[:-1]
    assert srmtp.task_layout(held).names[6:] == tuple(f"{g}|table" for g in kept) + tuple(
        f"{g}@far|table" for g in kept
    )
    assert srmtp.task_layout(srmtp.ik_model(JACO, "grasp", clearance=False)).n_set == 6
    assert srmtp.task_layout(srmtp.ik_model(load_model("jaco2"), "grasp")).n_set == 6
    # equal content, equal model: one jit cache entry for both
    again = srmtp.ik_model(JACO, "grasp")
    assert again == m and hash(again) == hash(m) and again.static_pairs is not m.static_pairs
    assert held != m
    traces = []

    @functools.partial(jax.jit, static_argnums=0)
    def f(model, q):
        traces.append(1)
        return srmtp.set_tasks(model, srmtp.ik_params(), q).sigma

    f(m, jnp.zeros(7))
    f(again, jnp.zeros(7))
    assert len(traces) == 1


@pytest.mark.parametrize(
    "obstacles,match",
    [
        ({"boxes": [{"name": "b", "pos": [0, 0, 0]}]}, "size"),
        ({"boxes": [{"name": "b", "pos": [0, 0, 0], "size": [0.1, -0.1, 0.1]}]}, "size"),
        ({"boxes": [{"name": "b", "pos": [0, 0], "size": [0.1, 0.1, 0.1]}]}, "pos"),
        ({"boxes": [{"name": "b", "pos": [0, 0, 0], "size": [0.1] * 3, "quat": [1, 0, 0, 1]}]}, "quat"),
        ({"boxes": [{"name": "b", "pos": [0, 0, 0], "size": [0.1] * 3, "color": "red"}]}, "color"),
        ({"spheres": [{"name": "s", "pos": [0, 0, 0], "radius": 0.0}]}, "radius"),
        ({"planes": [{"name": "p", "point": [0, 0, 0], "normal": [0, 0, 0]}]}, "normal"),
        ({"cones": []}, "cones"),
        ({"spheres": {"name": "s"}}, "spheres"),
        ({"spheres": [{"name": "table", "pos": [0, 0, 0], "radius": 0.1}]}, "unique"),
    ],
)
def test_bad_obstacles_are_refused_by_name(obstacles, match):
    with pytest.raises((InvalidParameter, Exception), match=match) as info:
        srmtp.ik_model(JACO, "grasp", obstacles=obstacles)
    assert "bcijax" in type(info.value).__module__


def test_bad_exclusions_and_removed_parameters_are_refused():
    with pytest.raises(InvalidParameter, match="exclude"):
        srmtp.ik_model(JACO, "grasp", exclude=("botle",))
    with pytest.raises(InvalidParameter, match="exclude"):
        srmtp.ik_model(JACO, "grasp", exclude=(("elbow", "table"),))
    with pytest.raises(InvalidParameter, match="clearance_m"):
        srmtp.ik_params(clearance_m=-0.01)
    with pytest.raises(TypeError):
        srmtp.ik_params(table_z_m=0.0)  # the plane parameters are gone: the table is the scene's geom
