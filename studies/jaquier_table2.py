"""``jaquier-table2``: actions to reach the goal for synthetic users matching the seed's subjects (Table 2).

Each subject of seed 001's Table 2 becomes a synthetic ErrP user with that subject's online accuracies
on correct and erroneous actions (``bcijax.users.errp_user.SEED_SUBJECTS``), run through the online
protocol (Algorithm 2, greedy strategy, default inference parameters) on the 5x5 grid:

- fixed targets: (4;5) from (4;2), the pair of the seed's Figs. 9-10, and (2;2) from (4;2) (the seed
  names only one of its two fixed targets; (2;2) is the goal of its Fig. 1);
- self-chosen targets: a uniformly random cell other than the start, from the central cell (3;3).

Cells are the seed's 1-based (row; column), row 1 at the top, column 1 at the left. Also run: the
virtual-cursor condition the seed cites (74.3% / 74.5%, 25 +/- 13 actions) and the random-walk
baseline (about 150 actions) with the mean user. Reported per condition: actions per target of the
episodes that converged (mean, std), success (converged on the true goal), wrong goals, no convergence
within 300 actions, next to the seed.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.policies import errp
from bcijax.sim import errp_episode as ee
from bcijax.stats import proportion_ci
from bcijax.users import errp_user
from studies.output import save_figure, save_table
from studies.registry import register

N = 5
START_FIXED = (4, 2)
FIXED_TARGETS = ((4, 5), (2, 2))
CENTRE = (3, 3)


def cell(rc) -> int:
    """State index of the seed's 1-based (row; column)."""
    return errp.state_index(N, rc[0] - 1, rc[1] - 1)


def episodes(strategy: str, user, goals, starts, seed: int, params=None) -> pd.DataFrame:
    params = errp.inference_params() if params is None else params
    config = ee.EpisodeConfig(n=N, strategy=strategy)
    keys = jax.random.split(jax.random.PRNGKey(seed), len(goals))
    r = ee.run_online(
        config, params, user, jnp.asarray(goals, jnp.int32), jnp.asarray(starts, jnp.int32), keys
    )
    table = pd.DataFrame({k: np.asarray(v) for k, v in r._asdict().items()})
    table["goal"], table["start"] = np.asarray(goals), np.asarray(starts)
    return table


def conditions(n: int, seed: int):
    """(name, tpr, tnr, strategy, seed actions) for every row of the study."""
    rows = [(name, s["tpr"], s["tnr"], "greedy", s["actions"]) for name, s in errp_user.SEED_SUBJECTS.items()]
    vc = errp_user.VIRTUAL_CURSOR
    rows.append(("virtual cursor", vc["tpr"], vc["tnr"], "greedy", vc["actions"]))
    rows.append(("random walk (mean user)", 0.769, 0.565, "random", (150, np.nan)))
    return rows


def summarise(table: pd.DataFrame) -> dict:
    done = table[table.converged]
    success = proportion_ci(int(table.success.sum()), len(table))
    return {
        "episodes": len(table),
        "actions_mean": float(done.n_actions.mean()),
        "actions_std": float(done.n_actions.std(ddof=1)),
        "success": success.p,
        "success_lo": success.lo,
        "success_hi": success.hi,
        "wrong_goal": float((table.converged & ~table.success).mean()),
        "not_converged": float((~table.converged).mean()),
    }


@register(
    "jaquier-table2", "ErrP goal inference for synthetic users matching seed 001 Table 2", default_trials=1000
)
def run(trials: int, seed: int, out: Path) -> str:
    rng = np.random.default_rng(seed)
    rows, per_episode = [], []
    for name, tpr, tnr, strategy, seed_actions in conditions(trials, seed):
        user = errp_user.errp_user_params(tpr, tnr)
        targets = {
            f"fixed {t[0]};{t[1]}": (np.full(trials, cell(t)), np.full(trials, cell(START_FIXED)))
            for t in FIXED_TARGETS
        }
        centre = cell(CENTRE)
        random_goals = (centre + rng.integers(1, N * N, trials)) % (N * N)
        targets["self-chosen"] = (random_goals, np.full(trials, centre))
        for kind, (goals, starts) in targets.items():
            table = episodes(strategy, user, goals, starts, seed)
            table.insert(0, "condition", name)
            table.insert(1, "targets", kind)
            per_episode.append(table)
            rows.append(
                {
                    "condition": name,
                    "targets": kind,
                    "tpr": tpr,
                    "tnr": tnr,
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
    overall = summary[summary.condition.str.startswith("s")]
    return (
        f"{trials} episodes per row; seed subjects overall {overall.actions_mean.mean():.0f} actions per "
        f"target (seed 40 +/- 11), success {overall.success.mean():.0%}; virtual cursor "
        f"{summary[summary.condition == 'virtual cursor'].actions_mean.mean():.0f} (seed 25 +/- 13); "
        f"random walk {summary[summary.strategy == 'random'].actions_mean.mean():.0f} (seed about 150)"
    )


def _plot(summary: pd.DataFrame, out: Path) -> None:
    fig, ax = plt.subplots(figsize=(9, 3.6))
    labels = summary.condition.unique()
    for k, kind in enumerate(summary.targets.unique()):
        rows = summary[summary.targets == kind].set_index("condition").loc[labels]
        x = np.arange(len(labels)) + (k - 1) * 0.25
        ax.bar(x, rows.actions_mean, 0.25, yerr=rows.actions_std, capsize=2, label=f"bcijax, {kind}")
    seeds = summary.drop_duplicates("condition").set_index("condition").loc[labels]
    ax.errorbar(
        np.arange(len(labels)), seeds.seed_actions_mean, yerr=seeds.seed_actions_std, fmt="kD", label="seed"
    )
    ax.set_xticks(np.arange(len(labels)), labels, fontsize=8)
    ax.set(ylabel="actions per target (converged episodes)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out, "table2")
