"""``jaquier-fig9`` and ``jaquier-fig10``: visited states and posterior histories (seed 001, Figs. 9-10).

Both use target (4;5) and start (4;2) in the seed's 1-based (row; column) indexing
(``bcijax.papers.jaquier``), one synthetic user per subject of Table 2, and the ``errp`` document's
inference parameters, strategy (default greedy), grid size, action cap and labelling. The study sets
each subject's decoder rates (tpr, tnr) on top of the document's user (whose calibration, assessment
error and confidence it keeps).

- Fig. 9: heat map of the states visited before convergence, over ``trials`` episodes per subject,
  normalised so that the most visited state is 1 (the seed shows one run per subject).
- Fig. 10: the posterior of every goal over one episode per subject: the first of
  ``jaquier.SHOWN_RUN_CANDIDATES`` that converges on the true goal, as in the seed's runs, else the
  first one, labelled with what it did. The true goal in bold red, the others blue, ``p_c`` in black.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import jax
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.papers import jaquier
from bcijax.sim import errp as ee
from bcijax.studies.jaquier_table2 import START_FIXED, N, cell, episode_config, subject_user
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register

if TYPE_CHECKING:
    from bcijax.documents import Document

TARGET = jaquier.TARGET_FIGS


@functools.lru_cache(maxsize=4)
def fixed_target_episodes(config: ee.EpisodeConfig):
    """Logged episodes for target (4;5) from (4;2), vmapped over keys, with the parameters and the user
    as arguments: one compilation for every subject and both figures."""
    n = config.n

    def run(params, user, keys):
        tabs = ee.tables(config, params)

        def one(k):
            return ee.online_episode(config, params, user, tabs, cell(TARGET, n), cell(START_FIXED, n), k)

        return jax.vmap(one)(keys)

    return jax.jit(run)


def logged_runs(doc: Document, subject: jaquier.Subject, seed: int, count: int):
    """``(inference params, (results, logs))`` of ``count`` logged episodes to (4;5) from (4;2) for the
    synthetic ``subject`` (its online rates on the ``errp`` document's user), keys from ``seed``."""
    params = doc.params.inference
    user = subject_user(doc.params.user, subject.online_tpr, subject.online_tnr)
    run = fixed_target_episodes(episode_config(doc, log=True))
    return params, run(params, user, jax.random.split(jax.random.PRNGKey(seed), count))


def shown_run(result, size: int = N) -> tuple[int, str]:
    """The episode Fig. 10 shows among a batch (``EpisodeResult`` with a leading axis) and what it did:
    the first that converged on the target, else the first, described as it ended (``size``: the
    grid's)."""
    success = np.asarray(result.success)
    i = int(np.flatnonzero(success)[0]) if success.any() else 0
    k = int(np.asarray(result.n_actions)[i])
    if success[i]:
        return i, f"converged on ({TARGET[0]};{TARGET[1]}) after {k} actions"
    tried = f"none of {success.size} runs reached ({TARGET[0]};{TARGET[1]}); shown: "
    if bool(np.asarray(result.converged)[i]):
        g = int(np.asarray(result.inferred)[i])
        return i, tried + f"converged on the wrong goal ({g // size + 1};{g % size + 1}) after {k} actions"
    return i, tried + f"did not converge within {k} actions"


@register(
    "jaquier-fig9",
    "heat maps of visited states for target (4;5) from (4;2), seed 001 Fig. 9",
    default_trials=jaquier.TRIALS,
    kind="errp",
)
def fig9(
    trials: int,
    seed: int,
    out: Path,
    params: Document,
    subjects: Mapping[str, jaquier.Subject] | None = None,
) -> str:
    subjects = jaquier.SUBJECTS if subjects is None else subjects
    n = params.config["n"]
    fig, axes = plt.subplots(1, len(subjects), figsize=(3 * len(subjects), 3.2), squeeze=False)
    rows = []
    for ax, (name, s) in zip(axes[0], subjects.items(), strict=True):
        _, (result, log) = logged_runs(params, s, seed, trials)
        states = np.asarray(log.states)[:, :-1]
        active = np.asarray(log.active)
        visits = np.bincount(states[active], minlength=n * n).reshape(n, n).astype(float)
        heat = visits / visits.max()
        for r in range(n):
            for c in range(n):
                rows.append(
                    {
                        "subject": name,
                        "row": r + 1,
                        "col": c + 1,
                        "visits": visits[r, c],
                        "normalised": heat[r, c],
                    }
                )
        im = ax.imshow(heat, cmap="jet", vmin=0, vmax=1)
        ax.set_xticks(range(n), range(1, n + 1))
        ax.set_yticks(range(n), range(1, n + 1))
        ax.plot(TARGET[1] - 1, TARGET[0] - 1, "w*", ms=12)
        ax.plot(START_FIXED[1] - 1, START_FIXED[0] - 1, "wo", mfc="none", ms=10)
        ax.set_title(
            f"{name} ({s.online_tpr:.0%} / {s.online_tnr:.0%}), {np.mean(result.n_actions):.0f} actions",
            fontsize=8,
        )
    fig.colorbar(im, ax=axes, fraction=0.02)
    save_figure(fig, out, "fig9_heatmaps")
    table = pd.DataFrame(rows)
    save_table(table, out, "fig9_visits")
    at_target = table[(table.row == TARGET[0]) & (table.col == TARGET[1])].normalised.mean()
    return f"{trials} episodes per subject; the target cell's normalised visits average {at_target:.2f}"


@register("jaquier-fig10", "posterior of every goal over one run per subject, seed 001 Fig. 10", kind="errp")
def fig10(
    trials: int,
    seed: int,
    out: Path,
    params: Document,
    subjects: Mapping[str, jaquier.Subject] | None = None,
) -> str:
    subjects = jaquier.SUBJECTS if subjects is None else subjects
    size = params.config["n"]
    fig, axes = plt.subplots(
        1, len(subjects), figsize=(3.25 * len(subjects), 3.2), sharey=True, squeeze=False
    )
    rows, texts = [], []
    for ax, (name, s) in zip(axes[0], subjects.items(), strict=True):
        inference, (result, log) = logged_runs(params, s, seed, jaquier.SHOWN_RUN_CANDIDATES)
        i, text = shown_run(result, size)
        n = int(result.n_actions[i])
        post = np.asarray(log.posterior[i])[: n + 1]
        texts.append(f"{name}: {text}")
        for g in range(size * size):
            if g != cell(TARGET, size):
                ax.plot(post[:, g], color="tab:blue", lw=0.7)
        ax.plot(post[:, cell(TARGET, size)], color="red", lw=2.5)
        ax.axhline(float(inference.conv_p), color="k", lw=1)
        ax.set(title=f"{name}: {n} actions", xlabel="action")
        for t in range(n + 1):
            rows.append(
                {
                    "subject": name,
                    "step": t,
                    **{f"goal_{g // size + 1}_{g % size + 1}": post[t, g] for g in range(size * size)},
                }
            )
    axes[0, 0].set_ylabel("probability of being the goal")
    fig.tight_layout()
    save_figure(fig, out, "fig10_posteriors")
    save_table(pd.DataFrame(rows), out, "fig10_posteriors")
    return " | ".join(texts)
