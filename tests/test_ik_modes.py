"""Mode selection (bcijax.ik.modes): Moe et al.'s ordered search, the greedy option, the candidate cap,
the activation hysteresis; against the NumPy reference (bcijax.ik.reference.select_mode /
reference.step), which walks the candidates' subsets with itertools instead of a mode table."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bcijax.ik import kinematics, modes, reference, srmtp
from bcijax.robots import arm_limits, load_model

JACO = load_model("jaco2")  # no obstacles: the set tasks are the joint limits (three limited joints)
LIMITS = arm_limits(JACO)
LO = np.where(LIMITS.limited, LIMITS.lower_rad, 0.0)
HI = np.where(LIMITS.limited, LIMITS.upper_rad, 2 * np.pi)
DT = 0.02


class _Previous:
    """The part of the last step's output that the mode selection reads."""

    def __init__(self, active):
        self.active = jnp.asarray(active)


def _layout(n_set, n_limited):
    return srmtp.TaskLayout(
        n_set,
        slice(0, n_limited),
        slice(n_limited, 2 * n_limited),
        (),
        tuple(f"t{i}" for i in range(n_set)),
    )


# ---------------------------------------------------------------------------------------------------
# synthetic problems: tasks with gradient rows G (n_set, nv), solve(active) = (I - A^+ A) v0, A the
# active rows (a frozen task does not move), command = whole-vector scaling to |v_i| <= vmax


def _problem(rng, n_set, nv, n_limited):
    G = rng.normal(size=(n_set, nv))
    G /= np.linalg.norm(G, axis=1, keepdims=True)
    for j in range(n_limited):  # rows j and n_limited + j: the lower and upper limit of joint j
        G[j] = np.eye(nv)[j]
        G[n_limited + j] = -np.eye(nv)[j]
    sigma = rng.uniform(-0.005, 0.08, n_set)
    v0 = rng.normal(0, 1.5, nv)
    previous = rng.random(n_set) < 0.3
    return G, sigma, v0, previous


def _numpy_solve(G, v0):
    def solve(active):
        A = G[active]
        v = v0 - (np.linalg.pinv(A) @ (A @ v0) if A.shape[0] else 0.0)
        return v[None]

    return solve


def _numpy_command(vmax):
    def command(parts):
        v = parts.sum(axis=0)
        return v / max(1.0, float(np.max(np.abs(v) / vmax)))

    return command


def _jax_select(params, layout, search, k, vmax):
    """select_mode on one arm (batch axes: vmap) over the synthetic problem."""

    def select(G, sigma, v0, previous):
        tasks = srmtp.SetTasks(sigma, G, jnp.full(sigma.shape, 0.05))

        def solve(active):
            A = G * active[:, None]
            v = v0 - jnp.linalg.pinv(A, rtol=1e-9) @ (A @ v0)
            return v[None]

        def command(parts):
            v = parts.sum(axis=0)
            return v / jnp.maximum(1.0, jnp.max(jnp.abs(v) / vmax))

        active, _ = modes.select_mode(
            params, tasks, layout, solve, command, lambda v: G @ v, _Previous(previous), search, k
        )
        return active

    return select


def _jax_select_batch_last(params, layout, search, k, vmax):
    """select_mode with the batch on the trailing axis: G (n_set, nv, B), sigma (n_set, B), v0 (nv, B)."""

    def select(G, sigma, v0, previous):
        tasks = srmtp.SetTasks(sigma, G, jnp.full(sigma.shape, 0.05))
        Gb = jnp.moveaxis(G, -1, 0)  # (B, n_set, nv)

        def solve(active):
            A = Gb * jnp.moveaxis(active, -1, 0)[:, :, None]
            v = v0.T - jnp.einsum(
                "bij,bj->bi", jnp.linalg.pinv(A, rtol=1e-9), jnp.einsum("bij,bj->bi", A, v0.T)
            )
            return v.T[None]

        def command(parts):
            v = parts.sum(axis=0)
            return v / jnp.maximum(1.0, jnp.max(jnp.abs(v) / vmax[:, None], axis=0))

        def rate(v):
            return jnp.einsum("ijb,jb->ib", G, v)

        active, _ = modes.select_mode(
            params, tasks, layout, solve, command, rate, _Previous(previous), search, k
        )
        return active

    return select


def test_mode_order():
    # fewest frozen first, then lexicographic in priority: the itertools.combinations order
    order = [tuple(np.flatnonzero(row)) for row in modes.mode_order(3)]
    assert order == [(), (0,), (1,), (2,), (0, 1), (0, 2), (1, 2), (0, 1, 2)]
    expected = [c for r in range(6) for c in itertools.combinations(range(5), r)]
    assert [tuple(np.flatnonzero(row)) for row in modes.mode_order(5)] == expected


def test_greedy_freezes_a_task_that_moe_leaves_free():
    """Two tasks near their boundary, both violated in the all-free mode; freezing the first (the
    higher priority) moves the second into its set. Moe's first admissible mode is {0}; the greedy
    passes freeze both at once (the old rule, which this fails on)."""
    params = srmtp.ik_params(dtype=jnp.float64)
    G = jnp.eye(2)
    tasks = srmtp.SetTasks(jnp.array([0.01, 0.01]), G, jnp.full(2, 0.05))

    def solve(active):  # task 0 frozen: task 1 moves inward at 0.5; task 1 frozen: task 0 still moves out
        v = jnp.where(active[0], jnp.array([0.0, 0.5]), jnp.where(active[1], jnp.array([-1.0, 0.0]), -1.0))
        return v[None]

    layout = _layout(2, 0)
    ordered, _ = modes.select_mode(params, tasks, layout, solve, lambda p: p.sum(0), lambda v: G @ v)
    greedy, _ = modes.select_mode(
        params, tasks, layout, solve, lambda p: p.sum(0), lambda v: G @ v, search="greedy"
    )
    np.testing.assert_array_equal(ordered, [True, False])
    np.testing.assert_array_equal(greedy, [True, True])

    def np_solve(active):
        return np.asarray(solve(jnp.asarray(active)))

    args = (np.array([0.01, 0.01]), np.eye(2), np.full(2, 0.05), np_solve, lambda p: p.sum(0), DT, 0)
    np.testing.assert_array_equal(reference.select_mode(*args), [True, False])
    np.testing.assert_array_equal(reference.select_mode(*args, search="greedy"), [True, True])


@pytest.mark.parametrize("search, k", [("ordered", 5), ("ordered", 2), ("greedy", 5)])
def test_select_mode_matches_the_reference_on_random_problems(search, k):
    """200 random problems (8 tasks, two joint-limit pairs, 5 joints, random previous modes and
    hysteresis): one arm at a time (vmap) and batch-last give the reference's mode exactly. With k = 2
    most problems have more candidates than the cap (the rest go to the greedy passes)."""
    rng = np.random.default_rng(7)
    n_set, nv, n_lim, B = 8, 5, 2, 200
    vmax = np.full(nv, 1.0)
    problems = [_problem(rng, n_set, nv, n_lim) for _ in range(B)]
    hysteresis = 0.5
    params = srmtp.ik_params(dtype=jnp.float64, activation_hysteresis=hysteresis)
    layout = _layout(n_set, n_lim)
    G, sigma, v0, prev = (np.stack([p[i] for p in problems]) for i in range(4))
    vm = jax.jit(jax.vmap(_jax_select(params, layout, search, k, jnp.asarray(vmax))))
    active_vmap = np.asarray(vm(G, sigma, v0, prev))
    bl = jax.jit(_jax_select_batch_last(params, layout, search, k, jnp.asarray(vmax)))
    active_bl = np.asarray(bl(np.moveaxis(G, 0, -1), sigma.T, v0.T, prev.T)).T
    over_cap = 0
    for b in range(B):
        threshold = np.full(n_set, 0.05)
        expected = reference.select_mode(
            sigma[b],
            G[b],
            threshold,
            _numpy_solve(G[b], v0[b]),
            _numpy_command(vmax),
            DT,
            n_lim,
            prev[b],
            hysteresis,
            search,
            k,
        )
        np.testing.assert_array_equal(active_vmap[b], expected, err_msg=f"problem {b} (vmap)")
        np.testing.assert_array_equal(active_bl[b], expected, err_msg=f"problem {b} (batch-last)")
        cand = (sigma[b] <= threshold) | (prev[b] & (sigma[b] <= (1 + hysteresis) * threshold))
        over_cap += int(cand.sum() > k)
        assert not np.any(expected[:n_lim] & expected[n_lim : 2 * n_lim])
    if k == 2:
        assert over_cap >= 50


# ---------------------------------------------------------------------------------------------------
# the IK: both solvers, both laws, against reference.step (MuJoCo C kinematics, NumPy linear algebra)

# no damping: with two joints frozen the pose level J N of the 7-joint arm is rank-deficient (6 rows,
# 5 free joints), where the fast path's uniform damping and the SVD's per-value damping differ by design
# (bcijax.ik.fast); the comparison here is of the mode selection
PARAMS = srmtp.ik_params(dtype=jnp.float64, k_pos=20.0, damping_max=0.0)


def _models(law, **kw):
    return {s: srmtp.ik_model(JACO, "grasp", law=law, solver=s, **kw) for s in ("svd", "cholesky")}


def _jitted(model):
    return jax.jit(lambda q, pt, Rt, prm, prev: srmtp.step(model, prm, q, pt, Rt, previous=prev))


@pytest.fixture(scope="module")
def steps():
    out = {}
    for law in ("srmtp", "recursive"):
        for search in ("ordered", "greedy"):
            for solver, m in _models(law, mode_search=search).items():
                out[law, search, solver] = (m, _jitted(m))
    return out


def _tool_high(model, q):
    """The tool 0.2 m or more above z = 0 (no table or floor task near, whatever the scene's obstacles)."""
    return float(kinematics.site_pose(model.kin, jnp.asarray(q), model.tool_site)[0][2]) > 0.2


def _near_limits(rng, model, n):
    """``n`` states with two or three limited joints within 0.05 rad of a limit, the tool high, and
    targets 0.3 m away."""
    states = []
    while len(states) < n:
        q = rng.uniform(LO + 0.2, HI - 0.2)
        for j in rng.choice(model.limited, size=rng.integers(2, 4), replace=False):
            near_lower = rng.random() < 0.5
            q[j] = (
                LIMITS.lower_rad[j] + rng.uniform(0, 0.05)
                if near_lower
                else LIMITS.upper_rad[j] - rng.uniform(0, 0.05)
            )
        if not _tool_high(model, q):
            continue
        p, R = kinematics.site_pose(model.kin, jnp.asarray(q), model.tool_site)
        states.append((q, np.asarray(p) + rng.normal(0, 0.3, 3), np.asarray(R)))
    return states


def _previous(step, q, pt, R):
    """A zero last output of the right shapes, with its ``active`` to be set."""
    shapes = jax.eval_shape(step, q, pt, R, PARAMS, None)
    return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)


@pytest.mark.parametrize("law", ["srmtp", "recursive"])
def test_step_selects_moes_mode(steps, law):
    """The issue's reproducer: 100 states with two or three tasks near their boundary. Both solvers
    select the reference's mode (Moe's ordered search) exactly; the greedy rule (the old code) differs
    under the recursive law, often by freezing more tasks. Under SRMTP with only joint-limit
    tasks freezing a joint does not move the others (N = diag(free), the level's step fixed), so the
    two rules agree there; the synthetic tests above cover the other case."""
    rng = np.random.default_rng(12 if law == "srmtp" else 13)
    model = steps[law, "ordered", "svd"][0]
    greedy_model = steps[law, "greedy", "svd"][0]
    differ = more = 0
    for i, (q, pt, R) in enumerate(_near_limits(rng, model, 100)):
        _, expected = reference.step(JACO, model, PARAMS, q, pt, R)
        _, greedy = reference.step(JACO, greedy_model, PARAMS, q, pt, R)
        for solver in ("svd", "cholesky"):
            for search, want in (("ordered", expected), ("greedy", greedy)):
                out = steps[law, search, solver][1](jnp.asarray(q), jnp.asarray(pt), R, PARAMS, None)
                np.testing.assert_array_equal(out.active, want, err_msg=f"{law} {search} {solver} state {i}")
        if not np.array_equal(greedy, expected):
            differ += 1
            more += int(greedy.sum() > expected.sum())
    print(f"{law}: greedy differs from Moe's mode in {differ} of 100 states, freezes more in {more}")
    if law == "recursive":
        assert differ >= 8 and more >= 1  # 12 and 1 with this seed


@pytest.mark.parametrize("law", ["srmtp", "recursive"])
def test_both_rules_give_admissible_modes(steps, law):
    """Checked independently of both implementations: in the selected mode, on the commanded qdot, no
    free joint-limit task near its boundary moves out (G qdot < 0) and none crosses its boundary in one
    step (sigma + G qdot dt < 0); a free limit of a joint whose other limit is active is not judged."""
    rng = np.random.default_rng(14)
    for q, pt, R in _near_limits(rng, steps[law, "ordered", "svd"][0], 40):
        for search in ("ordered", "greedy"):
            model, step = steps[law, search, "svd"]
            out = step(jnp.asarray(q), jnp.asarray(pt), R, PARAMS, None)
            active, qdot, sigma = (np.asarray(x) for x in (out.active, out.qdot, out.sigma))
            n_lim = len(model.limited)
            for j, i in enumerate(model.limited):
                for row, partner, g in ((j, n_lim + j, qdot[i]), (n_lim + j, j, -qdot[i])):
                    if active[row] or active[partner]:
                        continue
                    assert not (sigma[row] <= 0.05 and g < 0), (search, row)
                    assert sigma[row] + g * DT >= 0, (search, row)


def test_hysteresis_keeps_a_task_active_in_its_band(steps):
    """A lower joint limit active in the last step, now between a = 0.05 rad and (1 + h) a = 0.075 rad
    from its margin, with the target pulling the joint down: with h = 0.5 it stays active (frozen),
    with h = 0 it is released (not a candidate), as without a previous step; the reference agrees."""
    model, step = steps["recursive", "ordered", "svd"]
    chol = steps["recursive", "ordered", "cholesky"][1]
    j = 1  # joint 4, the second limited joint
    i = model.limited[j]
    rng = np.random.default_rng(15)
    q = rng.uniform(LO + 0.4, HI - 0.4)
    q[i] = LIMITS.lower_rad[i] + 0.06
    while not _tool_high(model, q):
        q = rng.uniform(LO + 0.4, HI - 0.4)
        q[i] = LIMITS.lower_rad[i] + 0.06
    _, R = kinematics.site_pose(model.kin, jnp.asarray(q), model.tool_site)
    R = np.asarray(R)
    q_lower = q.copy()
    q_lower[i] -= 0.3
    pt = np.asarray(kinematics.site_pose(model.kin, jnp.asarray(q_lower), model.tool_site)[0])
    free = step(jnp.asarray(q), jnp.asarray(pt), R, PARAMS, None)
    assert float(free.qdot[i]) < 0  # the free solution moves the joint towards its lower limit
    assert not bool(free.active[j])
    prev_active = np.zeros(free.active.shape, bool)
    prev_active[j] = True
    previous = _previous(step, jnp.asarray(q), jnp.asarray(pt), R)._replace(active=jnp.asarray(prev_active))
    for h, stays in ((0.5, True), (0.0, False)):
        prm = PARAMS._replace(activation_hysteresis=jnp.float64(h))
        for fn in (step, chol):
            out = fn(jnp.asarray(q), jnp.asarray(pt), R, prm, previous)
            assert bool(out.active[j]) == stays, (h, fn)
            if stays:
                assert abs(float(out.qdot[i])) < 1e-12  # frozen
        _, ref = reference.step(JACO, model, prm, q, pt, R, previous_active=prev_active)
        assert bool(ref[j]) == stays
    # beyond (1 + h) a the task is released even with h = 0.5
    q_far = q.copy()
    q_far[i] = LIMITS.lower_rad[i] + 0.08
    prm = PARAMS._replace(activation_hysteresis=jnp.float64(0.5))
    out = step(jnp.asarray(q_far), jnp.asarray(pt), R, prm, previous)
    assert not bool(out.active[j])


def test_zero_hysteresis_ignores_the_previous_mode(steps):
    """h = 0: the previous mode changes nothing (40 states, random previous modes, both solvers)."""
    rng = np.random.default_rng(16)
    for solver in ("svd", "cholesky"):
        model, step = steps["recursive", "ordered", solver]
        for q, pt, R in _near_limits(rng, model, 20):
            args = (jnp.asarray(q), jnp.asarray(pt), R, PARAMS)
            base = step(*args, None)
            prev = _previous(step, *args[:3])._replace(
                active=jnp.asarray(rng.random(base.active.shape) < 0.5)
            )
            np.testing.assert_array_equal(step(*args, prev).active, base.active)
            # the same mode, so the same command up to rounding: the programs with and without a
            # previous output are compiled apart (bit-equal at XLA's default optimisation; at the test
            # suite's level 0 they differ near the limits, where the solve amplifies rounding: measured
            # 3e-6 rad/s on the 2026-12-21 VM, 2.4e-5 rad/s on an AVX2-only EPYC VM on 2026-12-24, with
            # the same code and pins; the code the CPU runs depends on its instruction set)
            np.testing.assert_allclose(step(*args, prev).qdot, base.qdot, rtol=0, atol=1e-4)


def test_batch_last_fast_path_selects_each_arms_mode(steps):
    """The Cholesky fast path with the batch on the trailing axis: every arm gets the mode it gets alone
    (the ordered search runs until the last arm has found its mode; the others keep theirs)."""
    model, step = steps["recursive", "ordered", "cholesky"]
    rng = np.random.default_rng(17)
    states = _near_limits(rng, model, 24)
    q = np.stack([s[0] for s in states], -1)
    pt = np.stack([s[1] for s in states], -1)
    R = np.stack([s[2] for s in states], -1)
    batch = jax.jit(lambda q, pt, R: srmtp.step(model, PARAMS, q, pt, R))(q, pt, R)
    for b, (qb, ptb, Rb) in enumerate(states):
        one = step(jnp.asarray(qb), jnp.asarray(ptb), Rb, PARAMS, None)
        np.testing.assert_array_equal(batch.active[:, b], one.active, err_msg=f"arm {b}")
        # (undamped, rank-deficient J N: the Gram floor amplifies the layouts' different rounding)
        np.testing.assert_allclose(batch.qdot[:, b], one.qdot, atol=1e-4)


def test_ik_model_validates_mode_search():
    from bcijax.errors import InvalidParameter

    with pytest.raises(InvalidParameter, match="mode_search"):
        srmtp.ik_model(JACO, "grasp", mode_search="first")
