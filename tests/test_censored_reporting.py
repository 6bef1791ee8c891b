"""Censored times reported honestly: the sweep's per-point Kaplan-Meier median and restricted mean
(``runner.tables`` on tiny hand-made raw tables, no trials run), and the CIs of ``jaquier-table2``'s
summary, against scipy.stats.ecdf and closed forms."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from bcijax import documents
from bcijax.studies import jaquier_table2
from bcijax.sweeps import objectives, runner
from bcijax.sweeps import spec as specs

Z = stats.norm.ppf(0.975)
LIMIT_S = 120.0  # the default pick-place trial: 1920 filter steps of 1/16 s


def _plan(objective: str, path: str, values: list[float], trials: int, base=None) -> runner.Plan:
    raw = {"objective": objective, "trials": trials, "design": {"kind": "list"}}
    raw["vary"] = {path: {"values": values}}
    return runner.plan(specs.parse(raw, base=base))


def _scipy(times: np.ndarray, events: np.ndarray, tau: float) -> dict[str, float]:
    """The median (first event time with S <= 0.5), its CI (where the log-log band crosses 0.5) and the
    area under S up to tau, from scipy's Kaplan-Meier estimate."""
    data = stats.CensoredData(uncensored=times[events], right=times[~events])
    sf = stats.ecdf(data).sf
    band = sf.confidence_interval(0.95, method="log-log")
    t = np.unique(times[events])

    def first(curve) -> float:
        hit = t[curve.evaluate(t) <= 0.5 + 1e-12]
        return float(hit[0]) if hit.size else np.inf

    edges = np.concatenate([[0.0], t[t <= tau], [tau]])
    area = float(np.sum(sf.evaluate(edges[:-1]) * np.diff(edges)))
    return {"median": first(sf), "lo": first(band.low), "hi": first(band.high), "rmst": area}


def test_limits_and_declared_metrics():
    """The declared metrics are metrics the trials return; the limits are the documents' caps."""
    pick = documents.defaults("pick-place")
    assert objectives.trial_length_s(pick) == LIMIT_S
    n = 3
    r = SimpleNamespace(
        completed=np.array([True, False, True]),
        time_s=np.array([30.0, 999.0, 60.0]),
        **{k: np.zeros(n, bool) for k in ("failed_grasp", "safety_violated", "object_lost", "arm_contact")},
        **{k: np.zeros(n) for k in ("aborts", "commands", "wrong_commands", "switches")},
        **{k: np.zeros(n) for k in ("user_2d_s", "robot_s", "user_1d_s")},
    )
    metrics = objectives._pick_place_metrics(r, 1 / 16, 1920)
    np.testing.assert_array_equal(metrics["time_capped_s"], [30.0, LIMIT_S, 60.0])
    for name in ("pick-place", "pick-place-mujoco", "pick-place-mjx"):
        for c in objectives.get(name).censored:
            assert {c.time, c.event} <= set(metrics), name
    errp = documents.defaults("errp")
    (c,) = objectives.get("errp-episode").censored
    assert c.limit(errp) == errp.config["max_actions"]
    assert {c.time, c.event} <= set(runner.metric_names("errp-episode", errp))
    assert objectives.get("filter-stats").censored == () and objectives.get("ik-reach").censored == ()


def test_pick_place_points_by_hand():
    """Point 0: completions at 10, 20, 30 s and two time-outs: S = 0.8, 0.6, 0.4, the median 30 s,
    the restricted mean 10 + 8 + 6 + 0.4 * 90 = 60 s (the mean of the capped times). Point 1: one
    completion in five: more than half censored, no median (inf). The existing columns do not change:
    ``time_s`` is still the mean over the completed runs (20 s, biased low)."""
    p = _plan("pick-place", "cascade.direction.chi", [1.0, 2.0], trials=5)
    capped = [10.0, 20.0, 30.0, LIMIT_S, LIMIT_S, 15.0, LIMIT_S, LIMIT_S, LIMIT_S, LIMIT_S]
    completed = np.array([1, 1, 1, 0, 0, 1, 0, 0, 0, 0], np.float64)
    raw = pd.DataFrame(
        {
            "point": np.repeat([0, 1], 5),
            "trial": np.tile(np.arange(5), 2),
            "completed": completed,
            "time_capped_s": capped,
            "time_s": np.where(completed > 0, capped, np.nan),
        }
    )
    _, points = runner.tables(p, raw)
    first, second = points.iloc[0], points.iloc[1]
    assert first["time_s"] == pytest.approx(20.0) and first["completed"] == pytest.approx(0.6)
    assert first["time_s.km_median"] == 30.0
    assert first["time_s.restricted_mean"] == pytest.approx(60.0)
    assert first["time_s.restricted_mean"] == pytest.approx(first["time_capped_s"])
    assert second["time_s.km_median"] == np.inf and second["time_s.km_median.hi"] == np.inf
    assert second["time_s.restricted_mean"] == pytest.approx((15 + 4 * LIMIT_S) / 5)
    stat = [f"time_s.{s}{end}" for s in ("restricted_mean", "km_median") for end in ("", ".lo", ".hi")]
    assert list(points.columns[-6:]) == stat  # after every metric's mean and CI, in this order


def test_pick_place_points_against_scipy():
    """Random completion times censored at the limit, three points of 200 runs (from about 20% to 90%
    timing out): every new column against scipy's Kaplan-Meier, the restricted mean's CI against the
    closed form without censoring before the limit (z * the population std of min(T, limit) / sqrt(n))."""
    trials = 200
    p = _plan("pick-place", "cascade.direction.chi", [1.0, 1.5, 2.0], trials=trials)
    rng = np.random.default_rng(7)
    scale = np.repeat([60.0, 150.0, 1000.0], trials)
    t = rng.exponential(scale).round(2)  # ties, as 1/16 s steps give
    completed = t < LIMIT_S
    capped = np.where(completed, t, LIMIT_S)
    point, trial = np.divmod(np.arange(3 * trials), trials)
    raw = pd.DataFrame({"point": point, "trial": trial, "completed": completed.astype(np.float64)})
    raw["time_capped_s"] = capped
    _, points = runner.tables(p, raw)
    for k, row in points.iterrows():
        x, e = capped[point == k], completed[point == k]
        ref = _scipy(x, e, LIMIT_S)
        assert row["time_s.km_median"] == ref["median"]
        assert row["time_s.km_median.lo"] == ref["lo"] and row["time_s.km_median.hi"] == ref["hi"]
        assert row["time_s.restricted_mean"] == pytest.approx(ref["rmst"], rel=1e-12)
        assert row["time_s.restricted_mean"] == pytest.approx(x.mean(), rel=1e-12)
        half = Z * x.std(ddof=0) / np.sqrt(trials)
        assert row["time_s.restricted_mean.hi"] - row["time_s.restricted_mean"] == pytest.approx(half)
        assert row["time_s.restricted_mean"] - row["time_s.restricted_mean.lo"] == pytest.approx(half)
    assert np.isfinite(points.iloc[0][["time_s.km_median.lo", "time_s.km_median.hi"]]).all()
    assert points["time_s.km_median"].iloc[2] == np.inf  # about 90% time out


def test_errp_points_use_the_documents_cap():
    """errp-episode: n_actions censored at the base document's max_actions where not converged."""
    base = documents.defaults("errp")
    base = base._replace(config={**base.config, "max_actions": 40})
    p = _plan("errp-episode", "inference.tau", [1.0], trials=6, base=base)
    raw = pd.DataFrame(
        {
            "point": np.zeros(6, int),
            "trial": np.arange(6),
            "converged": [1.0, 1.0, 1.0, 1.0, 0.0, 0.0],
            "n_actions": [7.0, 7.0, 12.0, 40.0, 40.0, 40.0],  # one converged at the cap itself
        }
    )
    _, points = runner.tables(p, raw)
    row = points.iloc[0]
    assert row["n_actions"] == pytest.approx(146 / 6)  # the mean, as before
    assert row["n_actions.restricted_mean"] == pytest.approx(146 / 6)  # = the area under S up to 40
    assert row["n_actions.km_median"] == 12.0  # S(7) = 4/6, S(12) = 3/6
    ref = _scipy(raw.n_actions.to_numpy(), raw.converged.to_numpy() > 0, 40.0)
    assert (row["n_actions.km_median.lo"], row["n_actions.km_median.hi"]) == (ref["lo"], ref["hi"])


def _episodes(n_actions, converged, success=None) -> pd.DataFrame:
    converged = np.asarray(converged, bool)
    success = converged if success is None else np.asarray(success, bool)
    return pd.DataFrame({"converged": converged, "success": success, "n_actions": n_actions})


def test_jaquier_summary_cis_by_hand():
    """Eight episodes, two capped at 300: the restricted mean is the mean with the cap counted, its CI
    the closed form; the median 20 (S = 4/8 after the fourth of 5, 10, 10, 20, 30, 40, ...), its CI
    scipy's band crossings; none of it depends on which converged episodes found the true goal."""
    actions = [5, 10, 10, 20, 30, 40, 300, 300]
    table = _episodes(actions, [1, 1, 1, 1, 1, 1, 0, 0], success=[1, 1, 0, 1, 1, 1, 0, 0])
    s = jaquier_table2.summarise(table, max_actions=300)
    x = np.asarray(actions, np.float64)
    half = Z * x.std(ddof=0) / np.sqrt(len(x))
    assert s["actions_restricted_mean"] == pytest.approx(x.mean())
    assert s["actions_restricted_mean_lo"] == pytest.approx(x.mean() - half)
    assert s["actions_restricted_mean_hi"] == pytest.approx(x.mean() + half)
    ref = _scipy(x, table.converged.to_numpy(), 300.0)
    assert s["actions_median"] == 20.0 == ref["median"]
    assert (s["actions_median_lo"], s["actions_median_hi"]) == (ref["lo"], ref["hi"])
    assert s["actions_median_lo"] <= s["actions_median"] <= s["actions_median_hi"]
    assert s["capped"] == 0.25 and s["wrong_goal"] == 0.125


def test_jaquier_median_is_the_plain_median_with_few_capped():
    """Fewer than half capped, an odd count: the Kaplan-Meier median is np.median (the one of before);
    more than half capped: NaN, with an upper bound that is inf (the band never reaches 0.5)."""
    rng = np.random.default_rng(3)
    actions = rng.integers(5, 200, 101)
    actions[:30] = 300
    s = jaquier_table2.summarise(_episodes(actions, actions < 300), max_actions=300)
    assert s["actions_median"] == np.median(actions)
    actions[:60] = 300
    s = jaquier_table2.summarise(_episodes(actions, actions < 300), max_actions=300)
    assert np.isnan(s["actions_median"]) and s["actions_median_hi"] == np.inf
