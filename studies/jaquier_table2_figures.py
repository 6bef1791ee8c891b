"""The figures of ``jaquier-table2-calibrated``: actions and targets reached per subject, seed against
default and calibrated decoders, and the predicted Fig. 9 visit maps."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.papers import jaquier
from bcijax.studies.jaquier_table2 import START_FIXED
from bcijax.studies.jaquier_table2_seed import TARGETS_TRIED
from bcijax.studies.output import save_figure

MODELS = ("default", "calibrated")
TARGET = jaquier.TARGET_FIGS


def plot_actions(act: pd.DataFrame, pred: pd.DataFrame, subjects: list[str], out: Path) -> None:
    """Per subject: the seed's actions per target and reached fraction with their sample-size
    intervals, and both decoders' with the 95% CI of the simulated value (thick) and the 95% interval
    where a seed-sized sample's statistic would fall (thin, :func:`prediction_intervals`)."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    styles = {"seed": ("D", -0.25, "k"), "default": ("s", 0.0, "C0"), "calibrated": ("o", 0.25, "C1")}
    labels = {
        "seed": "seed (95% t interval over its targets; Clopper-Pearson of 4)",
        "default": "bcijax default (reported online rates): 95% CI; thin: where the seed's value would fall",
        "calibrated": "bcijax calibrated (fitted decoder): the same",
    }
    x = np.arange(len(subjects))
    panels = (
        ("actions_mean", "actions_lo", "actions_hi", ("actions", "mean"), 1.0),
        ("success", "success_lo", "success_hi", ("reached", "k"), 1.0 / TARGETS_TRIED),
    )
    for model, (fmt, dx, colour) in styles.items():
        rows = act[act.decoder == model].set_index("subject").loc[subjects]
        for ax, (col, lo, hi, (name, stat), scale) in zip(axes, panels, strict=True):
            err = np.stack([rows[col] - rows[lo], rows[hi] - rows[col]])
            ax.errorbar(
                x + dx, rows[col], yerr=err, fmt=fmt, color=colour, capsize=3, lw=2, label=labels[model]
            )
            if model == "seed":
                continue
            p = pred[(pred.decoder == model) & (pred.name == name) & (pred.statistic == stat)]
            p = p.set_index("subject").loc[subjects]
            ax.vlines(x + dx + 0.06, p.lo * scale, p.hi * scale, color=colour, lw=0.8)
    axes[0].set(ylabel="actions per reached target", title="fitted: actions per reached target")
    axes[1].set(ylabel="reached targets (fraction of 4)", title="predicted: reached targets", ylim=(0, 1.05))
    for ax in axes:
        ax.set_xticks(x, subjects)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=1, fontsize=7)
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    save_figure(fig, out, "calibrated_table2")


def plot_maps(maps: dict, subjects: list[str], n: int, out: Path) -> None:
    fig, axes = plt.subplots(len(MODELS), len(subjects), figsize=(2.8 * len(subjects), 5.6), squeeze=False)
    for i, model in enumerate(MODELS):
        for j, name in enumerate(subjects):
            ax = axes[i, j]
            im = ax.imshow(maps[name, model], cmap="jet", vmin=0, vmax=1)
            ax.plot(TARGET[1] - 1, TARGET[0] - 1, "w*", ms=10)
            ax.plot(START_FIXED[1] - 1, START_FIXED[0] - 1, "wo", mfc="none", ms=9)
            ax.set_xticks(range(n), range(1, n + 1))
            ax.set_yticks(range(n), range(1, n + 1))
            ax.set_title(f"{name}, {model}", fontsize=8)
    fig.colorbar(im, ax=axes, fraction=0.02)
    save_figure(fig, out, "calibrated_fig9")
