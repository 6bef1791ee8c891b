"""``gillini-table1-calibrated``: fit the MI user to Table I's with-filters row, predict the other row.

Seed 000's Table I gives 10 runs with the filter cascade (80 s, std 3.7 s, 0 failed) and 10 without
(the raw argmax: 112.5 s over the 6 that finished, std 3.3 s, 4 failed over 120 s). This study fits
the synthetic user's free parameters (:data:`FREE`, within the plausible ranges :data:`PLAUSIBLE`) to
the with-filters row alone and predicts the without-filters row without refitting
(:mod:`bcijax.tuning.calibrate`):

- **fit**: CMA-ES on the synthetic likelihood of the seed's failure count (0 of 10) and of the mean and
  spread of its 10 times, ``trials`` runs per candidate of the ``pick-place`` objective (the kinematic
  Jaco2, the IK's own safety report) with the cascade;
- **uncertainty**: a bootstrap over the seed's 10 runs (resampled with replacement; each replicate
  refitted over the evaluated points), and the profile envelope over the evaluated points;
- **prediction**: the fitted user with the raw argmax, and again with the cascade, on
  ``PREDICTION_FACTOR * trials`` fresh runs each, next to the default user on the same runs; for each
  reported statistic, the 95% interval in which the seed's value would fall had its 10 runs come from
  the model (:func:`~bcijax.tuning.calibrate.prediction_intervals`);
- **sensitivity**: the prediction again with :data:`SENSITIVE` (the noise's correlation time, which the
  with-filters row hardly constrains) at both ends of its range, the other leaves as fitted;
- **reachability and time budget**: the fastest user within the plausible ranges (:data:`FASTEST`)
  and a perfect user (:data:`PERFECT`) with the cascade, and for every point the time spent in user
  2-D, robot and user 1-D control and the hand-overs, which say which part of the task would have to
  differ to reach the seed's 80 s.

Written: ``fit.csv`` (fitted values, bootstrap intervals, profile envelope, plausible ranges),
``history.csv`` (every evaluated point), ``profile.csv``, ``bootstrap.csv``, ``prediction.csv`` (seed
and each point per condition: times, failures, censored statistics with CIs),
``prediction_intervals.csv``, ``time_budget.csv``, and ``table1_calibrated.png`` (the side-by-side
figure: the seed with its sample-size uncertainty, bcijax default, bcijax calibrated, the fastest
plausible and the perfect user).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax import documents
from bcijax.papers import gillini
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register
from bcijax.studies.table1_statistics import (
    observed,
    resampled,
    seed_summary,
    summary_row,
    time_budget,
)
from bcijax.sweeps import spec as specs
from bcijax.sweeps.objectives import trial_length_s
from bcijax.tuning import calibrate as cb
from bcijax.tuning import es

if TYPE_CHECKING:
    from bcijax.documents import Document

#: Plausible ranges of the MI user's parameters (lo, hi, log scale); docs/calibration.md gives the
#: sources. The fit frees :data:`FREE`; the others stay at the document's values.
PLAUSIBLE: dict[str, tuple[float, float, bool]] = {
    "mi.accuracy": (0.60, 0.95, False),
    "mi.confidence": (0.5, 4.0, True),
    "mi.noise_tau_s": (0.1, 1.5, True),
    "mi.onset_delay_s": (0.2, 1.0, False),
    "mi.onset_ramp_s": (0.25, 2.0, False),
    "mi.lapse_rate_hz": (0.0, 0.1, False),
    "mi.lapse_duration_s": (0.5, 3.0, True),
    "user.reaction_s": (0.2, 1.5, False),
}
#: The free leaves: the accuracy, the three that set the cost of every hand-over, and the noise's
#: correlation time, which sets how often the raw argmax flickers. Three seed statistics (failures,
#: mean, spread) cannot pin them all: the profile and the bootstrap show which they leave free.
FREE = ("mi.accuracy", "mi.noise_tau_s", "mi.onset_delay_s", "mi.onset_ramp_s", "user.reaction_s")
#: The leaf whose effect on the prediction is shown at both ends of its range (the fit does not pin it).
SENSITIVE = "mi.noise_tau_s"
#: The fastest user within the plausible ranges (every leaf at its time-saving end): can any plausible
#: user reach the seed's with-filters row?
FASTEST = {
    "mi.accuracy": 0.95,
    "mi.onset_delay_s": 0.2,
    "mi.onset_ramp_s": 0.25,
    "mi.lapse_rate_hz": 0.0,
    "user.reaction_s": 0.2,
}
FIT_FILTER, PREDICTED_FILTER = "cascade", "argmax"
DEFAULT_TRIALS = 4  # runs per candidate: a generation (POPULATION x 4 = 24 runs) is one chunk
FULL_TRIALS = 8  # --full (the default before issue 25)
GENERATIONS, POPULATION = 6, 6
PREDICTION_FACTOR = 6  # prediction runs per point: this many times the runs per candidate (one chunk)
REEVAL_FACTOR = 3  # re-evaluation runs per point (the generation's best and the incumbent: one chunk)
BOOTSTRAP_REPLICATES = 400
BUDGET_RUNS = 4  # logged runs per user in the time budget


def condition(doc: Document, filter: str, values: dict[str, float] | None = None) -> Document:
    """The ``pick-place`` document ``doc`` with ``filter`` (its cascade or argmax parameters as given)
    and the leaves ``values`` (path -> value) set."""
    mapping = documents.to_mapping(doc._replace(config={**doc.config, "filter": filter}))
    for path, value in (values or {}).items():
        documents.replace_leaf(mapping, path, float(value))
    return documents.from_mapping(mapping, "<gillini-table1-calibrated>", kind="pick-place")


def calibration_spec(doc: Document, trials: int, seed: int, leaves=FREE) -> specs.Spec:
    """The tuning spec of a condition: the ``pick-place`` objective on ``doc``, ``leaves`` (default
    :data:`FREE`) within their :data:`PLAUSIBLE` ranges. Every spec of one filter has the same base
    document, so that the sweep runner compiles the trial once per filter."""
    raw = {
        "objective": "pick-place",
        "seed": seed,
        "trials": trials,
        # every evaluation (a generation, a re-evaluation, a prediction) runs one chunk shape; at the default
        # size it is PICK_PLACE_CHUNK, tune-cascade's (one compiled program per filter for both studies)
        "chunk": max(POPULATION, PREDICTION_FACTOR) * trials,
        "vary": {p: dict(zip(("lo", "hi", "log"), PLAUSIBLE[p], strict=True)) for p in leaves},
        "tune": {"method": "calibrate"},
    }
    return specs.parse(raw, f"<study gillini-table1-calibrated, {doc.config['filter']}>", base=doc)


def start_values(doc: Document) -> dict[str, float]:
    """The document's values of the free leaves, clipped into their plausible ranges."""
    mapping = documents.to_mapping(doc)
    return {
        p: float(np.clip(float(documents.get_leaf(mapping, p)), PLAUSIBLE[p][0], PLAUSIBLE[p][1]))
        for p in FREE
    }


#: The perfect user: accuracy 1 and no delays, outside the plausible ranges on purpose (the floor set
#: by the task: distances, speeds, robot motions).
PERFECT = {
    "mi.accuracy": 1.0,
    "mi.onset_delay_s": 0.0,
    "mi.onset_ramp_s": 0.0,
    "mi.lapse_rate_hz": 0.0,
    "user.reaction_s": 0.0,
}
BOTH = (FIT_FILTER, PREDICTED_FILTER)


def points(fitted: dict[str, float]) -> dict[str, tuple[dict[str, float], tuple[str, ...]]]:
    """The points predicted on fresh runs: name -> (leaves set on the condition's document, filters)."""
    lo, hi, _ = PLAUSIBLE[SENSITIVE]
    short = SENSITIVE.split(".")[-1]
    return {
        "bcijax default": ({}, BOTH),
        "bcijax calibrated": (fitted, BOTH),
        f"calibrated, {short} {lo:g}": ({**fitted, SENSITIVE: lo}, BOTH),
        f"calibrated, {short} {hi:g}": ({**fitted, SENSITIVE: hi}, BOTH),
        "fastest plausible user": (FASTEST, (FIT_FILTER,)),
        "perfect user": (PERFECT, (FIT_FILTER,)),
    }


@register(
    "gillini-table1-calibrated",
    "fit the MI user to seed 000 Table I's with-filters row, predict the without-filters row",
    default_trials=DEFAULT_TRIALS,
    kind="pick-place",
    expected_s=150.0,
    full_trials=FULL_TRIALS,
)
def run(trials: int, seed: int, out: Path, params: Document) -> str:
    start = start_values(params)
    docs = {f: condition(params, f, start) for f in (FIT_FILTER, PREDICTED_FILTER)}
    spec = calibration_spec(docs[FIT_FILTER], trials, seed)
    folder = out / "calibration"
    shutil.rmtree(folder, ignore_errors=True)  # a study recomputes
    seed_obs = {f: observed(gillini.TABLE1_TIMES_S[f]) for f in docs}
    cal = cb.fit(
        spec,
        seed_obs[FIT_FILTER],
        folder,
        generations=GENERATIONS,
        population=POPULATION,
        reeval_trials=REEVAL_FACTOR * trials,  # the incumbent is decided on 3x the candidates' runs
    )
    boot = cb.bootstrap(cal, resampled(gillini.TABLE1_TIMES_S[FIT_FILTER]), BOOTSTRAP_REPLICATES, seed)
    curve = cb.profile(cal)
    fitted = dict(zip(FREE, cal.best, strict=True))
    fit_rows = []
    for path in FREE:
        lo, hi, _ = PLAUSIBLE[path]
        within = curve[(curve.leaf == path) & curve.within].value
        fit_rows.append(
            {
                "leaf": path,
                "start": start[path],
                "fitted": fitted[path],
                "bootstrap_lo": float(np.quantile(boot[path], 0.025)),
                "bootstrap_hi": float(np.quantile(boot[path], 0.975)),
                "profile_within_lo": float(within.min()),  # bin centres (a diagnostic: cb.profile)
                "profile_within_hi": float(within.max()),
                "plausible_lo": lo,
                "plausible_hi": hi,
                "at_bound": bool(min(fitted[path] - lo, hi - fitted[path]) <= 0.02 * (hi - lo)),
            }
        )
    fit_table = pd.DataFrame(fit_rows)
    save_table(fit_table, out, "fit")
    save_table(cal.history, out, "history")
    save_table(curve, out, "profile")
    save_table(boot, out, "bootstrap")

    # the default, calibrated, fastest plausible and perfect users on fresh runs of each condition
    n_pred = PREDICTION_FACTOR * trials
    leaves = tuple(dict.fromkeys([*FREE, *FASTEST, *PERFECT]))
    rows, interval_rows, budget_rows, ran = [], [], [], {}
    for f in docs:
        rows.append({"source": "seed Table I", "filter": f, **seed_summary(f)})
        other = calibration_spec(docs[f], trials, seed, leaves)
        for name, (values, filters) in points(fitted).items():
            if f not in filters:
                continue
            point = {**dict(zip(leaves, es.base_values(other), strict=True)), **values}
            x = np.asarray([point[leaf] for leaf in leaves])
            key = (f, tuple(x))  # a sensitivity end equal to the fit (a leaf fitted at its bound) runs once
            if key not in ran:
                ran[key] = cb.predict(other, x, n_pred, seed, folder / "predictions" / f"{f}-{len(ran)}")
            table = ran[key]
            rows.append({"source": name, "filter": f, **summary_row(table, trial_length_s(params))})
            budget_rows.append({"user": name, "filter": f, "runs": len(table), **time_budget(table)})
            for iv in cb.prediction_intervals(seed_obs[f], table):
                interval_rows.append(
                    {
                        "filter": f,
                        "point": name,
                        "fitted_to": f == FIT_FILTER,
                        **iv._asdict(),
                        "inside": iv.inside,
                    }
                )
    prediction = pd.DataFrame(rows)
    save_table(prediction, out, "prediction")
    save_table(pd.DataFrame(interval_rows), out, "prediction_intervals")

    budget = pd.DataFrame(budget_rows)
    save_table(budget, out, "time_budget")
    _plot(prediction, out)

    p = prediction.set_index(["source", "filter"])
    cal_c, cal_a = p.loc[("bcijax calibrated", FIT_FILTER)], p.loc[("bcijax calibrated", PREDICTED_FILTER)]
    fast = p.loc[("fastest plausible user", FIT_FILTER)]
    b = budget[budget["filter"] == FIT_FILTER].set_index("user")
    bounds = ", ".join(fit_table.leaf[fit_table.at_bound].str.split(".").str[-1]) or "none"
    return (
        f"fitted on the with-filters row ({trials} runs per candidate, {GENERATIONS} x {POPULATION}): "
        + ", ".join(f"{r.leaf.split('.')[-1]} {r.fitted:.3g}" for r in fit_table.itertuples())
        + f" (at a plausible bound: {bounds}); with filters {cal_c.time_mean_s:.1f} s "
        f"[{cal_c.time_mean_lo_s:.1f}, {cal_c.time_mean_hi_s:.1f}], failed {cal_c.failure_rate:.0%} "
        f"(seed 80 s, 0/10; fastest plausible user {fast.time_mean_s:.1f} s, "
        f"failed {fast.failure_rate:.0%}); "
        f"predicted without filters {cal_a.time_mean_s:.1f} s "
        f"[{cal_a.time_mean_lo_s:.1f}, {cal_a.time_mean_hi_s:.1f}], failed {cal_a.failure_rate:.0%} "
        f"[{cal_a.failure_lo:.0%}, {cal_a.failure_hi:.0%}] (seed 112.5 s, 4/10; "
        f"with {SENSITIVE.split('.')[-1]} "
        + " / ".join(
            f"{name.split()[-1]}: failed {p.loc[(name, PREDICTED_FILTER), 'failure_rate']:.0%}"
            for name in list(points({}))[2:4]
        )
        + "); with filters, the "
        f"perfect user takes {b.loc['perfect user', 'time_capped_s']:.1f} s, "
        f"{b.loc['perfect user', 'robot_s']:.1f} s of it "
        "in robot control"
    )


def _plot(prediction: pd.DataFrame, out: Path) -> None:
    """Side by side per condition: seed (sample-size CIs), bcijax default, bcijax calibrated."""
    sources = ("seed Table I", *points({}))
    colors = ("k", "0.6", "tab:blue", "lightsteelblue", "navy", "tab:green", "tab:purple")
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    panels = (
        ("time_mean_s", "time_mean_lo_s", "time_mean_hi_s", "time of successful runs [s]"),
        (
            "time_restricted_mean_s",
            "time_restricted_mean_lo_s",
            "time_restricted_mean_hi_s",
            "restricted mean time, 120 s [s]",
        ),
        ("failure_rate", "failure_lo", "failure_hi", "failed runs"),
    )
    p = {(r.source, r.filter): r for r in prediction.itertuples()}
    for ax, (col, lo, hi, label) in zip(axes, panels, strict=True):
        for k, f in enumerate((FIT_FILTER, PREDICTED_FILTER)):
            for s, (source, color) in enumerate(zip(sources, colors, strict=True)):
                if (source, f) not in p:
                    continue
                value, low, high = (getattr(p[(source, f)], c) for c in (col, lo, hi))
                if not np.isfinite(value):  # e.g. no successful run to average
                    continue
                low, high = (np.nan_to_num(b, nan=value, posinf=value, neginf=value) for b in (low, high))
                ax.errorbar(
                    k + (s - 3) * 0.12,
                    value,
                    yerr=[[max(0.0, value - low)], [max(0.0, high - value)]],
                    fmt="o",
                    color=color,
                    capsize=3,
                    label=source if k == 0 else None,
                )
        ax.set_xticks([0, 1], ["with filters (fitted)", "without filters (predicted)"], fontsize=8)
        ax.set(ylabel=label)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out, "table1_calibrated")
