"""Censored completion times (issue 16, part 4): Kaplan-Meier against SciPy's ``stats.ecdf`` on
censored data, closed forms without censoring, and the coverage of the intervals by simulation."""

import numpy as np
import pytest
from scipy import stats

from bcijax import survival
from bcijax.errors import InvalidParameter

LIMIT = 120.0


def _trials(rng, n, rate=1 / 90.0):
    t = rng.exponential(1 / rate, n)
    return np.minimum(t, LIMIT), t <= LIMIT


def test_curve_and_band_match_scipy():
    rng = np.random.default_rng(0)
    for n in (12, 200):
        t, done = _trials(rng, n)
        t = np.round(t, 0)  # ties, and censorings at event times
        km = survival.kaplan_meier(t, done)
        ref = stats.ecdf(stats.CensoredData.right_censored(t, ~done))
        np.testing.assert_allclose(km.survival, ref.sf.evaluate(km.time), rtol=1e-12)
        band = ref.sf.confidence_interval(0.95, method="log-log")
        lo, hi = survival.survival_band(km)
        inside = (km.survival > 0) & (km.survival < 1)
        np.testing.assert_allclose(lo[inside], band.low.evaluate(km.time)[inside], rtol=1e-9)
        np.testing.assert_allclose(hi[inside], band.high.evaluate(km.time)[inside], rtol=1e-9)


def test_without_censoring_the_statistics_are_the_plain_ones():
    t = np.array([30.0, 50.0, 10.0, 80.0, 20.0, 60.0])
    done = np.ones(6, bool)
    assert survival.median(t, done).value == 30.0  # the lower median: S(30) = 0.5
    np.testing.assert_allclose(survival.restricted_mean(t, done, 200.0).value, t.mean())
    np.testing.assert_allclose(survival.restricted_mean(t, done, 40.0).value, np.minimum(t, 40).mean())


def test_restricted_mean_is_the_area_under_scipys_curve():
    rng = np.random.default_rng(1)
    t, done = _trials(rng, 300)
    ref = stats.ecdf(stats.CensoredData.right_censored(t, ~done))
    grid = np.concatenate([[0.0], np.sort(np.unique(t)), [LIMIT]])
    grid = grid[grid <= LIMIT]
    area = np.sum(np.concatenate([[1.0], ref.sf.evaluate(grid[1:-1])]) * np.diff(grid))
    np.testing.assert_allclose(survival.restricted_mean(t, done, LIMIT).value, area, rtol=1e-12)
    # the survivors' mean is biased low when many runs time out
    assert np.mean(t[done]) < survival.restricted_mean(t, done, LIMIT).value


def test_intervals_cover_the_truth():
    rng = np.random.default_rng(2)
    rate = 1 / 90.0
    true_median = np.log(2) / rate
    true_rmst = (1 - np.exp(-rate * LIMIT)) / rate
    hits = np.zeros(2)
    reps = 300
    for _ in range(reps):
        t, done = _trials(rng, 80, rate)
        m, r = survival.median(t, done), survival.restricted_mean(t, done, LIMIT)
        hits += [m.lo <= true_median <= m.hi, r.lo <= true_rmst <= r.hi]
    coverage = hits / reps
    assert np.all((coverage > 0.90) & (coverage < 0.99)), coverage


def test_undefined_median_and_bad_input():
    t = np.array([10.0, LIMIT, LIMIT, LIMIT])
    m = survival.median(t, np.array([True, False, False, False]))
    assert m.value == np.inf and m.hi == np.inf and m.lo == 10.0
    with pytest.raises(InvalidParameter, match="completed"):
        survival.kaplan_meier(t, [1, 0, 0, 0])
    with pytest.raises(InvalidParameter, match="finite"):
        survival.kaplan_meier([np.nan, 1.0], np.array([True, True]))
    with pytest.raises(InvalidParameter, match="tau"):
        survival.restricted_mean(t, np.ones(4, bool), 0.0)
