"""The Cholesky fast path of the IK against NumPy linear algebra and against the SVD reference step."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bcijax.ik import fast, kinematics, srmtp
from bcijax.robots import arm_limits, load_model

JACO = load_model("jaco2_table")
LIMITS = arm_limits(JACO)
LO = np.where(LIMITS.limited, LIMITS.lower_rad, 0.0)
HI = np.where(LIMITS.limited, LIMITS.upper_rad, 2 * np.pi)
PARAMS = srmtp.ik_params(dtype=jnp.float64)


def _spd(rng, m, batch, smallest=None):
    """Random SPD matrices (m, m, batch); with ``smallest``, one eigenvalue set to it (rest >= 0.05)."""
    out, eigs = [], []
    for _ in range(batch):
        U, _ = np.linalg.qr(rng.normal(size=(m, m)))
        w = rng.uniform(0.05, 2.0, m)
        if smallest is not None:
            w[0] = smallest
        out.append(U @ np.diag(w) @ U.T)
        eigs.append(w.min())
    return np.moveaxis(np.array(out), 0, -1), np.array(eigs)


@pytest.mark.parametrize("m", [1, 3, 6, 10])
def test_cholesky_solve_matches_numpy(m):
    rng = np.random.default_rng(60 + m)
    S, _ = _spd(rng, m, 8)
    b = rng.normal(size=(m, 2, 8))
    x = np.asarray(fast.cho_solve(fast.cholesky(jnp.asarray(S)), jnp.asarray(b)))
    for k in range(8):
        np.testing.assert_allclose(S[..., k] @ x[..., k], b[..., k], atol=1e-10)
    L = np.stack(fast.cholesky(jnp.asarray(S)), axis=1)
    np.testing.assert_allclose(L[..., 0], np.linalg.cholesky(S[..., 0]), atol=1e-12)


def test_smallest_eigenvalue_is_an_upper_bound_and_tight_near_singularity():
    rng = np.random.default_rng(61)
    S, true = _spd(rng, 6, 200)
    est = np.asarray(fast.smallest_eigenvalue(jnp.asarray(S), PARAMS))
    assert np.all(est >= true * (1 - 1e-9))  # a Rayleigh quotient never undershoots
    # near a singularity (the only place where the damping acts) the estimate is tight
    S, true = _spd(rng, 6, 200, smallest=1e-4)
    est = np.asarray(fast.smallest_eigenvalue(jnp.asarray(S), PARAMS))
    np.testing.assert_allclose(est, true, rtol=0.05)


def _model(law, levels=("pose",), solver="svd", box=True):
    return srmtp.ik_model(JACO, "grasp", levels=levels, law=law, workspace_box=box, solver=solver)


SCENE = srmtp.ik_params(  # set-based tasks of every kind engage often
    dtype=jnp.float64,
    joint_margin_rad=0.02,
    sphere_centers_m=[[0.3, 0.0, 0.5]],
    sphere_radii_m=[0.15],
    box_min_m=(-0.6, -0.6, 0.0),
    box_max_m=(0.6, 0.6, 1.0),
)


@functools.lru_cache
def _steps(law, levels):
    ref, fst = _model(law, levels), _model(law, levels, "cholesky")
    return (
        ref,
        jax.jit(lambda q, pt, Rt: srmtp.step(ref, SCENE, q, pt, Rt)),
        jax.jit(lambda q, pt, Rt: srmtp.step(fst, SCENE, q, pt, Rt)),
    )


@functools.lru_cache
def _gradients(model):
    return jax.jit(
        lambda q: (
            srmtp.set_tasks(model, SCENE, q).G,
            kinematics.site_jacobian(model.kin, q, model.tool_site)[2],
        )
    )


def _well_conditioned(model, q, active, law, levels, eps):
    """True when every matrix the step (pseudo-)inverts has all singular values >= eps."""
    G, J = _gradients(model)(jnp.asarray(q))
    J = np.asarray(J)
    A = np.asarray(G)[np.asarray(active)]
    rows = {"pose": slice(0, 6), "position": slice(0, 3), "orientation": slice(3, 6)}
    mats = [A] if A.size else []
    N = np.eye(7) - (np.linalg.pinv(A) @ A if A.size else 0)
    stacked = A
    for name in levels:
        Jk = J[rows[name]]
        mats.append(Jk @ N if law == "recursive" else Jk)
        stacked = np.vstack([stacked, Jk]) if stacked.size else Jk
        N = np.eye(7) - np.linalg.pinv(stacked) @ stacked
    return all(np.linalg.svd(M, compute_uv=False).min() >= eps for M in mats)


@pytest.mark.parametrize("law,levels", [("srmtp", ("pose",)), ("recursive", ("position", "orientation"))])
def test_equals_the_svd_reference_wherever_no_singular_value_is_below_eps(law, levels):
    ref, step_ref, step_fast = _steps(law, levels)
    rng = np.random.default_rng(62)
    compared = differing_damped = 0
    for _ in range(60):
        q = rng.uniform(LO, HI)
        p, R, _ = kinematics.site_jacobian(ref.kin, jnp.asarray(q), ref.tool_site)
        p_t = np.asarray(p) + rng.normal(0, 0.2, 3)
        a, b = step_ref(q, p_t, np.asarray(R)), step_fast(q, p_t, np.asarray(R))
        assert np.all(np.isfinite(np.asarray(b.qdot)))
        if not np.array_equal(a.active, b.active):
            continue
        if _well_conditioned(ref, q, a.active, law, levels, float(SCENE.damping_eps)):
            np.testing.assert_allclose(b.qdot, a.qdot, atol=1e-9)
            compared += 1
        else:
            differing_damped += 1
    assert compared >= 15 and differing_damped >= 1  # both regimes were met


def test_batch_axes_last_equal_one_arm_at_a_time():
    model = _model("recursive", solver="cholesky", box=False)
    rng = np.random.default_rng(63)
    q = rng.uniform(LO, HI, (5, 7))
    p, R = jax.jit(jax.vmap(lambda qi: kinematics.site_pose(model.kin, qi, model.tool_site)))(jnp.asarray(q))
    p_t = np.asarray(p) + rng.normal(0, 0.2, (5, 3))
    step = jax.jit(lambda qi, pi, Ri: srmtp.step(model, SCENE, qi, pi, Ri))
    batched = step(jnp.asarray(q.T), jnp.asarray(p_t.T), jnp.moveaxis(R, 0, -1))
    # the plain fast path on one arm, vmapped (srmtp.step under vmap would run batch-last itself)
    one_by_one = jax.vmap(lambda qi, pi, Ri: fast.step(model, SCENE, qi, pi, Ri))(jnp.asarray(q), p_t, R)
    np.testing.assert_allclose(np.asarray(batched.qdot).T, one_by_one.qdot, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(batched.active).T, one_by_one.active)


def test_at_a_singularity_the_step_is_bounded_and_still_reduces_the_error():
    model = _model("srmtp", solver="cholesky")
    free = srmtp.ik_params(dtype=jnp.float64)
    q = np.full(7, np.pi)  # the candle pose: the arm stretched straight up, a singular Jacobian
    q[0] = 0.3
    p, R, J = kinematics.site_jacobian(model.kin, jnp.asarray(q), model.tool_site)
    assert np.linalg.svd(np.asarray(J), compute_uv=False).min() < 1e-6
    p_t = np.asarray(p) + np.array([0.05, -0.03, -0.02])
    out = jax.jit(lambda *a: srmtp.step(model, free, *a))(jnp.asarray(q), jnp.asarray(p_t), R)
    qdot = np.asarray(out.qdot)
    assert np.all(np.isfinite(qdot)) and np.all(np.abs(qdot) <= np.asarray(model.vmax) + 1e-12)
    xdot = np.concatenate([2.0 * (p_t - np.asarray(p)), np.zeros(3)])
    assert (np.asarray(J) @ qdot) @ xdot > 0  # the damped step still moves towards the target
