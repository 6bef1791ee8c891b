"""Seed 000's Table I rows and a point's pick-and-place runs as statistics, for
``gillini-table1-calibrated``: the calibration's components of a row, bootstrap draws of the seed's runs,
and the summary rows and time budget of the seed and of every predicted point."""

from __future__ import annotations

import numpy as np
import pandas as pd

from bcijax.papers import gillini
from bcijax.sim import pick_place_trial
from bcijax.stats import mean_ci, proportion_ci
from bcijax.studies.gillini_table1 import censored_times, seed_row
from bcijax.tuning import calibrate as cb


def observed(runs) -> cb.Observed:
    """A Table I row as calibration components: the failed runs (of all), and the mean and spread of the
    times of the runs that did not fail (``None`` marks a failed run)."""
    done = np.array([r for r in runs if r is not None], np.float64)
    return (
        cb.Proportion("failed", "failed", len(runs) - len(done), len(runs)),
        cb.Sample("time", "time_s", float(done.mean()), float(done.std(ddof=1)), len(done), where="~failed"),
    )


def resampled(runs) -> callable:
    """A bootstrap draw of the seed's runs: ``draw(rng) -> Observed`` of ``len(runs)`` runs resampled
    with replacement (a replicate with fewer than two completed runs is drawn again)."""
    runs = list(runs)

    def draw(rng):
        while True:
            sample = [runs[i] for i in rng.integers(0, len(runs), len(runs))]
            if sum(r is not None for r in sample) >= 2:
                return observed(sample)

    return draw


def summary_row(trials: pd.DataFrame, limit_s: float) -> dict:
    """Times of the successful runs, censored statistics (censored at the trial length ``limit_s``),
    failures (Wilson 95% CI) of one point."""
    ok = ~trials.failed.to_numpy(bool)
    times = trials.time_s.to_numpy()[ok]
    t = mean_ci(times)
    failed = proportion_ci(int((~ok).sum()), len(ok))
    capped = trials.time_capped_s.to_numpy()
    return {
        "runs": len(ok),
        "time_mean_s": t.mean,
        "time_mean_lo_s": t.lo,
        "time_mean_hi_s": t.hi,
        "time_std_s": t.std,
        **censored_times(capped, ok, limit_s),
        "failure_rate": failed.p,
        "failure_lo": failed.lo,
        "failure_hi": failed.hi,
        "aborts_per_run": float(trials.aborts.mean()),
    }


def seed_summary(filter: str) -> dict:
    """Table I's row with its sample-size uncertainty: a t interval of the mean time over the completed
    runs, the Wilson interval of the failures, the censored statistics."""
    from scipy import stats as sps

    runs = gillini.TABLE1_TIMES_S[filter]
    done = np.array([r for r in runs if r is not None], np.float64)
    half = sps.t.ppf(0.975, len(done) - 1) * done.std(ddof=1) / np.sqrt(len(done))
    failed = proportion_ci(len(runs) - len(done), len(runs))
    row = seed_row(filter)
    return {
        "runs": len(runs),
        "time_mean_s": float(done.mean()),
        "time_mean_lo_s": float(done.mean() - half),
        "time_mean_hi_s": float(done.mean() + half),
        "time_std_s": float(done.std(ddof=1)),
        **{k: v for k, v in row.items() if k.startswith(("time_km", "time_restricted"))},
        "failure_rate": failed.p,
        "failure_lo": failed.lo,
        "failure_hi": failed.hi,
        "aborts_per_run": np.nan,
    }


def time_budget(trials: pd.DataFrame) -> dict:
    """Where one point's runs spent their time: mean time per control mode until each run ended, mode
    changes (hand-overs between the user and the robot) and aborts."""
    return {
        "time_capped_s": float(trials.time_capped_s.mean()),
        **{name: float(trials[name].mean()) for name in pick_place_trial.MODE_TIMES},
        "hand_overs": float(trials.switches.mean()),
        "aborts": float(trials.aborts.mean()),
    }
