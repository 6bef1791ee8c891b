"""``gillini-fig3`` and ``gillini-fig4``: one synthetic 40 s trial of LEFT, FORWARD, RIGHT, BACKWARD
(10 s each, seed 000 section III.B) through the cascade and the raw argmax.

Both take everything from their ``filters`` document (user, argmax, cascade; the smoothing baseline is
run but not shown): the file sets every parameter, the studies vary none.

Fig. 3: inputs and outputs of both cascade filters over time. Fig. 4: the desired commands, the raw
argmax commands and the cascade commands for the same classifier output (a gap where there is none).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.commands import CLASSES_4, Command
from bcijax.metrics import command_metrics
from bcijax.protocols import CLASSIFIER_RATE_HZ, GILLINI_SEQUENCE, count_segments, intentions_from_segments
from bcijax.sim.filter_trials import FilterTrialLog, FilterTrialParams, filter_trial
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register

if TYPE_CHECKING:
    from bcijax.documents import Document

COLORS = {
    Command.LEFT: "tab:blue",
    Command.RIGHT: "tab:orange",
    Command.FORWARD: "tab:green",
    Command.BACKWARD: "tab:red",
}


def gillini_trial(seed: int, params: FilterTrialParams) -> tuple[np.ndarray, np.ndarray, FilterTrialLog]:
    """Time (s), intentions and the log of one trial of the seed's filter protocol with ``params``."""
    intentions = intentions_from_segments(GILLINI_SEQUENCE)
    log = jax.jit(filter_trial)(params, jnp.asarray(intentions), jax.random.key(seed))
    log = jax.tree.map(np.asarray, log)
    time_s = np.arange(intentions.size) / CLASSIFIER_RATE_HZ
    return time_s, intentions, log


def _omega_band(ax, omega: float) -> None:
    for level in (0.5 - omega, 0.5 + omega):
        ax.axhline(level, color="0.5", ls="--", lw=0.8)


def _shade_segments(ax, time_s: np.ndarray, intentions: np.ndarray) -> None:
    edges = np.flatnonzero(np.diff(intentions)) + 1
    for start, stop in zip(np.r_[0, edges], np.r_[edges, intentions.size], strict=True):
        cls = Command(int(intentions[start]))
        if cls != Command.NONE:
            ax.axvspan(time_s[start], time_s[stop - 1], color=COLORS[cls], alpha=0.08, lw=0)


@register(
    "gillini-fig3",
    "inputs and outputs of both cascade filters over one 40 s trial, seed 000 Fig. 3",
    kind="filters",
)
def run_fig3(trials: int, seed: int, out: Path, params: Document) -> str:
    time_s, intentions, log = gillini_trial(seed, params.params)
    c = log.cascade
    omega1 = float(params.params.cascade.direction.command_threshold)
    omega2 = float(params.params.cascade.sense.command_threshold)

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for ax, x, y, omega, name in (
        (ax1, c.x_direction, c.y_direction, omega1, "filter 1: x_left + x_right -> manifold"),
        (ax2, c.x_sense, c.y_sense, omega2, "filter 2: normalised first-class probability -> sense"),
    ):
        _shade_segments(ax, time_s, intentions)
        ax.plot(time_s, x, color="0.6", lw=0.7, label="input x")
        ax.plot(time_s, y, color="k", lw=1.4, label="output y")
        _omega_band(ax, omega)
        ax.set(ylim=(-0.03, 1.03), ylabel="probability", title=name)
    ax1.legend(loc="upper right", fontsize=8)
    ax2.set_xlabel("time [s] (shading: intended LEFT, FORWARD, RIGHT, BACKWARD)")
    fig.tight_layout()
    save_figure(fig, out, "fig3_cascade_filters")
    table = pd.DataFrame(
        {
            "time_s": time_s,
            "intention": intentions,
            "x_direction": c.x_direction,
            "y_direction": c.y_direction,
            "manifold": c.manifold,
            "x_sense": c.x_sense,
            "y_sense": c.y_sense,
            "command": c.command,
        }
    )
    save_table(table, out, "fig3_cascade_filters")
    horizontal = np.isin(intentions, [Command.LEFT, Command.RIGHT])
    right_manifold = np.where(horizontal, c.manifold == 0, c.manifold == 1)
    return f"filter 1 on the intended manifold {right_manifold.mean():.0%} of the trial (seed {seed})"


@register(
    "gillini-fig4",
    "desired, raw-argmax and cascade commands for the same trial, seed 000 Fig. 4",
    kind="filters",
)
def run_fig4(trials: int, seed: int, out: Path, params: Document) -> str:
    time_s, intentions, log = gillini_trial(seed, params.params)
    rows = (
        ("desired", intentions),
        ("without filters (argmax)", log.argmax),
        ("with filters (cascade)", log.cascade.command),
    )
    fig, axes = plt.subplots(3, 1, figsize=(9, 5.2), sharex=True)
    for ax, (name, commands) in zip(axes, rows, strict=True):
        for cls in CLASSES_4:
            on = commands == cls
            ax.scatter(time_s[on], np.full(on.sum(), int(cls)), s=6, marker="s", color=COLORS[cls], lw=0)
        ax.set(
            yticks=[int(c) for c in CLASSES_4],
            yticklabels=[c.name for c in CLASSES_4],
            ylim=(-0.6, 3.6),
            title=name,
        )
    axes[-1].set_xlabel("time [s] (blank: no command)")
    fig.tight_layout()
    save_figure(fig, out, "fig4_commands")
    save_table(
        pd.DataFrame(
            {"time_s": time_s, "desired": intentions, "argmax": log.argmax, "cascade": log.cascade.command}
        ),
        out,
        "fig4_commands",
    )

    n_seg = count_segments(intentions)
    parts = []
    for name, commands in rows[1:]:
        m = command_metrics(jnp.asarray(commands), jnp.asarray(intentions), 1 / CLASSIFIER_RATE_HZ, n_seg)
        parts.append(
            f"{name}: correct {float(m.accuracy):.0%} of the time, "
            f"{float(m.switches_per_min):.0f} switches/min, no output {float(m.no_output_fraction):.0%}"
        )
    return "; ".join(parts)
