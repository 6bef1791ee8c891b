"""``bcijax.tuning.calibrate``'s likelihood and prediction intervals, against hand-written closed forms
(math only: the normal log-density, the chi-square density through ``math.lgamma``, the binomial
through ``math.comb``) and against their coverage by simulation; the bootstrap and the profile on a
hand-made history; bad statistics refused by name. (A fit recovering a known decoder from statistics
simulated by a separate loop: tests/test_jaquier_calibrated.py.)"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from bcijax import documents
from bcijax.errors import InvalidParameter
from bcijax.sweeps import spec as specs
from bcijax.tuning import calibrate as cb


def _binomial_nll(k: int, n: int, p: float) -> float:
    return -math.log(math.comb(n, k) * p**k * (1 - p) ** (n - k))


def _normal_nll(x: float, mu: float, var: float) -> float:
    return 0.5 * math.log(2 * math.pi * var) + (x - mu) ** 2 / (2 * var)


def _chi2_log_density(x: float, k: int) -> float:
    return (k / 2 - 1) * math.log(x) - x / 2 - (k / 2) * math.log(2) - math.lgamma(k / 2)


@pytest.mark.parametrize(
    ("k", "n", "events", "N"), [(3, 10, 7.0, 40.0), (0, 4, 0.0, 200.0), (4, 4, 200.0, 200.0)]
)
def test_proportion_nll_is_the_binomial_at_the_smoothed_rate(k, n, events, N):
    """``-log Binomial(k; n, p)`` with ``p = (events + 1/2) / (N + 1)`` (never 0 or 1)."""
    p = (events + 0.5) / (N + 1)
    got = cb.component_nll(cb.Proportion("x", "m", k, n), {"events": events, "N": N})
    assert got == pytest.approx(_binomial_nll(k, n, p), rel=1e-12)


@pytest.mark.parametrize(
    ("mean", "std", "n", "mu", "sigma", "N"),
    [(30.0, 12.0, 5, 28.0, 10.0, 200.0), (47.0, 6.0, 4, 22.4, 11.7, 960.0)],
)
def test_sample_nll_is_normal_mean_plus_chi_square_spread(mean, std, n, mu, sigma, N):
    """The mean: ``Normal(mean; mu, sigma^2 / n + sigma^2 / N)``; the spread: the density of ``std^2``
    when ``(n - 1) std^2 / sigma^2`` is chi-square(n - 1), i.e. the chi-square density at that value
    times its Jacobian ``(n - 1) / sigma^2``."""
    x = (n - 1) * std**2 / sigma**2
    expected = _normal_nll(mean, mu, sigma**2 / n + sigma**2 / N) - (
        _chi2_log_density(x, n - 1) + math.log((n - 1) / sigma**2)
    )
    got = cb.component_nll(cb.Sample("x", "m", mean, std, n), {"mu": mu, "sigma": sigma, "N": N})
    assert got == pytest.approx(expected, rel=1e-12)


def test_sample_nll_without_a_simulated_spread_uses_the_seeds_and_no_values_cost_missing():
    """One seed value: the mean term only. Fewer than MIN_VALUES simulated values (or no finite
    spread): the seed's own std stands in for sigma and the spread term is dropped. No simulated
    value: MISSING."""
    one = cb.Sample("x", "m", 30.0, float("nan"), 1)
    got = cb.component_nll(one, {"mu": 25.0, "sigma": 8.0, "N": 100.0})
    assert got == pytest.approx(_normal_nll(30.0, 25.0, 64.0 + 0.64), rel=1e-12)
    sample = cb.Sample("x", "m", 30.0, 5.0, 4)
    few = cb.MIN_VALUES - 1.0
    got = cb.component_nll(sample, {"mu": 25.0, "sigma": 8.0, "N": few})
    assert got == pytest.approx(_normal_nll(30.0, 25.0, 25.0 / 4 + 25.0 / few), rel=1e-12)
    got = cb.component_nll(sample, {"mu": 25.0, "sigma": np.nan, "N": 50.0})
    assert got == pytest.approx(_normal_nll(30.0, 25.0, 25.0 / 4 + 25.0 / 50), rel=1e-12)
    assert cb.component_nll(sample, {"mu": np.nan, "sigma": np.nan, "N": 0.0}) == cb.MISSING


def test_summary_pools_a_proportions_events_and_masks_a_samples_trials():
    trials = pd.DataFrame({"ok": [1.0, 0.0, 1.0, 1.0], "t": [10.0, 99.0, 20.0, np.nan]})
    assert cb.summary(cb.Proportion("p", "ok", 1, 2), trials) == {"events": 3.0, "N": 4.0}
    s = cb.summary(cb.Sample("s", "t", 0.0, 1.0, 3, where="ok"), trials)
    assert s == {"mu": 15.0, "sigma": pytest.approx(np.std([10.0, 20.0], ddof=1)), "N": 2.0}


def test_prediction_intervals_cover_seed_sized_statistics_by_simulation():
    """A large simulated table (normal values, mu 40, sigma 12; events at p 0.8) and 4,000 seed-sized
    samples drawn from the same laws: the seed's mean (n = 4) and std fall inside their 95% intervals
    95% of the time, and a count of n = 10 inside its interval as often as the binomial says (at least
    95%: the central interval of a discrete law)."""
    rng = np.random.default_rng(0)
    N = 200_000
    table = pd.DataFrame({"t": rng.normal(40.0, 12.0, N), "ok": (rng.random(N) < 0.8).astype(float)})
    n_mean, n_count, reps = 4, 10, 4000
    samples = rng.normal(40.0, 12.0, (reps, n_mean))
    counts = rng.binomial(n_count, 0.8, reps)
    inside = {"mean": 0, "std": 0, "k": 0}
    obs0 = (cb.Sample("s", "t", 40.0, 12.0, n_mean), cb.Proportion("p", "ok", 8, n_count))
    intervals = {i.statistic: i for i in cb.prediction_intervals(obs0, table)}  # the seed's values only enter
    for r in range(reps):
        inside["mean"] += intervals["mean"].lo <= samples[r].mean() <= intervals["mean"].hi
        inside["std"] += intervals["std"].lo <= samples[r].std(ddof=1) <= intervals["std"].hi
        inside["k"] += intervals["k"].lo <= counts[r] <= intervals["k"].hi
    se = np.sqrt(0.95 * 0.05 / reps)
    assert abs(inside["mean"] / reps - 0.95) < 4 * se
    assert abs(inside["std"] / reps - 0.95) < 4 * se
    lo, hi = int(intervals["k"].lo), int(intervals["k"].hi)
    exact = sum(math.comb(n_count, k) * 0.8**k * 0.2 ** (n_count - k) for k in range(lo, hi + 1))
    assert exact >= 0.95 and abs(inside["k"] / reps - exact) < 4 * np.sqrt(exact * (1 - exact) / reps)
    # and the interval is judged on the seed's value as given
    assert [i.inside for i in cb.prediction_intervals((cb.Sample("s", "t", 200.0, 12.0, 4),), table)] == [
        False,
        True,
    ]


def _history(values, nll_means):
    """A hand-made history: one leaf ``x``, a sample component whose mu is ``nll_means``."""
    rows = [
        {"generation": 0, "kind": "candidate", "x": x, "nll": 0.0, "t.mu": mu, "t.sigma": 1.0, "t.N": 1000.0}
        for x, mu in zip(values, nll_means, strict=True)
    ]
    return pd.DataFrame(rows)


def _tpr_spec():
    """A calibration spec with one free leaf, the ErrP decoder's tpr in [0.6, 0.95]."""
    raw = {
        "objective": "errp-episode",
        "trials": 1,
        "vary": {"user.tpr": {"lo": 0.6, "hi": 0.95}},
        "tune": {"method": "calibrate"},
    }
    return specs.parse(raw, "<test>", base=documents.defaults("errp"))


def _calibration(history):
    history = history.rename(columns={"x": "user.tpr"})
    return cb.Calibration(_tpr_spec(), (), np.array([0.7]), 0.0, history, None)


def test_bootstrap_refits_each_replicate_to_its_nearest_evaluated_point():
    xs = np.linspace(0.6, 0.95, 8)
    cal = _calibration(_history(xs, 10.0 * np.arange(8)))
    draws = iter([30.0, 61.0, 4.0])  # replicate means: nearest mu 30 (x[3]), 60 (x[6]), 0 (x[0])

    def draw(rng):
        return (cb.Sample("t", "time", next(draws), 1.0, 10),)

    boot = cb.bootstrap(cal, draw, replicates=3)
    np.testing.assert_allclose(boot["user.tpr"], xs[[3, 6, 0]])


def test_profile_takes_the_least_nll_per_bin():
    xs = np.array([0.61, 0.62, 0.725, 0.775, 0.875, 0.925])
    h = _history(xs, np.zeros(6)).assign(nll=[5.0, 3.0, 0.0, 1.0, 4.0, 9.0])
    c = cb.profile(_calibration(h), bins=7)  # bins of width 0.05 from 0.6
    np.testing.assert_allclose(c.min_nll.to_numpy()[[0, 2, 3, 5, 6]], [3.0, 0.0, 1.0, 4.0, 9.0])
    assert np.isnan(c.min_nll.to_numpy()[[1, 4]]).all()
    np.testing.assert_allclose(c.value, 0.625 + 0.05 * np.arange(7))
    assert c.points.tolist() == [2, 0, 1, 1, 0, 1, 1]
    assert c.within.tolist() == [False, False, True, True, False, False, False]  # within 1.92 of 0


def test_bad_observed_statistics_are_refused_by_name():
    with pytest.raises(InvalidParameter, match="k"):
        cb.check_observed((cb.Proportion("failed", "failed", 11, 10),))
    with pytest.raises(InvalidParameter, match="std"):
        cb.check_observed((cb.Sample("t", "time_s", 80.0, 0.0, 10),))
    with pytest.raises(InvalidParameter, match="unique"):
        cb.check_observed((cb.Proportion("a", "x", 1, 2), cb.Proportion("a", "y", 1, 2)))
    with pytest.raises(InvalidParameter, match="at least one"):
        cb.check_observed(())


def test_bcijax_tune_refuses_a_calibration_spec_by_name(tmp_path):
    from bcijax import paramfile
    from bcijax.tuning.run import run_tune

    with pytest.raises(paramfile.ParamFileError, match=r"calibrate\.fit"):
        run_tune(_tpr_spec(), tmp_path)
    assert not any(tmp_path.iterdir())  # nothing ran
