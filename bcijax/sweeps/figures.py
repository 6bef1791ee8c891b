"""The figure of a sweep: a line with 95% CI bands for one varied leaf, a heat map for two, a pairwise
scatter beyond (one panel per pair, coloured by the metric)."""

from __future__ import annotations

import itertools
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

MAX_METRICS = 6


def _metrics(points: pd.DataFrame, varied: list[str]) -> list[str]:
    skip = {"point", "n", *varied}
    return [c for c in points.columns if c not in skip and not c.endswith((".lo", ".hi"))][:MAX_METRICS]


def sweep_figure(points: pd.DataFrame, varied: list[str], path: Path, title: str) -> Path:
    """Draw the figure of a per-point table (``bcijax.sweeps.runner.tables``) to ``path``."""
    metrics = _metrics(points, varied)
    n = max(1, len(metrics))
    if len(varied) <= 1:
        fig, axes = plt.subplots(1, n, figsize=(3.4 * n, 3.0), squeeze=False, layout="constrained")
        for ax, m in zip(axes[0], metrics, strict=False):
            x = points[varied[0]].to_numpy() if varied else np.zeros(len(points))
            order = np.argsort(x)
            ax.plot(x[order], points[m].to_numpy()[order], "o-", ms=3)
            ax.fill_between(
                x[order], points[f"{m}.lo"].to_numpy()[order], points[f"{m}.hi"].to_numpy()[order], alpha=0.3
            )
            ax.set(xlabel=varied[0] if varied else "", title=m)
    elif len(varied) == 2:
        fig, axes = plt.subplots(1, n, figsize=(4.0 * n, 3.4), squeeze=False, layout="constrained")
        for ax, m in zip(axes[0], metrics, strict=False):
            table = points.pivot_table(index=varied[1], columns=varied[0], values=m)
            if table.size == len(points):  # a grid: a heat map
                im = ax.imshow(table.to_numpy(), origin="lower", aspect="auto", cmap="viridis")
                ax.set_xticks(range(table.shape[1]), [f"{v:.3g}" for v in table.columns], rotation=45)
                ax.set_yticks(range(table.shape[0]), [f"{v:.3g}" for v in table.index])
            else:  # scattered points (random, Sobol): coloured markers
                im = ax.scatter(points[varied[0]], points[varied[1]], c=points[m], cmap="viridis", s=18)
            fig.colorbar(im, ax=ax)
            ax.set(xlabel=varied[0], ylabel=varied[1] if ax is axes[0][0] else "", title=m)
    else:
        m = metrics[0] if metrics else None
        pairs = list(itertools.combinations(varied, 2))
        fig, axes = plt.subplots(
            1, len(pairs), figsize=(3.4 * len(pairs), 3.2), squeeze=False, layout="constrained"
        )
        for ax, (a, b) in zip(axes[0], pairs, strict=True):
            im = ax.scatter(points[a], points[b], c=points[m] if m else None, cmap="viridis", s=18)
            ax.set(xlabel=a, ylabel=b)
        if m:
            fig.colorbar(im, ax=axes[0].tolist(), label=m)
    fig.suptitle(
        f"sweep: {title}, mean per point" + (" (bands: 95% CI)" if len(varied) <= 1 else ""), fontsize=9
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
