"""The guarantee between the fast path's two layouts (batch-last arrays and vmap over one arm).

Stated guarantee: one step agrees to rounding (float64: 1e-12 rad/s, same mode) for any state and
last output; a rollout agrees to rounding as long as no run meets a discontinuity of the step (a
mode switch, a change of a clearance pair's nearest feature, the limiting joint of the saturation)
within the accumulated rounding difference; past one, the two layouts may part by any amount
(there is no whole-rollout bound). Checked here on a small batch that starts outside every obstacle.
"""

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.ik import fast, kinematics, srmtp
from bcijax.robots import arm_limits, load_model

MJ = load_model("jaco2_table")
LIMITS = arm_limits(MJ)
LO = np.where(LIMITS.limited, LIMITS.lower_rad, 0.0)
HI = np.where(LIMITS.limited, LIMITS.upper_rad, 2 * np.pi)
MODEL = srmtp.ik_model(MJ, "grasp", solver="cholesky")
PARAMS = srmtp.ik_params(dtype=jnp.float64)
T = 60


def _roll(q0, p, R):
    def body(carry, _):
        q, prev = carry
        out = fast.step(MODEL, PARAMS, q, p, R, previous=prev)  # plain: srmtp.step under vmap is batch-last
        return (q + out.qdot * PARAMS.dt_s, out), (q, out.sigma)

    shapes = jax.eval_shape(lambda: fast.step(MODEL, PARAMS, q0, p, R))
    at_rest = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
    return jax.lax.scan(body, (q0, at_rest), None, length=T)[1]


def test_batch_last_rollout_equals_vmapped_rollout_to_rounding_on_a_short_horizon():
    rng = np.random.default_rng(130)
    sigma0 = jax.jit(jax.vmap(lambda q: srmtp.step(MODEL, PARAMS, q, *_pose(q)).sigma))
    starts = rng.uniform(LO + 0.1, HI - 0.1, (24, 7))
    inside = np.all(np.asarray(sigma0(jnp.asarray(starts))) > 0.0, axis=1)
    q0 = starts[inside][:4]
    assert len(q0) == 4
    q_goal = np.clip(q0 + rng.normal(0, 0.5, q0.shape), LO + 0.1, HI - 0.1)
    p, R = jax.jit(jax.vmap(_pose))(jnp.asarray(q_goal))
    p = np.array(p)
    p[:, 2] = np.maximum(p[:, 2], 0.1)
    q0, p, R = jnp.asarray(q0), jnp.asarray(p), jnp.asarray(R)
    qa, _ = jax.jit(jax.vmap(_roll))(q0, p, R)
    qb, _ = jax.jit(_roll)(q0.T, p.T, jnp.moveaxis(R, 0, -1))
    qb = np.moveaxis(np.asarray(qb), -1, 0)
    np.testing.assert_allclose(np.asarray(qa), qb, atol=1e-9)
    assert np.max(np.abs(np.asarray(qa)[:, -1] - np.asarray(qa)[:, 0])) > 0.05  # the arms did move


def _pose(q):
    return kinematics.site_pose(MODEL.kin, q, MODEL.tool_site)
