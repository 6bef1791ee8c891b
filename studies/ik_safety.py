"""``ik-safety``: closed-loop set-based IK runs at hard targets, judged by MuJoCo C on the whole arm.

Each scenario is one closed-loop run on the Jaco2 table scene (kinematic plant, the document's dt_s), replayed
under every solver and law (``svd`` vmapped, ``cholesky`` batch-last, x ``srmtp``/``recursive``), float32.
The target kinds cycle:

- ``over table``: a random point up to 0.25 m above the table top (read from the scene's ``table`` geom);
- ``below table``: under the table top, inside its footprint (the arm must stop at the table);
- ``out of reach``: 1.5-3 m from the shoulder in a random direction;
- ``behind base``: behind the robot, where there is no table, from 0.4 m below to 0.6 m above its top;
- ``jumping``: a new random target (position and orientation) every step;
- ``near limit``: the run starts inside a joint-limit activation band and aims at the pose the arm would
  have with that joint 0.3-1 rad past its limit.

Orientations are uniformly random (``near limit``: that pose's). Every start is inside every set: each
arm geom at least :data:`START_CLEARANCE_M` from each obstacle by MuJoCo, the limited joints outside
their activation band (``near limit``: one inside it). Gains are the document's (by default the
library's) in every fourth scenario, otherwise random in :data:`GAIN_RANGES`. Every eighth scenario runs
:data:`LONG_STEPS` steps, the others :data:`SHORT_STEPS`.

Judged by :mod:`bcijax.sim.arm_check` (MuJoCo C only): per run the worst joint-range margin (jnt_range),
velocity margin (the actuators' ctrlrange) and signed distance of every arm geom to every obstacle
(``mj_geomDistance``); tables by solver x law x target kind with the largest violations and the runs
beyond :data:`TOLERANCE_M` / :data:`TOLERANCE_RAD`.

The ``ik`` document's IK parameters are the base of every run: the study samples the gains of
:data:`GAIN_RANGES` (the document's values in every fourth scenario, the "default" gains) and keeps the
file's other fields (margins, activations, dt, obstacles...). The document's ``config`` (law, solver)
is not used: the study runs every solver and law (:data:`CONFIGS`).
"""

from __future__ import annotations

import itertools
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.ik.model import IKParams
from bcijax.ik.tasks import task_layout
from bcijax.robots import load_model
from bcijax.sim import arm_check
from bcijax.studies.ik_safety_closed_loop import closed_loop
from bcijax.studies.ik_safety_scenarios import (  # noqa: F401  (the study's names, as before the split)
    GAIN_RANGES,
    JUMP_BOX_M,
    KINDS,
    LONG_EVERY,
    LONG_STEPS,
    SHORT_STEPS,
    SHOULDER_M,
    START_CLEARANCE_M,
    ZERO_SHARE,
    base_gains,
    default_ik,
    ik_params,
    ik_setup,
    scenarios,
    table_box,
)
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register

if TYPE_CHECKING:
    from bcijax.documents import Document

CHUNK = 64  # runs per compiled call
TOLERANCE_M = 1e-3  # penetration beyond this is a violation; so is a distance this far below clearance_m
#: The judge's distances are exact up to this (m): above the largest drawn clearance_m (GAIN_RANGES).
EXACT_BELOW_M = 0.03
#: Bin edges (m) of the margins table: clearance_m (0 on its own) and clearance_activation_m.
CLEARANCE_BINS_M = (0.0, 1e-9, 0.003, 0.01, 0.02 + 1e-9)
ACTIVATION_BINS_M = (0.0, 0.003, 0.01, 0.05 + 1e-9)
TOLERANCE_RAD = 5e-3  # joint-range violation beyond this (rad) or velocity beyond it (rad/s)
CONFIGS = (("svd", "srmtp"), ("svd", "recursive"), ("cholesky", "srmtp"), ("cholesky", "recursive"))


def runs(
    n: int, seed: int, processes: int | None = None, configs=CONFIGS, base: IKParams | None = None
) -> pd.DataFrame:
    """One row per (scenario, solver, law): the scenario and the worst margins by the MuJoCo judge.
    ``processes``: judge processes (default: one per core); ``base``: the IK parameters the scenarios'
    gains go on (default :func:`default_ik`)."""
    base = default_ik() if base is None else base
    mj = load_model("jaco2_table")
    check = arm_check.arm_check(mj)
    sc = scenarios(n, seed, mj, check, base)
    processes = arm_check.default_processes() if processes is None else processes
    pool = (
        ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn"))
        if processes > 1
        else None
    )
    judged, frames = [], []
    try:
        chunk = min(CHUNK, n)
        for solver, law in configs:
            model = ik_setup(mj, solver, law)
            layout = task_layout(model, 0)
            for long in (False, True):
                chosen = np.flatnonzero(sc["long"] == long)
                for start in range(0, len(chosen), chunk):
                    rows = chosen[start : start + chunk]
                    q, qdot, engaged, invalid, err = closed_loop(
                        model, base, sc, rows, LONG_STEPS if long else SHORT_STEPS, chunk
                    )
                    info = pd.DataFrame(
                        {
                            "scenario": rows,
                            "solver": solver,
                            "law": law,
                            "kind": np.asarray(KINDS)[sc["kind"][rows]],
                            "gains": np.where(rows % 4 == 0, "default", "random"),
                            "steps": q.shape[1],
                            **{name: sc[name][rows] for name in GAIN_RANGES},
                            "joint_task_engaged": engaged[:, layout.joints].any(axis=1),
                            "clearance_task_engaged": engaged[:, layout.cartesian].any(axis=1),
                            "invalid": invalid,
                            "final_pos_error_m": err,
                        }
                    )
                    if pool is None:
                        judged.append((info, arm_check.judge(check, q, qdot, exact_below_m=EXACT_BELOW_M)))
                        continue
                    judged.append(
                        (info, pool.submit(arm_check.judge, check, q, qdot, exact_below_m=EXACT_BELOW_M))
                    )
                    while sum(not f.done() for _, f in judged) > 2 * processes:  # bounded memory
                        time.sleep(0.05)
        for info, m in judged:
            m = m if pool is None else m.result()
            worst = m.distance_m.argmin(axis=1)
            frames.append(
                info.assign(
                    joint_margin_rad=m.joint_rad,
                    joint=m.joint_dof + 1,
                    velocity_margin_rad_s=m.velocity_rad_s,
                    penetration_m=m.penetration_m,
                    clearance_margin_m=m.penetration_m - info.clearance_m.to_numpy(),
                    worst_pair=np.asarray(check.pair_names)[worst],
                    worst_step=m.distance_step[np.arange(len(worst)), worst],
                    distance_evaluations=m.evaluated,
                    **{f"distance_{name}_m": m.distance_m[:, p] for p, name in enumerate(check.pair_names)},
                )
            )
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return pd.concat(frames).sort_values(["solver", "law", "scenario"]).reset_index(drop=True)


def summary_table(table: pd.DataFrame) -> pd.DataFrame:
    """Per solver x law x target kind (and "all"): the largest violations and the runs beyond tolerance."""
    rows = []
    for (solver, law), group in table.groupby(["solver", "law"], sort=False):
        for kind in (*KINDS, "all"):
            g = group if kind == "all" else group[group.kind == kind]
            if not len(g):
                continue
            rows.append(
                {
                    "solver": solver,
                    "law": law,
                    "kind": kind,
                    "runs": len(g),
                    "max_joint_violation_rad": max(0.0, -g.joint_margin_rad.min()),
                    "max_velocity_violation_rad_s": max(0.0, -g.velocity_margin_rad_s.min()),
                    "max_penetration_m": max(0.0, -g.penetration_m.min()),
                    "runs_joint_beyond_tol": int((g.joint_margin_rad < -TOLERANCE_RAD).sum()),
                    "runs_velocity_beyond_tol": int((g.velocity_margin_rad_s < -TOLERANCE_RAD).sum()),
                    "runs_penetration_beyond_tol": int((g.penetration_m < -TOLERANCE_M).sum()),
                    "max_below_clearance_m": max(0.0, -g.clearance_margin_m.min()),
                    "runs_below_clearance_beyond_tol": int((g.clearance_margin_m < -TOLERANCE_M).sum()),
                    "worst_pair": g.worst_pair.iloc[int(np.argmin(g.penetration_m.to_numpy()))],
                    "joint_task_engaged": g.joint_task_engaged.mean(),
                    "clearance_task_engaged": g.clearance_task_engaged.mean(),
                }
            )
    return pd.DataFrame(rows)


def margins_table(table: pd.DataFrame) -> pd.DataFrame:
    """Per (clearance_m, clearance_activation_m) bin (:data:`CLEARANCE_BINS_M`, :data:`ACTIVATION_BINS_M`),
    over every solver and law: the runs, the worst MuJoCo distance of any arm geom to any obstacle, the
    worst distance below the run's clearance (``clearance_margin_m``, negative: below it) and the runs
    more than :data:`TOLERANCE_M` below their clearance."""
    c_bin = pd.cut(table.clearance_m, CLEARANCE_BINS_M, right=False)
    a_bin = pd.cut(table.clearance_activation_m, ACTIVATION_BINS_M, right=False)
    rows = []
    for (c, a), g in table.groupby([c_bin, a_bin], observed=True, sort=True):
        rows.append(
            {
                "clearance_from_m": c.left,
                "clearance_to_m": 0.0 if c.left == 0 else c.right,
                "activation_from_m": a.left,
                "activation_to_m": a.right,
                "runs": len(g),
                "worst_distance_m": g.penetration_m.min(),
                "worst_clearance_margin_m": g.clearance_margin_m.min(),
                "runs_below_clearance_beyond_tol": int((g.clearance_margin_m < -TOLERANCE_M).sum()),
            }
        )
    return pd.DataFrame(rows)


@register(
    "ik-safety",
    "closed-loop set-based IK at hard targets, both solvers and laws, judged by MuJoCo C on the whole arm",
    default_trials=32,
    kind="ik",
    expected_s=80.0,
    full_trials=2500,  # 2,500 scenarios x 4 solver/law: the 10,000-run study
)
def run(trials: int, seed: int, out: Path, params: Document) -> str:
    table = runs(trials, seed, base=params.params.ik)
    save_table(table, out, "ik_safety_runs")
    summary = summary_table(table)
    save_table(summary, out, "ik_safety_summary")
    margins = margins_table(table)
    save_table(margins, out, "ik_safety_margins")
    _plot(table, margins, out)
    total = summary[summary.kind == "all"]
    parts = [
        f"{r.solver}/{r.law}: penetration {r.max_penetration_m * 1e3:.1f} mm "
        f"({r.runs_penetration_beyond_tol} runs > 1 mm, {r.runs_below_clearance_beyond_tol} > 1 mm below "
        f"clearance), joint {r.max_joint_violation_rad * 1e3:.1f} mrad "
        f"({r.runs_joint_beyond_tol} > 5 mrad), velocity {r.max_velocity_violation_rad_s * 1e3:.1f} mrad/s"
        for r in total.itertuples()
    ]
    return f"{trials} scenarios x {len(CONFIGS)} solver/law = {len(table)} runs; " + "; ".join(parts)


def _plot(table: pd.DataFrame, margins: pd.DataFrame, out: Path) -> None:
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.4))
    columns = (
        ("penetration_m", 1e3, "worst signed distance, arm to obstacles [mm]", TOLERANCE_M),
        ("joint_margin_rad", 1e3, "worst joint-range margin [mrad]", TOLERANCE_RAD),
        ("velocity_margin_rad_s", 1e3, "worst velocity margin [mrad/s]", TOLERANCE_RAD),
    )
    for ax, (column, scale, label, tol) in zip(axes[:3], columns, strict=True):
        for (solver, law), group in table.groupby(["solver", "law"], sort=False):
            ax.hist(group[column] * scale, bins=60, histtype="step", label=f"{solver}/{law}")
        ax.axvline(-tol * scale, color="tab:red", ls="--", lw=1)
        ax.set(xlabel=label, ylabel="runs", yscale="log")
    axes[0].legend(fontsize=7)
    ax = axes[3]  # worst distance below the clearance per (clearance, activation) bin
    c_labels = ["0"] + [
        f"{lo * 1e3:.0f}-{hi * 1e3:.0f}" for lo, hi in itertools.pairwise(CLEARANCE_BINS_M[1:])
    ]
    a_labels = [f"{lo * 1e3:g}-{hi * 1e3:.0f}" for lo, hi in itertools.pairwise(ACTIVATION_BINS_M)]
    grid = np.full((len(c_labels), len(a_labels)), np.nan)
    for r in margins.itertuples():
        i = int(np.searchsorted(CLEARANCE_BINS_M, r.clearance_from_m, side="right")) - 1
        j = int(np.searchsorted(ACTIVATION_BINS_M, r.activation_from_m, side="right")) - 1
        grid[i, j] = r.worst_clearance_margin_m * 1e3
        ax.text(j, i, f"{grid[i, j]:.1f}\n({r.runs})", ha="center", va="center", fontsize=7)
    image = ax.imshow(grid, cmap="RdYlGn", vmin=-2.0, vmax=2.0, aspect="auto")
    ax.set(
        xticks=range(len(a_labels)), xticklabels=a_labels, yticks=range(len(c_labels)), yticklabels=c_labels
    )
    ax.set(
        xlabel="clearance activation [mm]", ylabel="clearance [mm]", title="worst distance - clearance [mm]"
    )
    fig.colorbar(image, ax=ax)
    fig.tight_layout()
    save_figure(fig, out, "ik_safety")
