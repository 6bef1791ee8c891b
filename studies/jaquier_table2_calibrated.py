"""``jaquier-table2-calibrated``: each subject's decoder fitted to that subject's Table 2 row (seed 001).

``jaquier-table2`` sets each synthetic subject's decoder by the seed's online accuracies and predicts
the actions per target; no subject matches row by row. Here the decoder's score distribution is fitted
instead, per subject, to two of the row's statistics at once, and the others are predicted:

- **protocol**: the objective ``errp-table2`` (:mod:`bcijax.sweeps.errp_protocol`): one online run
  per trial, its target drawn as the seed's were (two fixed targets from (4;2), two self-chosen ones
  from the centre);
- **free leaves** (:data:`BOUNDS`): ``user.tpr`` and ``user.tnr`` (the score separations
  ``Phi^-1(rate)``) and ``user.confidence`` (the slope of eq. 1's logistic output: 1 is a decoder
  whose ``p(c | x)`` is calibrated, below 1 under-confident, above over-confident);
- **fitted to** (:func:`observed`): the online accuracies on correct and on erroneous actions, as
  binomial counts, and the actions per reached target (mean, std over the reached targets), with
  :func:`bcijax.tuning.calibrate.fit` (CMA-ES on the synthetic likelihood, :data:`GENERATIONS` x
  :data:`POPULATION` candidates of ``trials`` runs each);
- **predicted, not fitted**: the reached targets of 4 (:func:`held_out`) and the Fig. 9 visit map of
  target (4;5) from (4;2).

The seed does not print how many actions its accuracies were computed over. :func:`seed_counts`
derives it: the subject's reached targets times its mean actions per target (188 for s1, 99 for s4,
whose failed run's actions are unknown and left out), half of them with a correct label (the
simulated share is 0.4-0.7, depending on the decoder). The decoder model's online accuracies are
``decoder_tpr`` / ``decoder_tnr`` (extra decoder draws per run: the rate the seed's pooled accuracy
estimates); the runs' own pooled counts are reported beside them.

Uncertainty: a parametric bootstrap (:data:`BOOTSTRAP` replicates of the seed's statistics redrawn
at their sample sizes: binomial counts, a normal mean and a chi-square spread, each refitted over the
evaluated points, :func:`bcijax.tuning.calibrate.bootstrap`; 95% percentile intervals) and the
profile (:func:`bcijax.tuning.calibrate.profile`: the least NLL per bin of a leaf, and the range of
the bins within 1.92 of the minimum, a diagnostic of what the statistics pin down), for each leaf and
for ``d = Phi^-1(tpr) + Phi^-1(tnr)``.
Predictions run the fitted point and the ``jaquier-table2`` decoder (the reported online rates, the
document's confidence) on ``PREDICTION_FACTOR * trials`` fresh runs; the seed's statistics are
compared with the 95% interval where they would fall at the seed's sample size
(:func:`bcijax.tuning.calibrate.prediction_intervals`).

The ``errp`` document (``--params``) gives the inference parameters, the grid, the strategy, the
decoder's calibration (default ``calibrated``) and the user's other fields; its user's rates and
confidence are the search's start (the seed's mean user by default).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import jax
import numpy as np
import pandas as pd
from scipy import stats as sps

from bcijax.papers import jaquier
from bcijax.stats import mean_ci, proportion_ci
from bcijax.studies.jaquier_figs import fixed_target_episodes
from bcijax.studies.jaquier_table2 import START_FIXED, cell, episode_config
from bcijax.studies.jaquier_table2_figures import MODELS, TARGET, plot_actions, plot_maps
from bcijax.studies.jaquier_table2_seed import (  # noqa: F401  (the study's names, as before the split)
    CORRECT_SHARE,
    TARGETS_TRIED,
    SeedCounts,
    held_out,
    observed,
    parametric_draw,
    seed_counts,
    separation,
)
from bcijax.studies.output import save_table
from bcijax.studies.registry import register
from bcijax.sweeps import spec as specs
from bcijax.tuning import calibrate as cb

if TYPE_CHECKING:
    from bcijax.documents import Document

#: The free leaves and their bounds. Single-trial ErrP decoders reach 60-90% per class (Chavarriaga
#: et al. 2014); Table 2's online rates span 40-91%: tpr in [0.5, 0.97] and tnr in [0.3, 0.95] hold
#: them with room, and the rule tpr + tnr > 1 (d > 0) excludes decoders worse than chance. Confidence
#: in [0.2, 5] (log): an output slope off by up to 5x either way, against 0.84-1.28 for the ratio of
#: offline to online separations in Table 2 (a decoder trained offline and used online).
BOUNDS = {
    "user.tpr": {"lo": 0.5, "hi": 0.97},
    "user.tnr": {"lo": 0.3, "hi": 0.95},
    "user.confidence": {"lo": 0.2, "hi": 5.0, "log": True},
}
GENERATIONS = 6
POPULATION = 8
BOOTSTRAP = 200
PREDICTION_FACTOR = 5
#: Share of a run's actions with a correct true label assumed for the seed's counts (seed_counts).


def make_spec(params: Document, trials: int, seed: int) -> specs.Spec:
    """The calibration spec: objective ``errp-table2`` on ``params``, the :data:`BOUNDS` leaves free;
    chunks of ``2 trials`` (a generation and a re-evaluation share one executable)."""
    raw = {
        "objective": "errp-table2",
        "seed": seed,
        "trials": trials,
        "chunk": 2 * trials,
        "vary": BOUNDS,
        "tune": {"method": "calibrate"},
    }
    return specs.parse(raw, "<jaquier-table2-calibrated>", base=params)


def _d_profile(cal: cb.Calibration, bins: int = 8) -> pd.DataFrame:
    """:func:`bcijax.tuning.calibrate.profile` of the derived ``d`` over the evaluated points' range."""
    h = cal.history.assign(d=separation(cal.history["user.tpr"], cal.history["user.tnr"]))
    v = specs.Vary("d", None, float(h.d.min()), float(h.d.max()) + 1e-9, None, False)
    return cb.profile(cal._replace(spec=cal.spec._replace(vary=(v,)), history=h), bins)


def pooled_accuracy(table: pd.DataFrame, label: str) -> tuple[float, float, float]:
    """The runs' pooled online accuracy on ``label`` ("correct" or "error") and its Wilson interval."""
    ci = proportion_ci(int(table[f"{label}_hits"].sum()), int(table[f"{label}_actions"].sum()))
    return ci.p, ci.lo, ci.hi


def visit_stats(log, result, n: int) -> tuple[np.ndarray, dict[str, float]]:
    """The visit counts (n, n) of logged runs to (4;5) from (4;2) (the state before each action, as
    ``jaquier-fig9``), pooled, with the pooled map's normalised value at the target and at the start,
    and per-run measures: the share of runs that did not visit every cell, in which the target was the
    most visited cell (ties included), and the mean share of a run's visits on the target or a
    neighbour."""
    states = np.asarray(log.states)[:, :-1]
    active = np.asarray(log.active)
    per_run = np.stack([np.bincount(s[a], minlength=n * n) for s, a in zip(states, active, strict=True)])
    target = cell(TARGET, n)
    rows, cols = np.divmod(np.arange(n * n), n)
    near = (np.abs(rows - rows[target]) + np.abs(cols - cols[target])) <= 1
    total = np.maximum(per_run.sum(axis=1), 1)
    pooled = per_run.sum(axis=0)
    return pooled.reshape(n, n).astype(float), {
        "runs": len(per_run),
        "target_normalised": float(pooled[target] / pooled.max()),
        "start_normalised": float(pooled[cell(START_FIXED, n)] / pooled.max()),
        "not_all_visited": float(np.mean((per_run > 0).sum(axis=1) < n * n)),
        "target_most_visited": float(np.mean(per_run[:, target] == per_run.max(axis=1))),
        "near_target_share": float(np.mean(per_run[:, near].sum(axis=1) / total)),
        "success": float(np.mean(np.asarray(result.success))),
    }


def _fit_subject(name, s, spec, trials, seed, out, pred_trials):
    """Fit, bootstrap, profile and predict one subject; returns its rows and tables."""
    obs = observed(s)
    cal = cb.fit(spec, obs, out / "fit" / name, GENERATIONS, POPULATION, progress=False)
    boot = cb.bootstrap(cal, parametric_draw(obs), BOOTSTRAP, seed)
    boot["d"] = separation(boot["user.tpr"], boot["user.tnr"])
    curve = pd.concat([cb.profile(cal), _d_profile(cal)])
    fitted = dict(zip(cal.paths, cal.best, strict=True))
    fitted["d"] = float(separation(fitted["user.tpr"], fitted["user.tnr"]))
    base_confidence = float(np.asarray(spec.base.params.user.confidence))
    values = {"default": np.array([s.online_tpr, s.online_tnr, base_confidence]), "calibrated": cal.best}
    within = curve[curve.within].groupby("leaf").value
    fit_rows = []
    for leaf, value in fitted.items():
        q = np.quantile(boot[leaf], [0.025, 0.975])
        fit_rows.append(
            {
                "subject": name,
                "leaf": leaf,
                "fitted": value,
                "bootstrap_lo": q[0],
                "bootstrap_hi": q[1],
                "profile_lo": within.min()[leaf],  # bin centres within the threshold
                "profile_hi": within.max()[leaf],
                "reported": {"user.tpr": s.online_tpr, "user.tnr": s.online_tnr, "user.confidence": 1.0}.get(
                    leaf, float(separation(s.online_tpr, s.online_tnr))
                ),
                "offline": {"user.tpr": s.offline_tpr, "user.tnr": s.offline_tnr}.get(
                    leaf,
                    float(separation(s.offline_tpr, s.offline_tnr) / separation(s.online_tpr, s.online_tnr))
                    if leaf == "user.confidence"
                    else float(separation(s.offline_tpr, s.offline_tnr)),
                ),
                "best_nll": cal.best_nll,
                "evaluated_points": len(cal.history),
            }
        )
    tables, docs = {}, {}
    for model in MODELS:
        tables[model] = cb.predict(spec, values[model], pred_trials, seed, out / "predict" / name / model)
        docs[model] = specs.point_documents(spec, np.asarray(values[model])[None])[0]
    curve["subject"], boot["subject"] = name, name
    return obs, fit_rows, curve, boot, tables, docs


def _prediction_rows(name, s, obs, tables):
    rows, acc_rows, act_rows = [], [], []
    held = held_out(s)
    for model, table in tables.items():
        for iv in cb.prediction_intervals(obs + held, table):
            row = {
                "subject": name,
                "decoder": model,
                **iv._asdict(),
                "inside": iv.inside,
                "fitted": iv.name != "reached",
            }
            if iv.name == "reached":  # how often 4 targets give the seed's count, or fewer, or more
                p, k = float(table.success.mean()), s.fixed_reached + s.chosen_reached
                row["p_seed_or_fewer"] = float(sps.binom.cdf(k, TARGETS_TRIED, p))
                row["p_seed_or_more"] = float(sps.binom.sf(k - 1, TARGETS_TRIED, p))
            rows.append(row)
        c_p, c_lo, c_hi = pooled_accuracy(table, "correct")
        e_p, e_lo, e_hi = pooled_accuracy(table, "error")
        acc_rows.append(
            {
                "subject": name,
                "decoder": model,
                "measured_tpr": c_p,
                "measured_tpr_lo": c_lo,
                "measured_tpr_hi": c_hi,
                "measured_tnr": e_p,
                "measured_tnr_lo": e_lo,
                "measured_tnr_hi": e_hi,
                "decoder_tpr": float(table.decoder_tpr.mean()),
                "decoder_tnr": float(table.decoder_tnr.mean()),
                "correct_share": float(table.correct_actions.sum() / table.n_actions.sum()),
                "seed_online_tpr": s.online_tpr,
                "seed_online_tnr": s.online_tnr,
                "seed_offline_tpr": s.offline_tpr,
                "seed_offline_tnr": s.offline_tnr,
            }
        )
        reached = table[table.success.astype(bool)].n_actions
        m = mean_ci(reached.to_numpy())
        ok = proportion_ci(int(table.success.sum()), len(table))
        act_rows.append(
            {
                "subject": name,
                "decoder": model,
                "runs": len(table),
                "actions_mean": m.mean,
                "actions_lo": m.lo,
                "actions_hi": m.hi,
                "actions_std": m.std,
                "success": ok.p,
                "success_lo": ok.lo,
                "success_hi": ok.hi,
                "wrong_goal": float(table.wrong_goal.mean()),
                "capped": float(1 - table.converged.mean()),
            }
        )
    return rows, acc_rows, act_rows


def pooled_reached(act: pd.DataFrame, subjects) -> list[dict]:
    """Per decoder, the subjects' reached targets together (the seed's 15 of 16): the sum of one
    Binomial(4, success) per subject, its 95% interval, and how often it reaches the seed's total or
    more, or the seed's total or fewer."""
    k = sum(s.fixed_reached + s.chosen_reached for s in subjects.values())
    rows = []
    for model in MODELS:
        pmf = np.ones(1)
        for name in subjects:
            p = float(act[(act.subject == name) & (act.decoder == model)].success.iloc[0])
            pmf = np.convolve(pmf, sps.binom.pmf(np.arange(TARGETS_TRIED + 1), TARGETS_TRIED, p))
        cdf = np.cumsum(pmf)
        rows.append(
            {
                "subject": "all",
                "decoder": model,
                "name": "reached",
                "statistic": "k",
                "seed": float(k),
                "model": float(np.arange(len(pmf)) @ pmf),
                "lo": float(np.searchsorted(cdf, 0.025 - 1e-12)),
                "hi": float(np.searchsorted(cdf, 0.975 - 1e-12)),
                "fitted": False,
                "p_seed_or_fewer": float(cdf[k]),
                "p_seed_or_more": float(pmf[k:].sum()),
            }
        )
        rows[-1]["inside"] = rows[-1]["lo"] <= k <= rows[-1]["hi"]
    return rows


def _seed_rows(name, s):
    n = s.fixed_reached + s.chosen_reached
    half = sps.t.ppf(0.975, n - 1) * s.actions_std / np.sqrt(n)
    lo, hi = sps.beta.ppf([0.025, 0.975], [n, n + 1], [TARGETS_TRIED - n + 1, TARGETS_TRIED - n])
    return {
        "subject": name,
        "decoder": "seed",
        "runs": n,
        "actions_mean": float(s.actions_mean),
        "actions_lo": s.actions_mean - half,
        "actions_hi": s.actions_mean + half,
        "actions_std": float(s.actions_std),
        "success": n / TARGETS_TRIED,
        "success_lo": float(lo) if n > 0 else 0.0,  # Clopper-Pearson
        "success_hi": float(hi) if n < TARGETS_TRIED else 1.0,
        "wrong_goal": np.nan,
        "capped": np.nan,
    }


@register(
    "jaquier-table2-calibrated",
    "per-subject ErrP decoders fitted to seed 001 Table 2 accuracies and actions; targets, Fig. 9 predicted",
    default_trials=200,
    kind="errp",
    expected_s=40.0,
)
def run(trials: int, seed: int, out: Path, params: Document, subjects=None) -> str:
    subjects = jaquier.SUBJECTS if subjects is None else subjects
    out = Path(out)
    spec = make_spec(params, trials, seed)
    n = params.config["n"]
    pred_trials = PREDICTION_FACTOR * trials
    logged = fixed_target_episodes(episode_config(params, log=True))
    fits, curves, boots, predictions, accuracies, actions, visits, visit_rows = ([] for _ in range(8))
    maps = {}
    for name, s in subjects.items():
        obs, fit_rows, curve, boot, tables, docs = _fit_subject(name, s, spec, trials, seed, out, pred_trials)
        fits += fit_rows
        curves.append(curve)
        boots.append(boot)
        p_rows, a_rows, act_rows = _prediction_rows(name, s, obs, tables)
        predictions += p_rows
        accuracies += a_rows
        actions += [_seed_rows(name, s), *act_rows]
        for model, doc in docs.items():
            keys = jax.random.split(jax.random.PRNGKey(seed), trials)
            result, log = logged(doc.params.inference, doc.params.user, keys)
            counts, st = visit_stats(log, result, n)
            maps[name, model] = counts / counts.max()
            visit_rows.append({"subject": name, "decoder": model, **st})
            for r in range(n):
                for c in range(n):
                    visits.append(
                        {
                            "subject": name,
                            "decoder": model,
                            "row": r + 1,
                            "col": c + 1,
                            "visits": counts[r, c],
                            "normalised": maps[name, model][r, c],
                        }
                    )
    fit_table = pd.DataFrame(fits)
    act_table = pd.DataFrame(actions)
    pred_table = pd.DataFrame(predictions + pooled_reached(act_table, subjects))
    save_table(fit_table, out, "calibrated_fit")
    save_table(pd.DataFrame(accuracies), out, "calibrated_accuracies")
    save_table(act_table, out, "calibrated_actions")
    save_table(pred_table, out, "calibrated_predictions")
    save_table(pd.concat(curves), out, "calibrated_profiles")
    save_table(pd.concat(boots), out, "calibrated_bootstrap")
    save_table(pd.DataFrame(visits), out, "calibrated_fig9_visits")
    save_table(pd.DataFrame(visit_rows), out, "calibrated_fig9_runs")
    plot_actions(act_table, pred_table, list(subjects), out)
    plot_maps(maps, list(subjects), n, out)
    parts = []
    for name in subjects:
        f = fit_table[fit_table.subject == name].set_index("leaf")
        a = act_table[(act_table.subject == name) & (act_table.decoder == "calibrated")].iloc[0]
        parts.append(
            f"{name}: d {f.loc['d', 'fitted']:.2f}, confidence {f.loc['user.confidence', 'fitted']:.2f}, "
            f"{a.actions_mean:.0f} actions, success {a.success:.0%}"
        )
    reached = pred_table[(pred_table.name == "reached") & (pred_table.decoder == "calibrated")]
    together = reached[reached.subject == "all"].iloc[0]
    reached = reached[reached.subject != "all"]
    means = act_table.groupby("decoder").actions_mean.mean()
    return (
        f"{trials} runs per candidate, {GENERATIONS} x {POPULATION} candidates per subject; "
        + "; ".join(parts)
        + f". Mean actions over subjects: seed {means['seed']:.0f}, default {means['default']:.0f}, "
        f"calibrated {means['calibrated']:.0f}; seed's reached targets inside the calibrated 95% "
        f"prediction interval for {int(reached.inside.sum())} of {len(reached)} subjects; "
        f"{together.seed:.0f} or more of {TARGETS_TRIED * len(subjects)} targets reached with probability "
        f"{together.p_seed_or_more:.3f} (calibrated)"
    )
