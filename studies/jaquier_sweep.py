"""``jaquier-sweep``: the trade-off a user tunes, actions to converge against wrong goals, over tau and p_c.

For the seed's mean online user (76.9% / 56.5%), self-chosen targets from the centre, the greedy
strategy: ``trials`` episodes for every (tau, p_c) pair. Also the three action-selection strategies at
the default parameters.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.policies import errp
from bcijax.users import errp_user
from studies.jaquier_table2 import CENTRE, N, cell, episodes, summarise
from studies.output import save_figure, save_table
from studies.registry import register

TAUS = (0.5, 1.0, 2.0, 4.0)
CONV_PS = (0.8, 0.9, 0.95, 0.99, 0.999)


@register(
    "jaquier-sweep",
    "ErrP inference: actions to converge vs wrong-goal rate over tau and p_c",
    default_trials=1000,
)
def run(trials: int, seed: int, out: Path) -> str:
    user = errp_user.errp_user_params()
    rng = np.random.default_rng(seed)
    goals = (cell(CENTRE) + rng.integers(1, N * N, trials)) % (N * N)
    starts = np.full(trials, cell(CENTRE))
    rows = []
    for tau in TAUS:
        for conv_p in CONV_PS:
            table = episodes(
                "greedy", user, goals, starts, seed, errp.inference_params(tau=tau, conv_p=conv_p)
            )
            rows.append({"strategy": "greedy", "tau": tau, "conv_p": conv_p, **summarise(table)})
    for strategy in ("random", "infomax"):
        rows.append(
            {
                "strategy": strategy,
                "tau": 1.0,
                "conv_p": 0.9,
                **summarise(episodes(strategy, user, goals, starts, seed)),
            }
        )
    sweep = pd.DataFrame(rows)
    save_table(sweep, out, "sweep")
    fig, ax = plt.subplots(figsize=(6, 4))
    greedy = sweep[sweep.strategy == "greedy"]
    for tau in TAUS:
        r = greedy[greedy.tau == tau]
        ax.plot(r.actions_mean, r.wrong_goal, "o-", label=f"tau = {tau:g}")
        for _, row in r.iterrows():
            ax.annotate(f"{row.conv_p:g}", (row.actions_mean, row.wrong_goal), fontsize=6)
    for strategy, marker in (("random", "s"), ("infomax", "^")):
        r = sweep[sweep.strategy == strategy]
        ax.plot(r.actions_mean, r.wrong_goal, marker, color="k", label=f"{strategy} (tau 1, p_c 0.9)")
    ax.set(xlabel="actions to converge (mean)", ylabel="wrong-goal rate", xscale="log")
    ax.legend(fontsize=7, title="labels: p_c", title_fontsize=7)
    fig.tight_layout()
    save_figure(fig, out, "sweep")
    best = greedy.loc[(greedy.wrong_goal <= 0.05)].sort_values("actions_mean").head(1)
    text = "no greedy setting reached a wrong-goal rate <= 5%"
    if len(best):
        b = best.iloc[0]
        text = (
            f"fastest greedy setting with <= 5% wrong goals: tau {b.tau:g}, p_c {b.conv_p:g}, "
            f"{b.actions_mean:.0f} actions"
        )
    return f"{len(sweep)} settings x {trials} episodes; " + text
