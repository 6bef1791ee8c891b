"""``jax.vmap`` of the fast path runs it batch-last (bcijax.ik.native_batch): same outputs as vmapping the
plain fast path over one arm at a time, which shares none of the rule's axis moves, broadcasts or the
compacted mode search (inside a plain vmap the batch shape is (), so the search runs in place).

The batch holds arms in every mode: free, joint limits frozen, clearance tasks frozen after a search
(targets below the table, starts near the table and at a joint-limit band), over several compaction
chunks; and the rule's other branches: per-arm gains, per-arm spheres (vmapped, no batch-last form),
shared joint angles, a nested vmap, a previous output.
"""

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.ik import fast, kinematics, modes, srmtp
from bcijax.ik.tasks import task_layout
from bcijax.robots import arm_limits, load_model

MJ = load_model("jaco2_table")
LIMITS = arm_limits(MJ)
LO = np.where(LIMITS.limited, LIMITS.lower_rad, 0.0)
HI = np.where(LIMITS.limited, LIMITS.upper_rad, 2 * np.pi)
MODEL = srmtp.ik_model(MJ, "grasp", solver="cholesky")
PARAMS = srmtp.ik_params(dtype=jnp.float64, k_pos=20.0)
B = 2 * modes.COMPACT_MIN_BATCH


def _problem(seed=11):
    rng = np.random.default_rng(seed)
    q = rng.uniform(LO, HI, (B, 7))
    q[: B // 4, 3] = LO[3] + rng.uniform(0.0, 0.04, B // 4)  # joint 4 inside its lower activation band
    q_goal = np.clip(q + rng.normal(0, 0.6, q.shape), LO, HI)
    p, R = jax.jit(jax.vmap(lambda qi: kinematics.site_pose(MODEL.kin, qi, MODEL.tool_site)))(
        jnp.asarray(q_goal)
    )
    p = np.asarray(p).copy()
    p[: B // 2, 2] = -0.05  # half the targets below the table top
    return jnp.asarray(q), jnp.asarray(p), jnp.asarray(R)


def _two_steps(step, params, q, p, R):
    first = step(MODEL, params, q, p, R)
    second = step(MODEL, params, q + first.qdot * params.dt_s, p, R, previous=first)
    return first, second


def _assert_same(native, plain):
    for a, b in zip(native, plain, strict=True):
        np.testing.assert_array_equal(np.asarray(a.active), np.asarray(b.active))
        np.testing.assert_allclose(np.asarray(a.qdot), np.asarray(b.qdot), atol=1e-12, rtol=0)
        np.testing.assert_allclose(np.asarray(a.sigma), np.asarray(b.sigma), atol=1e-12, rtol=0)


def test_vmap_runs_batch_last_and_equals_the_plain_fast_path_one_arm_at_a_time():
    q, p, R = _problem()
    k_pos = jnp.asarray(np.random.default_rng(3).uniform(2.0, 40.0, B))  # per-arm gains: (B,) batch-last

    def run(step):
        return jax.jit(jax.vmap(lambda k, *x: _two_steps(step, PARAMS._replace(k_pos=k), *x)))(k_pos, q, p, R)

    native, plain = run(srmtp.step), run(fast.step)
    _assert_same(native, plain)
    layout = task_layout(MODEL)
    active = np.asarray(plain[0].active)
    clearance_frozen = active[:, layout.rows("clearance")].any(axis=1)
    joint_frozen = active[:, layout.joints].any(axis=1)
    free = ~active.any(axis=1)
    capacity = modes.compaction_capacity((B,))
    assert capacity is not None and clearance_frozen.sum() > 2 * capacity  # several compaction chunks
    assert joint_frozen.sum() >= 5 and free.sum() >= 5

    # the rule took the batch-last path: only it has the compaction's sort of the arms to search
    def program(step):
        return str(jax.make_jaxpr(jax.vmap(lambda *x: step(MODEL, PARAMS, *x)))(q, p, R))

    assert " sort[" in program(srmtp.step) and " sort[" not in program(fast.step)


def test_per_arm_spheres_shared_angles_and_nested_vmap_equal_the_plain_fast_path():
    q, p, R = _problem(seed=12)
    n = 16
    q, p, R = q[:n], p[:n], R[:n]
    centers = jnp.asarray(np.random.default_rng(5).uniform(-0.3, 0.3, (n, 1, 3)) + np.array([0.3, 0.0, 0.25]))
    radii = jnp.full((n, 1), 0.06)

    def spheres(step):
        def one(c, r, *x):
            return (step(MODEL, PARAMS._replace(sphere_centers_m=c, sphere_radii_m=r), *x),)

        return jax.jit(jax.vmap(one))(centers, radii, q, p, R)

    _assert_same(spheres(srmtp.step), spheres(fast.step))

    def shared_q(step):
        return jax.jit(jax.vmap(lambda pp, RR: (step(MODEL, PARAMS, q[0], pp, RR),)))(p, R)

    _assert_same(shared_q(srmtp.step), shared_q(fast.step))

    def nested(step):
        inner = jax.vmap(lambda *x: (step(MODEL, PARAMS, *x),))
        return jax.jit(jax.vmap(inner))(q.reshape(4, 4, 7), p.reshape(4, 4, 3), R.reshape(4, 4, 3, 3))

    _assert_same(nested(srmtp.step), nested(fast.step))


def test_one_arm_is_the_plain_fast_path():
    q, p, R = _problem(seed=13)
    a = jax.jit(lambda *x: srmtp.step(MODEL, PARAMS, *x))(q[0], p[0], R[0])
    b = jax.jit(lambda *x: fast.step(MODEL, PARAMS, *x))(q[0], p[0], R[0])
    _assert_same((a,), (b,))
