"""The fast path where an active set-based task shares a direction with the pose task (rank-deficient J N).

The hand's clearance task against the table (``n^T J_p(p*)``, ``p*`` on the hand, the tool's body) lies in
the row space of the 6-D pose Jacobian: with it active, ``J N`` has an exact zero singular value. The
starts below (the hand 0.2-2 cm above its 2 cm clearance, the only task near its set, target below the
table) were found by rejection sampling. Before the fast path's fix (with the tool's own table task, the
z row of ``J_p``, in the same regime) the recursive law's fast path moved that task at -0.40 to -0.50 m/s
with ``damping_max = 0`` (float64) and -0.06 to -0.12 m/s with ``damping_max = 1e-3`` (float32), where
the SVD reference and the NumPy reference keep it at 0. The tolerances: the task's rate below 1e-9 m/s
(float64, pose), 1e-6 m/s (float64, position then orientation: 4e-7 measured in the second case) and
2e-5 m/s (float32); the joint velocities within 5e-5 rad/s of the SVD reference in float64 with the pose
as one level (the Gram floor against the SVD's dropped singular value), 5e-3 rad/s with position then
orientation (2.2e-3 in the second case: the orientation level's J N has an exact zero singular value,
3e-16 by SVD; the fast path's projector, exact up to its floor, leaves it at about rank_tol^2 /
s_min(J_p N)^2 = 4e-9 with s_min = 0.015, and the floored Gram solve amplifies it), and 1e-2
rad/s in float32 at damping_max = 1e-3 (uniform against per-singular-value damping, the documented
difference of the fast path).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bcijax.ik import reference, srmtp
from bcijax.robots import load_model

JACO = load_model("jaco2_table")
CASES = [  # (q rad, p_target m): the hand 0.2-2 cm above its 2 cm table clearance, the target below
    (
        [
            3.60596741172782,
            4.405098239930768,
            0.28913937147874014,
            1.3973126679937533,
            1.9771078872770107,
            1.3178787204833298,
            0.7409922271694506,
        ],
        [-0.3499033953647208, -0.30811929496210766, -0.2144117940849177],
    ),
    (
        [
            1.3441418347780747,
            4.319763188522354,
            0.7998655060573342,
            0.9469278860152204,
            4.80377495909972,
            4.988463256499096,
            6.194605894584165,
        ],
        [-0.01841245891198423, 0.3105222135637517, -0.2185423561139338],
    ),
    (
        [
            4.293510493430235,
            4.978706438772509,
            0.6110861030860194,
            3.186252772725397,
            0.8066304404757351,
            4.146670255187141,
            3.2541122344356084,
        ],
        [-0.5389104891172001, -0.821600196879234, -0.27528709265248574],
    ),
]


@functools.lru_cache
def _steps(dtype, damping_max, levels):
    params = srmtp.ik_params(dtype=dtype, damping_max=damping_max)
    out = {}
    for solver in ("svd", "cholesky"):
        m = srmtp.ik_model(JACO, "grasp", levels=levels, law="recursive", solver=solver)
        out[solver] = jax.jit(lambda q, pt, Rt, m=m: srmtp.step(m, params, q, pt, Rt))
    return m, params, out


@pytest.mark.parametrize(
    "dtype,damping_max,levels,tol_rate,tol_qdot",
    [
        (jnp.float64, 0.0, ("pose",), 1e-9, 5e-5),
        (jnp.float64, 0.0, ("position", "orientation"), 1e-6, 5e-3),
        (jnp.float32, 1e-3, ("pose",), 2e-5, 1e-2),
    ],
)
def test_active_hand_table_task_is_kept_at_zero_damping(dtype, damping_max, levels, tol_rate, tol_qdot):
    m, params, steps = _steps(dtype, damping_max, levels)
    layout = srmtp.task_layout(m)
    rows = [layout.index("hand|table"), layout.index("hand@far|table")]  # the pair, or its far end
    rotation = jax.jit(lambda q: srmtp.kinematics.site_pose(m.kin, q, m.tool_site)[1])
    set_tasks = jax.jit(lambda q: srmtp.set_tasks(m, params, q))
    for q, p_t in CASES:
        q, p_t = np.asarray(q), np.asarray(p_t)
        R = np.asarray(rotation(jnp.asarray(q)))
        args = (jnp.asarray(q, dtype), jnp.asarray(p_t, dtype), jnp.asarray(R, dtype))
        svd, fast = steps["svd"](*args), steps["cholesky"](*args)
        tasks = set_tasks(args[0])
        held = [r for r in rows if bool(svd.active[r]) and bool(fast.active[r])]
        assert held  # the hand's table task (or its far end, where it duplicates the pair: a witness end)
        for row in held:
            assert 0.0 < float(tasks.sigma[row])  # inside its set: it must not move
            g = np.asarray(tasks.G[row], np.float64)
            assert abs(g @ np.asarray(svd.qdot, np.float64)) < tol_rate
            assert abs(g @ np.asarray(fast.qdot, np.float64)) < tol_rate
        np.testing.assert_allclose(fast.qdot, svd.qdot, atol=tol_qdot)
        if dtype == jnp.float64:  # and against the independent NumPy + MuJoCo C step
            qdot_ref, active_ref = reference.step(JACO, m, params, q, p_t, R)
            np.testing.assert_array_equal(fast.active, active_ref)
            np.testing.assert_allclose(fast.qdot, qdot_ref, atol=tol_qdot)
