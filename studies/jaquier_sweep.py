"""``jaquier-sweep``: the trade-off a user tunes, actions to converge against wrong goals, over tau and p_c.

For the document's user (default: the seed's mean online user, 76.9% / 56.5%) under both decoder
calibrations, self-chosen targets from the centre, the document's strategy (default greedy):
``trials`` episodes for every (tau, p_c) pair of ``bcijax.papers.jaquier.SWEEP_TAUS`` x
``SWEEP_CONV_PS``. Also the other strategies (by default the random walk and infomax) at the
document's tau and p_c. Per point (``jaquier_table2.summarise``): the restricted mean of the actions to
convergence (capped episodes count the cap) and their Kaplan-Meier median, each with its 95% CI, the
actions per reached target, the wrong-goal and capped rates.

The ``errp`` document gives the base: its inference parameters (the study sets tau and p_c at every
point), its user (the study sets the calibration, both in turn; the default user is the seed's mean
online user), its strategy for the sweep (default greedy), grid size, action cap and labelling.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.papers import jaquier
from bcijax.policies import errp
from bcijax.studies.jaquier_table2 import cell, centre, episode_config, episodes, subject_user, summarise
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register
from bcijax.users import errp_user

if TYPE_CHECKING:
    from bcijax.documents import Document

TAUS = jaquier.SWEEP_TAUS
CONV_PS = jaquier.SWEEP_CONV_PS


@register(
    "jaquier-sweep",
    "ErrP inference: actions to converge vs wrong-goal rate over tau and p_c",
    default_trials=jaquier.TRIALS,
    kind="errp",
)
def run(trials: int, seed: int, out: Path, params: Document) -> str:
    config = episode_config(params)
    n, base, doc_user = config.n, params.params.inference, params.params.user
    # the document's tau and p_c as its file writes them (1 and 0.9 by default, not 0.8999999762)
    tau0, conv_p0 = (float(str(np.asarray(v)[()])) for v in (base.tau, base.conv_p))
    others = [s for s in errp.STRATEGIES if s != config.strategy]  # compared at the document's tau and p_c
    rng = np.random.default_rng(seed)
    goals = (cell(centre(n), n) + rng.integers(1, n * n, trials)) % (n * n)
    starts = np.full(trials, cell(centre(n), n))
    rows = []
    for calibration in errp_user.CALIBRATIONS:
        user = subject_user(doc_user, doc_user.tpr, doc_user.tnr, calibration)
        for tau in TAUS:
            for conv_p in CONV_PS:
                point = base._replace(
                    tau=jnp.full_like(base.tau, tau), conv_p=jnp.full_like(base.conv_p, conv_p)
                )
                table = episodes(config, point, user, goals, starts, seed)
                rows.append(
                    {"calibration": calibration, "strategy": config.strategy, "tau": tau, "conv_p": conv_p}
                    | summarise(table, config.max_actions)
                )
        for strategy in others:
            table = episodes(episode_config(params, strategy), base, user, goals, starts, seed)
            rows.append(
                {"calibration": calibration, "strategy": strategy, "tau": tau0, "conv_p": conv_p0}
                | summarise(table, config.max_actions)
            )
    sweep = pd.DataFrame(rows)
    save_table(sweep, out, "sweep")
    calibrations = list(errp_user.CALIBRATIONS)
    fig, axes = plt.subplots(1, len(calibrations), figsize=(11, 4), sharey=True)
    for ax, calibration in zip(axes, calibrations, strict=True):
        part = sweep[sweep.calibration == calibration]
        swept = part[part.strategy == config.strategy]
        for tau in TAUS:
            r = swept[swept.tau == tau]
            ax.plot(r.actions_restricted_mean, r.wrong_goal, "o-", label=f"tau = {tau:g}")
            for _, row in r.iterrows():
                ax.annotate(f"{row.conv_p:g}", (row.actions_restricted_mean, row.wrong_goal), fontsize=6)
        for strategy in others:
            marker = {"greedy": "D", "random": "s", "infomax": "^"}[strategy]
            r = part[part.strategy == strategy]
            ax.plot(
                r.actions_restricted_mean,
                r.wrong_goal,
                marker,
                color="k",
                label=f"{strategy} (tau {tau0:g}, p_c {conv_p0:g})",
            )
        ax.set(title=f"decoder: {calibration}", xlabel="actions to converge (restricted mean)", xscale="log")
    axes[0].set(ylabel="wrong-goal rate")
    axes[0].legend(fontsize=7, title="labels: p_c", title_fontsize=7)
    fig.tight_layout()
    save_figure(fig, out, "sweep")
    texts = []
    for calibration in calibrations:
        swept = sweep[(sweep.calibration == calibration) & (sweep.strategy == config.strategy)]
        best = swept.loc[swept.wrong_goal <= 0.05].sort_values("actions_restricted_mean").head(1)
        if len(best):
            b = best.iloc[0]
            texts.append(
                f"{calibration}: fastest {config.strategy} setting with <= 5% wrong goals tau {b.tau:g}, "
                f"p_c {b.conv_p:g}, {b.actions_restricted_mean:.0f} actions"
            )
        else:
            texts.append(f"{calibration}: no {config.strategy} setting reached a wrong-goal rate <= 5%")
    return f"{len(sweep)} settings x {trials} episodes; " + "; ".join(texts)
