"""``jaquier-sweep``: the trade-off a user tunes, actions to converge against wrong goals, over tau and p_c.

For the seed's mean online user (76.9% / 56.5%) under both decoder calibrations, self-chosen targets
from the centre, the greedy strategy: ``trials`` episodes for every (tau, p_c) pair of
``bcijax.papers.jaquier.SWEEP_TAUS`` x ``SWEEP_CONV_PS``. Also the random walk and infomax at the
default parameters. Per point: the restricted mean of the actions to convergence (capped episodes
count the cap), the actions per reached target, the wrong-goal and capped rates.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.papers import jaquier
from bcijax.policies import errp
from bcijax.studies.jaquier_table2 import CENTRE, N, cell, episodes, summarise
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register
from bcijax.users import errp_user

TAUS = jaquier.SWEEP_TAUS
CONV_PS = jaquier.SWEEP_CONV_PS


@register(
    "jaquier-sweep",
    "ErrP inference: actions to converge vs wrong-goal rate over tau and p_c",
    default_trials=jaquier.TRIALS,
    kind="errp",
)
def run(trials: int, seed: int, out: Path) -> str:
    rng = np.random.default_rng(seed)
    goals = (cell(CENTRE) + rng.integers(1, N * N, trials)) % (N * N)
    starts = np.full(trials, cell(CENTRE))
    rows = []
    for calibration in errp_user.CALIBRATIONS:
        user = errp_user.errp_user_params(calibration=calibration)
        for tau in TAUS:
            for conv_p in CONV_PS:
                params = errp.inference_params(tau=tau, conv_p=conv_p)
                table = episodes("greedy", user, goals, starts, seed, params)
                rows.append(
                    {"calibration": calibration, "strategy": "greedy", "tau": tau, "conv_p": conv_p}
                    | summarise(table)
                )
        for strategy in ("random", "infomax"):
            table = episodes(strategy, user, goals, starts, seed)
            rows.append(
                {"calibration": calibration, "strategy": strategy, "tau": 1.0, "conv_p": 0.9}
                | summarise(table)
            )
    sweep = pd.DataFrame(rows)
    save_table(sweep, out, "sweep")
    calibrations = list(errp_user.CALIBRATIONS)
    fig, axes = plt.subplots(1, len(calibrations), figsize=(11, 4), sharey=True)
    for ax, calibration in zip(axes, calibrations, strict=True):
        part = sweep[sweep.calibration == calibration]
        greedy = part[part.strategy == "greedy"]
        for tau in TAUS:
            r = greedy[greedy.tau == tau]
            ax.plot(r.actions_restricted_mean, r.wrong_goal, "o-", label=f"tau = {tau:g}")
            for _, row in r.iterrows():
                ax.annotate(f"{row.conv_p:g}", (row.actions_restricted_mean, row.wrong_goal), fontsize=6)
        for strategy, marker in (("random", "s"), ("infomax", "^")):
            r = part[part.strategy == strategy]
            ax.plot(
                r.actions_restricted_mean,
                r.wrong_goal,
                marker,
                color="k",
                label=f"{strategy} (tau 1, p_c 0.9)",
            )
        ax.set(title=f"decoder: {calibration}", xlabel="actions to converge (restricted mean)", xscale="log")
    axes[0].set(ylabel="wrong-goal rate")
    axes[0].legend(fontsize=7, title="labels: p_c", title_fontsize=7)
    fig.tight_layout()
    save_figure(fig, out, "sweep")
    texts = []
    for calibration in calibrations:
        greedy = sweep[(sweep.calibration == calibration) & (sweep.strategy == "greedy")]
        best = greedy.loc[greedy.wrong_goal <= 0.05].sort_values("actions_restricted_mean").head(1)
        if len(best):
            b = best.iloc[0]
            texts.append(
                f"{calibration}: fastest greedy setting with <= 5% wrong goals tau {b.tau:g}, "
                f"p_c {b.conv_p:g}, {b.actions_restricted_mean:.0f} actions"
            )
        else:
            texts.append(f"{calibration}: no greedy setting reached a wrong-goal rate <= 5%")
    return f"{len(sweep)} settings x {trials} episodes; " + "; ".join(texts)
