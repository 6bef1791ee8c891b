"""``gillini-fig1``: the free force F_free (psi 0.4, omega 0.3) and the BCI force F_BCI (alpha1 6.4,
alpha2 0.4), as in seed 000 Fig. 1, with the fixed points of F_free classified by the sign around them.

The seed's Fig. 1 illustrates eq. 2 with psi 0.4, which neither cascade filter uses (psi 0.2 and 0.1),
so its curves and tables (``fig1_forces``, ``fig1_fixed_points``) keep the figure's own constants
(:data:`PSI`, :data:`OMEGA`, :data:`ALPHA1`, :data:`ALPHA2`), whatever the document. Over them the
figure draws the forces of the ``filters`` document's two cascade filters (F_free with their omega and
psi, divided by their ``free_force_max`` as the filters apply it; F_BCI with their alpha1 and alpha2),
tabled in ``fig1_document_forces`` with their fixed points in ``fig1_document_fixed_points``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.filters import bci_force, free_force
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register

if TYPE_CHECKING:
    from bcijax.documents import Document

PSI, OMEGA, ALPHA1, ALPHA2 = 0.4, 0.3, 6.4, 0.4


def fixed_points(omega: float, psi: float, n: int = 20_001) -> pd.DataFrame:
    """Zeros of F_free on [0, 1], found from F_free alone, and their type.

    A zero is a grid value where |F_free| <= 1e-6 (sin(pi) is not exactly 0 in floating point) or a sign
    change between neighbouring grid values,
    refined by bisection to 1e-7. It is an attractor if F > 0 just left of it and F < 0 just right of it
    (at y = 0 only the right side counts, at y = 1 only the left), a repeller for the opposite signs.

    Args: ``omega``, ``psi``: eq. 2's parameters; ``n``: grid size. Returns a table of ``y``, ``F_free``
    (at the zero) and ``type``.
    """

    def force(v: float) -> float:
        return float(free_force(jnp.asarray(v), omega, psi))

    y = np.linspace(0.0, 1.0, n)
    f = np.asarray(free_force(jnp.asarray(y), omega, psi), np.float64)
    zeros = [float(v) for v in y[np.abs(f) <= 1e-6]]
    for i in np.nonzero(np.sign(f[:-1]) * np.sign(f[1:]) < 0)[0]:
        a, b = float(y[i]), float(y[i + 1])
        while b - a > 1e-7:
            m = 0.5 * (a + b)
            a, b = (m, b) if np.sign(force(m)) == np.sign(f[i]) else (a, m)
        zeros.append(0.5 * (a + b))
    merged: list[float] = []
    for z in sorted(zeros):
        if not merged or z - merged[-1] > 1e-4:
            merged.append(z)
    eps = 1e-6
    rows = []
    for z in merged:
        left = force(z - eps) if z - eps >= 0 else None
        right = force(z + eps) if z + eps <= 1 else None
        attract = (left is None or left > 0) and (right is None or right < 0)
        repel = (left is None or left < 0) and (right is None or right > 0)
        kind = "attractor" if attract and not repel else "repeller" if repel and not attract else "other"
        rows.append({"y": round(z, 6), "F_free": force(z), "type": kind})
    return pd.DataFrame(rows)


@register(
    "gillini-fig1",
    "F_free (psi 0.4, omega 0.3) and F_BCI (alpha1 6.4, alpha2 0.4), seed 000 Fig. 1",
    kind="filters",
)
def run(trials: int, seed: int, out: Path, params: Document) -> str:
    y = np.linspace(0.0, 1.0, 1001)
    f_free = np.asarray(free_force(jnp.asarray(y), OMEGA, PSI))
    f_bci = np.asarray(bci_force(jnp.asarray(y), ALPHA1, ALPHA2))
    points = fixed_points(OMEGA, PSI)
    cascade = params.params.cascade
    filters = {"filter 1 (direction)": cascade.direction, "filter 2 (sense)": cascade.sense}

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.4))
    ax1.plot(y, f_free, color="k", label="seed Fig. 1")
    for _, row in points.iterrows():
        filled = row["type"] == "attractor"
        ax1.plot(row["y"], 0, "o", mfc="k" if filled else "w", mec="k", zorder=3)
    ax2.plot(y, f_bci, color="k", label="seed Fig. 1")
    doc_forces = {"y_or_x": y}
    doc_points = []
    for (name, p), color in zip(filters.items(), ("tab:blue", "tab:orange"), strict=True):
        omega, psi = float(p.omega), float(p.psi)
        free = np.asarray(free_force(jnp.asarray(y), p.omega, p.psi) / p.free_force_max)
        bci = np.asarray(bci_force(jnp.asarray(y), p.alpha1, p.alpha2))
        label = f"{name}: psi {psi:.3g}, omega {omega:.3g}"
        ax1.plot(y, free, color=color, ls="--", lw=1, label=label)
        ax2.plot(
            y, bci, color=color, ls="--", lw=1, label=f"{name}: {float(p.alpha1):.3g}, {float(p.alpha2):.3g}"
        )
        doc_forces |= {f"F_free_{name.split()[1]}": free, f"F_BCI_{name.split()[1]}": bci}
        doc_points.append(fixed_points(omega, psi).assign(filter=name))
    ax1.axhline(0, color="0.7", lw=0.8)
    ax1.set(xlabel="y", ylabel="F_free", title=f"free force, psi = {PSI}, omega = {OMEGA}")
    ax1.legend(fontsize=6, title="dashed: the document's cascade", title_fontsize=6)
    ax2.axhline(0, color="0.7", lw=0.8)
    ax2.legend(fontsize=6, title="alpha1, alpha2", title_fontsize=6)
    ax2.set(xlabel="x", ylabel="F_BCI", title=f"BCI force, alpha1 = {ALPHA1}, alpha2 = {ALPHA2}")
    fig.text(0.5, -0.04, "filled: attractor, open: repeller", ha="center", fontsize=8)
    fig.tight_layout()
    save_figure(fig, out, "fig1_forces")
    save_table(pd.DataFrame({"y_or_x": y, "F_free": f_free, "F_BCI": f_bci}), out, "fig1_forces")
    save_table(points, out, "fig1_fixed_points")
    save_table(pd.DataFrame(doc_forces), out, "fig1_document_forces")
    save_table(pd.concat(doc_points, ignore_index=True), out, "fig1_document_fixed_points")

    listing = ", ".join(f"{r.y:.2f} ({r.type})" for r in points.itertuples())
    return f"F_free fixed points: {listing}; F_BCI(0) = {f_bci[0]:.3f}, F_BCI(1) = {f_bci[-1]:.3f}"
