"""``jaquier-fig9`` and ``jaquier-fig10``: visited states and posterior histories (seed 001, Figs. 9-10).

Both use target (4;5) and start (4;2) in the seed's 1-based (row; column) indexing, row 1 at the top,
column 1 at the left (``studies.jaquier_table2.cell``), one synthetic user per subject of Table 2, the
greedy strategy and the default inference parameters.

- Fig. 9: heat map of the states visited before convergence, over ``trials`` episodes per subject,
  normalised so that the most visited state is 1 (the seed shows one run per subject).
- Fig. 10: the posterior of every goal over one episode per subject (the first that converges on the
  true goal, as in the seed's runs): the true goal in bold red, the others blue, ``p_c`` as a black line.
"""

from __future__ import annotations

import functools
from pathlib import Path

import jax
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.policies import errp
from bcijax.sim import errp_episode as ee
from bcijax.users import errp_user
from studies.jaquier_table2 import START_FIXED, N, cell
from studies.output import save_figure, save_table
from studies.registry import register

TARGET = (4, 5)
MAX_ACTIONS = 300


@functools.lru_cache(maxsize=1)
def _episodes():
    """Logged episodes for target (4;5) from (4;2), vmapped over keys, with the user as an argument:
    one compilation for every subject and both figures."""
    config = ee.EpisodeConfig(n=N, max_actions=MAX_ACTIONS, log=True)

    def run(params, user, keys):
        tabs = ee.tables(config, params)

        def one(k):
            return ee.online_episode(config, params, user, tabs, cell(TARGET), cell(START_FIXED), k)

        return jax.vmap(one)(keys)

    return jax.jit(run)


def _logged(user, seed: int, count: int):
    params = errp.inference_params()
    return params, _episodes()(params, user, jax.random.split(jax.random.PRNGKey(seed), count))


@register(
    "jaquier-fig9",
    "heat maps of visited states for target (4;5) from (4;2), seed 001 Fig. 9",
    default_trials=1000,
)
def fig9(trials: int, seed: int, out: Path) -> str:
    fig, axes = plt.subplots(1, 4, figsize=(12, 3.2))
    rows = []
    for ax, (name, s) in zip(axes, errp_user.SEED_SUBJECTS.items(), strict=True):
        _, (result, log) = _logged(errp_user.errp_user_params(s["tpr"], s["tnr"]), seed, trials)
        states = np.asarray(log.states)[:, :-1]
        active = np.asarray(log.active)
        visits = np.bincount(states[active], minlength=N * N).reshape(N, N).astype(float)
        heat = visits / visits.max()
        for r in range(N):
            for c in range(N):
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
        ax.set_xticks(range(N), range(1, N + 1))
        ax.set_yticks(range(N), range(1, N + 1))
        ax.plot(TARGET[1] - 1, TARGET[0] - 1, "w*", ms=12)
        ax.plot(START_FIXED[1] - 1, START_FIXED[0] - 1, "wo", mfc="none", ms=10)
        ax.set_title(
            f"{name} ({s['tpr']:.0%} / {s['tnr']:.0%}), {np.mean(result.n_actions):.0f} actions", fontsize=8
        )
    fig.colorbar(im, ax=axes, fraction=0.02)
    save_figure(fig, out, "fig9_heatmaps")
    table = pd.DataFrame(rows)
    save_table(table, out, "fig9_visits")
    at_target = table[(table.row == TARGET[0]) & (table.col == TARGET[1])].normalised.mean()
    return f"{trials} episodes per subject; the target cell's normalised visits average {at_target:.2f}"


@register("jaquier-fig10", "posterior of every goal over one run per subject, seed 001 Fig. 10")
def fig10(trials: int, seed: int, out: Path) -> str:
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.2), sharey=True)
    rows, lengths = [], []
    for ax, (name, s) in zip(axes, errp_user.SEED_SUBJECTS.items(), strict=True):
        params, (result, log) = _logged(errp_user.errp_user_params(s["tpr"], s["tnr"]), seed, 16)
        ok = np.flatnonzero(np.asarray(result.success))
        i = int(ok[0]) if ok.size else 0
        n = int(result.n_actions[i])
        post = np.asarray(log.posterior[i])[: n + 1]
        lengths.append(n)
        for g in range(N * N):
            if g != cell(TARGET):
                ax.plot(post[:, g], color="tab:blue", lw=0.7)
        ax.plot(post[:, cell(TARGET)], color="red", lw=2.5)
        ax.axhline(float(params.conv_p), color="k", lw=1)
        ax.set(title=f"{name}: {n} actions", xlabel="action")
        for t in range(n + 1):
            rows.append(
                {
                    "subject": name,
                    "step": t,
                    **{f"goal_{g // N + 1}_{g % N + 1}": post[t, g] for g in range(N * N)},
                }
            )
    axes[0].set_ylabel("probability of being the goal")
    fig.tight_layout()
    save_figure(fig, out, "fig10_posteriors")
    save_table(pd.DataFrame(rows), out, "fig10_posteriors")
    return "one run per subject converged on (4;5) after " + ", ".join(str(n) for n in lengths) + " actions"
