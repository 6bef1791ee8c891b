"""``jaquier-table2``: actions to reach the goal for synthetic users matching the seed's subjects (Table 2).

Each subject of seed 001's Table 2 becomes a synthetic ErrP user with that subject's online accuracies
on correct and erroneous actions (``bcijax.papers.jaquier.SUBJECTS``), run through the online protocol
(Algorithm 2, greedy strategy, default inference parameters) on the 5x5 grid, under both decoder
calibrations (``bcijax.users.errp_user.CALIBRATIONS``):

- fixed targets: (4;5) from (4;2), the pair of the seed's Figs. 9-10, and (2;2) from (4;2);
- self-chosen targets: a uniformly random cell other than the start, from the central cell (3;3).

Cells are the seed's 1-based (row; column). Also run: the virtual-cursor condition the seed cites and
the random-walk baseline with the mean user. Reported per condition, next to the seed:

- actions per reached target (episodes that converged on the true goal: the seed's measure), mean
  and std;
- success (converged on the true goal) with its Wilson interval, wrong goals (converged elsewhere)
  with their mean actions, and episodes that hit the action cap;
- the restricted mean of the actions to convergence up to the cap (capped episodes count the cap)
  and the median (NaN where fewer than half converged).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.papers import jaquier
from bcijax.policies import errp
from bcijax.sim import errp as ee
from bcijax.stats import proportion_ci
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register
from bcijax.users import errp_user

N = jaquier.GRID_N
START_FIXED = jaquier.START_FIXED
FIXED_TARGETS = jaquier.FIXED_TARGETS
CENTRE = jaquier.CENTRE
RANDOM_WALK = "random walk (mean user)"


def cell(rc) -> int:
    """State index of the seed's 1-based (row; column)."""
    return jaquier.cell_index(rc, N)


def episodes(strategy: str, user, goals, starts, seed: int, params=None) -> pd.DataFrame:
    """One row per episode (``EpisodeResult`` fields, goal, start) of ``run_online``."""
    params = errp.inference_params() if params is None else params
    config = ee.EpisodeConfig(n=N, strategy=strategy, max_actions=jaquier.MAX_ACTIONS)
    keys = jax.random.split(jax.random.PRNGKey(seed), len(goals))
    r = ee.run_online(
        config, params, user, jnp.asarray(goals, jnp.int32), jnp.asarray(starts, jnp.int32), keys
    )
    table = pd.DataFrame({k: np.asarray(v) for k, v in r._asdict().items()})
    table["goal"], table["start"] = np.asarray(goals), np.asarray(starts)
    return table


def conditions():
    """(name, seed row, strategy) for every condition of the study."""
    rows = [(name, s, "greedy") for name, s in jaquier.SUBJECTS.items()]
    rows.append(("virtual cursor", jaquier.VIRTUAL_CURSOR, "greedy"))
    rows.append((RANDOM_WALK, jaquier.MEAN, "random"))
    return rows


def summarise(table: pd.DataFrame, max_actions: int = jaquier.MAX_ACTIONS) -> dict:
    """The study's measures of a table of episodes (module docstring)."""
    reached = table[table.success]
    wrong = table[table.converged & ~table.success]
    success = proportion_ci(int(table.success.sum()), len(table))
    capped = int((~table.converged).sum())
    median = float(np.median(table.n_actions)) if capped < len(table) / 2 else np.nan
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
        "actions_restricted_mean": float(np.minimum(table.n_actions, max_actions).mean()),
        "actions_median": median,
    }


@register(
    "jaquier-table2",
    "ErrP goal inference for synthetic users matching seed 001 Table 2",
    default_trials=1000,
    kind="errp",
)
def run(trials: int, seed: int, out: Path) -> str:
    rng = np.random.default_rng(seed)
    centre = cell(CENTRE)
    random_goals = (centre + rng.integers(1, N * N, trials)) % (N * N)
    targets = {
        f"fixed {t[0]};{t[1]}": (np.full(trials, cell(t)), np.full(trials, cell(START_FIXED)))
        for t in FIXED_TARGETS
    }
    targets["self-chosen"] = (random_goals, np.full(trials, centre))
    rows, per_episode = [], []
    for calibration in errp_user.CALIBRATIONS:
        for name, s, strategy in conditions():
            user = errp_user.errp_user_params(s.online_tpr, s.online_tnr, calibration=calibration)
            for kind, (goals, starts) in targets.items():
                table = episodes(strategy, user, goals, starts, seed)
                table.insert(0, "calibration", calibration)
                table.insert(1, "condition", name)
                table.insert(2, "targets", kind)
                per_episode.append(table)
                seed_actions = (
                    (jaquier.RANDOM_WALK_ACTIONS, np.nan)
                    if strategy == "random"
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
                        **summarise(table),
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
        walk = rows[rows.strategy == "random"]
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
