"""The compacted mode search of batch-last batches (bcijax.ik.modes.compacted, used by priority.finish).

A batch-last step of at least COMPACT_MIN_BATCH arms solves the all-free mode for every arm and runs
the mode search only on the arms that need it, gathered into chunks. Reference: the same step on one
arm at a time (vmap: inside, the batch shape is (), so the search runs in place), which shares no
gathering or scattering with the compacted path.
"""

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.ik import fast, kinematics, modes, priority, saturation, srmtp
from bcijax.robots import arm_limits, load_model

MJ = load_model("jaco2_table")
LIMITS = arm_limits(MJ)
LO = np.where(LIMITS.limited, LIMITS.lower_rad, 0.0)
HI = np.where(LIMITS.limited, LIMITS.upper_rad, 2 * np.pi)
MODEL = srmtp.ik_model(MJ, "grasp", solver="cholesky")
B = modes.COMPACT_MIN_BATCH  # the smallest compacted batch: chunks of B // COMPACT_FRACTION arms


def _problem(dtype, seed=7):
    """B random in-limit starts (some inside the table, some near joint limits) and nearby targets."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(LO, HI, (B, 7))
    q[: B // 4, 3] = LO[3] + rng.uniform(0.0, 0.04, B // 4)  # joint 4 at its lower limit band
    q_goal = np.clip(q + rng.normal(0, 0.6, q.shape), LO, HI)
    p, R = jax.jit(jax.vmap(lambda qi: kinematics.site_pose(MODEL.kin, qi, MODEL.tool_site)))(
        jnp.asarray(q_goal)
    )
    p = np.asarray(p).copy()
    p[: B // 2, 2] = -0.05  # half the targets below the table top
    return jnp.asarray(q, dtype), jnp.asarray(p, dtype), jnp.asarray(R, dtype)


def _need(params, q, p, R):
    """The arms whose all-free mode violates a task (those the compacted search gathers)."""
    o = priority.opening(MODEL, params, q, p, R)
    steps = [fast._tmv(Jk, fast.damped_solve(fast._gram(Jk), xk, params)) for Jk, xk in o.levels]
    free = fast._solve(MODEL, params, None, o.tasks, o.levels, steps)
    return modes.needs_search(
        params,
        o.tasks,
        modes.candidates(params, o.tasks),
        lambda parts: saturation.command(MODEL, params, parts, None, o.q),
        lambda v: fast._mv(o.tasks.G, v),
        free,
    )


def test_compacted_batch_step_equals_one_arm_at_a_time_over_several_chunks():
    """Per-arm gains (k_pos of shape (B,)) are gathered with the arms; scalar parameters are shared."""
    params = srmtp.ik_params(dtype=jnp.float64, k_pos=20.0)
    k_pos = jnp.asarray(np.random.default_rng(3).uniform(2.0, 40.0, B))
    per_arm = params._replace(k_pos=k_pos)
    q, p, R = _problem(jnp.float64)
    need = np.asarray(jax.jit(lambda *a: _need(per_arm, *a))(q.T, p.T, jnp.moveaxis(R, 0, -1)))
    capacity = modes.compaction_capacity((B,))
    assert capacity is not None and need.sum() > 2 * capacity  # at least three chunks
    assert not need.all()  # and arms that keep their all-free mode

    def two_steps(k, q, p, R):  # the second step has a previous output (hysteresis, saturation)
        prm = params._replace(k_pos=k)  # the plain fast path (srmtp.step under vmap runs batch-last)
        first = fast.step(MODEL, prm, q, p, R)
        second = fast.step(MODEL, prm, q + first.qdot * prm.dt_s, p, R, previous=first)
        return first, second

    batch = jax.jit(two_steps)(k_pos, q.T, p.T, jnp.moveaxis(R, 0, -1))
    one = jax.jit(jax.vmap(two_steps))(k_pos, q, p, R)
    for b_out, o_out in zip(batch, one, strict=True):
        np.testing.assert_array_equal(np.asarray(b_out.active).T, np.asarray(o_out.active))
        np.testing.assert_allclose(np.asarray(b_out.qdot).T, np.asarray(o_out.qdot), atol=1e-12, rtol=0)
    frozen = np.asarray(one[0].active).sum(axis=1)
    assert np.all(frozen[~need] == 0) and np.any(frozen[need] > 0)  # the searched arms do freeze tasks


def test_compaction_is_only_for_one_trailing_batch_axis_of_enough_arms():
    assert modes.compaction_capacity(()) is None
    assert modes.compaction_capacity((B - 1,)) is None
    assert modes.compaction_capacity((8, B)) is None
    assert modes.compaction_capacity((4096,)) == 4096 // modes.COMPACT_FRACTION
    assert modes.compaction_capacity((B,)) == max(modes.COMPACT_MIN_CHUNK, B // modes.COMPACT_FRACTION)
