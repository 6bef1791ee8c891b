"""``jaquier-table2``: actions to reach the goal for synthetic users matching the seed's subjects (Table 2).

Each subject of seed 001's Table 2 becomes a synthetic ErrP user with that subject's online accuracies
on correct and erroneous actions (``bcijax.papers.jaquier.SUBJECTS``), run through the online protocol
(Algorithm 2; by default the greedy strategy and the default inference parameters) on the 5x5 grid,
under both decoder calibrations (``bcijax.users.errp_user.CALIBRATIONS``):

- fixed targets: (4;5) from (4;2), the pair of the seed's Figs. 9-10, and (2;2) from (4;2);
- self-chosen targets: a uniformly random cell other than the start, from the central cell (3;3).

Cells are the seed's 1-based (row; column). Also run: the virtual-cursor condition the seed cites and
the random-walk baseline with the mean user. Reported per condition, next to the seed:

- actions per reached target (episodes that converged on the true goal: the seed's measure), mean
  and std;
- success (converged on the true goal) with its Wilson interval, wrong goals (converged elsewhere)
  with their mean actions, and episodes that hit the action cap;
- the actions to convergence as censored data (:mod:`bcijax.survival`; the event: converged, on the
  true goal or not; an episode that hit the cap is censored there): the restricted mean up to the cap
  (the area under the Kaplan-Meier curve, equal to the mean with capped episodes counting the cap) and
  the Kaplan-Meier median (the smallest count with at most half the episodes still running: the
  lower of the two middle values where an even count of episodes has two; NaN where more than half
  hit the cap), each with its 95% CI (``_lo``, ``_hi``: Greenwood's variance, and Brookmeyer and
  Crowley's interval, inf where the band does not reach 0.5 within the cap).

The ``errp`` document gives the inference parameters, the grid size, the action cap, the strategy of
the subject and virtual-cursor rows (the random walk is always ``random``), the labelling and the
user's other fields; the study sets each row's decoder rates (tpr, tnr) and the calibration on top of
the document's user. The seed's cells need ``config.n >= 5``; the self-chosen targets start from the
grid's central cell (:func:`centre`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax import survival
from bcijax.papers import jaquier
from bcijax.policies import errp
from bcijax.sim import errp as ee
from bcijax.stats import proportion_ci
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register
from bcijax.sweeps.errp_protocol import episode_config
from bcijax.users import errp_user

if TYPE_CHECKING:
    from bcijax.documents import Document

N = jaquier.GRID_N
START_FIXED = jaquier.START_FIXED
FIXED_TARGETS = jaquier.FIXED_TARGETS
CENTRE = jaquier.CENTRE
RANDOM_WALK = "random walk (mean user)"


def cell(rc, n: int = N) -> int:
    """State index of the seed's 1-based (row; column) on the ``n`` x ``n`` grid."""
    return jaquier.cell_index(rc, n)


def centre(n: int = N) -> tuple[int, int]:
    """The 1-based (row; column) of the grid's central cell (the seed's (3;3) for ``n = 5``)."""
    return (n // 2 + 1, n // 2 + 1)


def subject_user(
    base: errp_user.ErrPUserParams, tpr: float, tnr: float, calibration: str | None = None
) -> errp_user.ErrPUserParams:
    """The document's user ``base`` with the study's decoder rates (and ``calibration``, else the
    document's), validated."""
    if calibration is None:
        calibration = "calibrated" if bool(base.calibrated) else "reported"
    return errp_user.errp_user_params(
        tpr,
        tnr,
        assessment_error=base.assessment_error,
        confidence=base.confidence,
        calibration=calibration,
        dtype=base.tpr.dtype,
    )


def episodes(
    config: ee.EpisodeConfig, params: errp.InferenceParams, user, goals, starts, seed: int
) -> pd.DataFrame:
    """One row per episode (``EpisodeResult`` fields, goal, start) of ``run_online``."""
    keys = jax.random.split(jax.random.PRNGKey(seed), len(goals))
    r = ee.run_online(
        config, params, user, jnp.asarray(goals, jnp.int32), jnp.asarray(starts, jnp.int32), keys
    )
    table = pd.DataFrame({k: np.asarray(v) for k, v in r._asdict().items()})
    table["goal"], table["start"] = np.asarray(goals), np.asarray(starts)
    return table


def conditions(strategy: str = "greedy"):
    """(name, seed row, strategy) for every condition of the study (``strategy``: the subjects' and the
    virtual cursor's)."""
    rows = [(name, s, strategy) for name, s in jaquier.SUBJECTS.items()]
    rows.append(("virtual cursor", jaquier.VIRTUAL_CURSOR, strategy))
    rows.append((RANDOM_WALK, jaquier.MEAN, "random"))
    return rows


def summarise(table: pd.DataFrame, max_actions: int = jaquier.MAX_ACTIONS) -> dict:
    """The study's measures of a table of episodes (module docstring)."""
    reached = table[table.success]
    wrong = table[table.converged & ~table.success]
    success = proportion_ci(int(table.success.sum()), len(table))
    capped = int((~table.converged).sum())
    converged = table.converged.to_numpy(bool)
    actions = np.minimum(table.n_actions.to_numpy(np.float64), max_actions)  # censored where not converged
    restricted = survival.restricted_mean(actions, converged, max_actions)
    median = survival.median(actions, converged)
    return {
        "episodes": len(table),
        "actions_mean": float(reached.n_actions.mean()),
        "actions_std": float(reached.n_actions.std(ddof=1)),
        "success": success.p,
        "success_lo": success.lo,
        "success_hi": success.hi,
        "wrong_goal": len(wrong) / len(table),
        "wrong_goal_actions_mean": float(wrong.n_actions.mean()) if len(wrong) else np.nan,
        "capped": capped / len(table),
        "actions_restricted_mean": restricted.value,
        "actions_restricted_mean_lo": restricted.lo,
        "actions_restricted_mean_hi": restricted.hi,
        "actions_median": median.value if np.isfinite(median.value) else np.nan,
        "actions_median_lo": median.lo,
        "actions_median_hi": median.hi,
    }


@register(
    "jaquier-table2",
    "ErrP goal inference for synthetic users matching seed 001 Table 2",
    default_trials=1000,
    kind="errp",
)
def run(trials: int, seed: int, out: Path, params: Document) -> str:
    base = episode_config(params)
    n, inference = base.n, params.params.inference
    rng = np.random.default_rng(seed)
    middle = cell(centre(n), n)
    random_goals = (middle + rng.integers(1, n * n, trials)) % (n * n)
    targets = {
        f"fixed {t[0]};{t[1]}": (np.full(trials, cell(t, n)), np.full(trials, cell(START_FIXED, n)))
        for t in FIXED_TARGETS
    }
    targets["self-chosen"] = (random_goals, np.full(trials, middle))
    rows, per_episode = [], []
    for calibration in errp_user.CALIBRATIONS:
        for name, s, strategy in conditions(base.strategy):
            user = subject_user(params.params.user, s.online_tpr, s.online_tnr, calibration)
            config = episode_config(params, strategy)
            for kind, (goals, starts) in targets.items():
                table = episodes(config, inference, user, goals, starts, seed)
                table.insert(0, "calibration", calibration)
                table.insert(1, "condition", name)
                table.insert(2, "targets", kind)
                per_episode.append(table)
                seed_actions = (
                    (jaquier.RANDOM_WALK_ACTIONS, np.nan)
                    if name == RANDOM_WALK
                    else (s.actions_mean, s.actions_std)
                )
                rows.append(
                    {
                        "calibration": calibration,
                        "condition": name,
                        "targets": kind,
                        "tpr": s.online_tpr,
                        "tnr": s.online_tnr,
                        "strategy": strategy,
                        **summarise(table, base.max_actions),
                        "seed_actions_mean": seed_actions[0],
                        "seed_actions_std": seed_actions[1],
                    }
                )
    summary = pd.DataFrame(rows)
    save_table(summary, out, "table2_summary")
    save_table(pd.concat(per_episode), out, "table2_episodes")
    _plot(summary, out)
    parts = []
    for calibration in errp_user.CALIBRATIONS:
        rows = summary[summary.calibration == calibration]
        subjects = rows[rows.condition.isin(list(jaquier.SUBJECTS))]
        cursor = rows[rows.condition == "virtual cursor"]
        walk = rows[rows.condition == RANDOM_WALK]
        parts.append(
            f"{calibration}: s1-s4 {subjects.actions_mean.mean():.0f} actions per reached target, "
            f"success {subjects.success.mean():.0%}; virtual cursor {cursor.actions_mean.mean():.0f}; "
            f"random walk {walk.actions_restricted_mean.mean():.0f} (restricted mean, "
            f"{walk.capped.mean():.1%} capped)"
        )
    return (
        f"{trials} episodes per row; seed: 40 +/- 11 actions, 15 of 16 targets, virtual cursor 25 +/- 13, "
        "random walk about 150. " + "; ".join(parts)
    )


def _plot(summary: pd.DataFrame, out: Path) -> None:
    calibrations = list(summary.calibration.unique())
    fig, axes = plt.subplots(1, len(calibrations), figsize=(14, 3.8), sharey=True, squeeze=False)
    for ax, calibration in zip(axes[0], calibrations, strict=True):
        rows_c = summary[summary.calibration == calibration]
        labels = rows_c.condition.unique()
        for k, kind in enumerate(rows_c.targets.unique()):
            rows = rows_c[rows_c.targets == kind].set_index("condition").loc[labels]
            x = np.arange(len(labels)) + (k - 1) * 0.25
            ax.bar(x, rows.actions_mean, 0.25, yerr=rows.actions_std, capsize=2, label=f"bcijax, {kind}")
        seeds = rows_c.drop_duplicates("condition").set_index("condition").loc[labels]
        ax.errorbar(
            np.arange(len(labels)),
            seeds.seed_actions_mean,
            yerr=seeds.seed_actions_std,
            fmt="kD",
            label="seed",
        )
        ax.set_xticks(np.arange(len(labels)), labels, fontsize=7)
        ax.set_title(f"decoder: {calibration}", fontsize=9)
    axes[0, 0].set(ylabel="actions per reached target")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out, "table2")
