"""Gradient-based tuning of the cascade: the relaxed objective's gradients against central finite
differences, its T -> 0 limit against the real cascade and command_metrics, and a short tuning run
that improves the exact objective on fresh trials (float64, x64 from conftest)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bcijax import documents
from bcijax.errors import InvalidParameter
from bcijax.filters import cascade_filter, run
from bcijax.protocols import intentions_from_segments
from bcijax.tuning import gradient as g

#: Short protocol: 3 s rest, LEFT 2 s, BACKWARD 2 s (112 steps at 16 Hz).
SHORT = ((-1, 3.0), (0, 2.0), (3, 2.0))
#: Tuning protocol: 4 s rest, then LEFT, FORWARD, RIGHT, BACKWARD 3 s each (256 steps).
TUNE = ((-1, 4.0), (0, 3.0), (2, 3.0), (1, 3.0), (3, 3.0))
#: One leaf of filter 1 and filter 2 each with its command threshold, plus dynamics leaves.
FD_LEAVES = (
    "direction.command_threshold",
    "direction.omega",
    "direction.chi",
    "sense.command_threshold",
    "sense.psi",
    "sense.phi",
)
FD_EPS = 1e-6
FD_RTOL = 1e-5  # observed <= 4e-7 (the O(eps^2) truncation); a dropped term is off by > 0.2


@pytest.fixture(scope="module")
def doc():
    return documents.defaults("filters", dtype="float64")


@pytest.fixture(scope="module")
def trials(doc):
    return g.make_trials(doc.params.user, intentions_from_segments(SHORT), g.trial_keys(0, 8))


def _objective(cascade, trials, leaves):
    def f(x, temperature, false_weight):
        return g.relaxed_objective(g.with_values(cascade, leaves, x), trials, temperature, false_weight)

    return f


def _one_hot(commands):
    return jnp.asarray(np.eye(5)[np.asarray(commands)][..., :4])


def test_step_weights_reproduce_command_metrics(doc, trials):
    _, hard = jax.vmap(lambda p: run(cascade_filter, doc.params.cascade, p))(trials.probs)
    from_weights = g.terms_from_commands(_one_hot(hard.command), trials)
    exact = g.exact_terms(doc.params.cascade, trials)
    # command_metrics divides int32 counts (float32), hence 1e-6 on the accuracy
    np.testing.assert_allclose(from_weights.accuracy, exact.accuracy, atol=1e-6)
    np.testing.assert_allclose(from_weights.rest_false_per_min, exact.rest_false_per_min, rtol=1e-12)
    assert np.isclose(float(jnp.sum(trials.accuracy_weight)), 1.0)
    assert float(jnp.max(exact.rest_false_per_min)) > 0  # the rest term is exercised


@pytest.mark.parametrize("temperature", [0.05, 0.01])
def test_relaxed_gradient_matches_central_differences(doc, trials, temperature):
    f = _objective(doc.params.cascade, trials, FD_LEAVES)
    x0 = jnp.asarray([float(g.get_leaf(doc.params.cascade, p)) for p in FD_LEAVES])
    grad = np.asarray(jax.grad(f)(x0, temperature, g.FALSE_WEIGHT))
    fd = np.array(
        [
            (
                f(x0.at[i].add(FD_EPS), temperature, g.FALSE_WEIGHT)
                - f(x0.at[i].add(-FD_EPS), temperature, g.FALSE_WEIGHT)
            )
            / (2 * FD_EPS)
            for i in range(len(FD_LEAVES))
        ]
    )
    assert np.all(np.abs(fd) > 1e-3), fd  # every leaf matters, so the relative error is meaningful
    rel = np.abs(grad - fd) / np.abs(fd)
    assert np.all(rel < FD_RTOL), dict(zip(FD_LEAVES, rel, strict=True))
    # the bound can fail: the gradient without the false-command term is far from the full FD
    dropped = np.asarray(jax.grad(f)(x0, temperature, 0.0))
    assert np.all(np.abs(dropped - fd) / np.abs(fd) > 100 * FD_RTOL)


@pytest.mark.parametrize(
    "reset_on_command, reset_sense_on_switch", [(False, True), (True, True), (True, False)]
)
def test_small_temperature_limit_is_the_real_cascade(doc, trials, reset_on_command, reset_sense_on_switch):
    c = doc.params.cascade
    c = c._replace(
        direction=c.direction._replace(reset_on_command=jnp.asarray(reset_on_command)),
        sense=c.sense._replace(reset_on_command=jnp.asarray(reset_on_command)),
        reset_sense_on_switch=jnp.asarray(reset_sense_on_switch),
    )
    _, hard = jax.vmap(lambda p: run(cascade_filter, c, p))(trials.probs)
    soft = jax.vmap(lambda p: g.soft_run(c, p, 1e-9))(trials.probs)
    # sigmoids saturate to exactly 0 / 1: the soft cascade is the hard one, trajectories included
    np.testing.assert_array_equal(soft.command, _one_hot(hard.command))
    np.testing.assert_allclose(soft.d1, hard.y_direction - 0.5, atol=1e-15)
    np.testing.assert_allclose(soft.d2, hard.y_sense - 0.5, atol=1e-15)
    exact = g.exact_terms(c, trials)
    limit = g.relaxed_terms(c, trials, 1e-9)
    np.testing.assert_allclose(limit.accuracy, exact.accuracy, atol=1e-6)
    np.testing.assert_allclose(limit.rest_false_per_min, exact.rest_false_per_min, rtol=1e-12)
    assert abs(float(g.relaxed_objective(c, trials, 1e-9)) - float(g.exact_objective(c, trials))) < 1e-6
    # and the relaxation is not trivial: at T = 0.05 the objective is clearly different
    assert abs(float(g.relaxed_objective(c, trials, 0.05)) - float(g.exact_objective(c, trials))) > 1e-3


def test_unconstrained_map_and_leaf_paths(doc):
    lo, hi = jnp.asarray([0.02, 0.5]), jnp.asarray([0.49, 4.0])
    v = jnp.asarray([0.3, 2.0])
    np.testing.assert_allclose(g.from_unconstrained(g.to_unconstrained(v, lo, hi), lo, hi), v, rtol=1e-14)
    c = g.set_leaf(doc.params.cascade, "sense.psi", jnp.asarray(0.25))
    assert float(g.get_leaf(c, "sense.psi")) == 0.25
    assert float(g.get_leaf(c, "direction.psi")) == float(doc.params.cascade.direction.psi)
    t = g.temperatures(0.05, 0.005, 4)
    np.testing.assert_allclose(t[[0, -1]], [0.05, 0.005])
    np.testing.assert_allclose(t[1:] / t[:-1], (0.1) ** 0.25)
    with pytest.raises(InvalidParameter, match="real leaf of the cascade"):
        g.tune_gradient(doc, ["user.accuracy"], {}, steps=1, trials=2, seed=0, learning_rate=0.1)
    with pytest.raises(InvalidParameter, match="inside the bounds"):
        bounds = {"cascade.sense.psi": (0.2, 0.4)}
        g.tune_gradient(doc, ["cascade.sense.psi"], bounds, steps=1, trials=2, seed=0, learning_rate=0.1)
    with pytest.raises(InvalidParameter, match="need both"):
        g.step_weights(np.zeros(8, np.int32), 0.0625)


def test_tuning_a_low_threshold_improves_the_exact_objective_on_fresh_trials(doc):
    mapping = documents.to_mapping(doc)
    for f in ("direction", "sense"):  # too low: many false commands in rest
        documents.replace_leaf(mapping, f"cascade.{f}.command_threshold", 0.05)
    bad = documents.from_mapping(mapping)
    paths = [
        "cascade.direction.command_threshold",
        "cascade.sense.command_threshold",
        "cascade.direction.chi",
        "cascade.sense.phi",
    ]
    bounds = {paths[0]: (0.02, 0.49), paths[1]: (0.02, 0.49), paths[2]: (0.5, 4.0), paths[3]: (0.05, 0.95)}
    steps = 30
    r = g.tune_gradient(
        bad,
        paths,
        bounds,
        steps=steps,
        trials=16,
        seed=0,
        learning_rate=0.2,
        temperature=(0.05, 0.005),
        intentions=intentions_from_segments(TUNE),
        exact_every=5,
        heldout_trials=32,
    )
    h = r.history
    assert list(h.columns) == ["step", "temperature", "relaxed", *paths, "exact"]
    assert len(h) == steps + 1 and list(h.step) == list(range(steps + 1))
    np.testing.assert_allclose(h.temperature.iloc[[0, -1]], [0.05, 0.005])
    assert h.exact.notna().sum() == steps // 5 + 1
    assert r.best_step == h.exact.idxmin()
    for p in paths:  # best is the history's row, within bounds
        assert float(g.get_leaf(r.best.params, p)) == pytest.approx(h[p].iloc[r.best_step], rel=1e-12)
        assert bounds[p][0] < float(g.get_leaf(r.best.params, p)) < bounds[p][1]
    # the exact objective of best on the training trials is the history's
    train = g.make_trials(bad.params.user, intentions_from_segments(TUNE), g.trial_keys(0, 16))
    assert float(g.exact_objective(r.best.params.cascade, train)) == pytest.approx(h.exact.min(), abs=1e-12)
    # the improvement is unambiguous on fresh trials
    assert r.tuned_heldout.n == r.start_heldout.n == 32
    assert r.tuned_heldout.hi < r.start_heldout.lo, (r.start_heldout, r.tuned_heldout)
    assert r.improvement_heldout.lo > 0
    # the exported document validates and round-trips
    back = documents.loads(documents.dumps(r.best), kind="filters")
    assert documents.equal(back, r.best)
