"""``gillini-table1``: closed-loop pick and place with and without the filter cascade (seed 000, Table I).

Each trial is the seed's experiment (grasp the bottle, place it on ROA 1, regrasp it, place it on ROA 2)
on the ``jaco2_table`` scene, from the same start and the same bottle and ROA positions, run by
:mod:`bcijax.sim.pick_place` with the default synthetic user (4-class accuracy 0.68). "With filters" is
the seed's cascade; "without filters" is the raw argmax of the classifier output. A run fails when it
takes longer than 120 s (the seed's criterion); safety failures (a joint limit or the table clearance
violated by more than 2 mm / mrad) are counted separately.

Reported: execution times of the completed runs (mean, std, median, 95% CI of the mean), the failure
rate (Wilson 95% CI), aborts per run, next to the seed's Table I (10 runs each). A sweep over the
user's accuracy (``trials // 5`` runs per point; ``trials`` below 100) shows what kind of user the
seed's numbers imply.
"""

from __future__ import annotations

from pathlib import Path

import jax
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.sim import pick_place, seed000
from bcijax.stats import mean_ci, proportion_ci
from bcijax.users import mi_user_params
from studies.output import save_figure, save_table
from studies.registry import register

#: The seed's Table I: execution times (s) of the 10 runs; None = failed (over 120 s).
SEED_TABLE1 = {
    "cascade": [80, 85, 87, 82, 79, 77, 80, 77, 75, 78],
    "argmax": [110, 115, None, 108, None, 112, 113, None, 117, None],
}
LABELS = {"cascade": "with filters (cascade)", "argmax": "without filters (raw argmax)"}
SWEEP_ACCURACIES = (0.68, 0.80, 0.90, 0.95, 1.0)
CHUNK = 500


def trials_table(filter: str, accuracy: float, n: int, seed: int) -> pd.DataFrame:
    """One row per trial of the seed's experiment with ``filter`` and a user of ``accuracy``."""
    config, params = seed000.experiment(filter)
    params = params._replace(mi=mi_user_params(4, accuracy=accuracy))
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    r = pick_place.run_trials(config, params, keys, chunk_size=min(CHUNK, n), progress=f"{filter} trials")
    table = pd.DataFrame({k: np.asarray(v) for k, v in r._asdict().items()})
    table.insert(0, "trial", np.arange(n))
    table.insert(1, "filter", filter)
    table.insert(2, "accuracy", accuracy)
    return table


def summarise(table: pd.DataFrame) -> dict:
    n = len(table)
    times = table.loc[table.completed & ~table.safety_violated, "time_s"].to_numpy()
    t = mean_ci(times)
    failed = proportion_ci(int(n - len(times)), n)
    timeout = int((~table.completed).sum())
    return {
        "runs": n,
        "time_mean_s": t.mean,
        "time_mean_lo_s": t.lo,
        "time_mean_hi_s": t.hi,
        "time_std_s": t.std,
        "time_median_s": float(np.median(times)) if len(times) else np.nan,
        "failure_rate": failed.p,
        "failure_lo": failed.lo,
        "failure_hi": failed.hi,
        "timeouts": timeout,
        "safety_failures": int(table.safety_violated.sum()),
        "aborts_per_run": float(table.aborts.mean()),
        "wrong_command_share": float(table.wrong_commands.sum() / max(1, table.commands.sum())),
    }


def seed_row(filter: str) -> dict:
    runs = SEED_TABLE1[filter]
    done = np.array([r for r in runs if r is not None], float)
    return {
        "runs": len(runs),
        "time_mean_s": done.mean(),
        "time_std_s": done.std(ddof=1),
        "time_median_s": float(np.median(done)),
        "failure_rate": 1 - len(done) / len(runs),
    }


@register(
    "gillini-table1",
    "closed-loop MI pick and place with and without the filter cascade, against seed 000 Table I",
    default_trials=1000,
)
def run(trials: int, seed: int, out: Path) -> str:
    per_trial = pd.concat([trials_table(f, 0.68, trials, seed) for f in ("cascade", "argmax")])
    save_table(per_trial, out, "table1_trials")
    rows = []
    for f in ("cascade", "argmax"):
        rows.append(
            {
                "source": "bcijax",
                "filter": f,
                "accuracy": 0.68,
                **summarise(per_trial[per_trial["filter"] == f]),
            }
        )
        rows.append({"source": "seed Table I", "filter": f, "accuracy": np.nan, **seed_row(f)})
    summary = pd.DataFrame(rows)
    save_table(summary, out, "table1_summary")

    n_sweep = trials if trials < 100 else trials // 5  # small runs (tests) reuse one batch shape
    sweep_rows = []
    for accuracy in SWEEP_ACCURACIES:
        for f in ("cascade", "argmax"):
            table = trials_table(f, accuracy, n_sweep, seed + 1)
            sweep_rows.append({"filter": f, "accuracy": accuracy, **summarise(table)})
    sweep = pd.DataFrame(sweep_rows)
    save_table(sweep, out, "table1_accuracy_sweep")
    _plot(per_trial, sweep, out)

    ours = summary[summary.source == "bcijax"].set_index("filter")
    parts = [
        f"{f}: {ours.loc[f, 'time_mean_s']:.0f} +/- {ours.loc[f, 'time_std_s']:.0f} s, "
        f"failed {ours.loc[f, 'failure_rate']:.0%} (seed: {seed_row(f)['time_mean_s']:.0f} s, "
        f"{seed_row(f)['failure_rate']:.0%})"
        for f in ("cascade", "argmax")
    ]
    return f"{trials} runs per condition at accuracy 0.68; " + "; ".join(parts)


def _plot(per_trial: pd.DataFrame, sweep: pd.DataFrame, out: Path) -> None:
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.6))
    bins = np.linspace(0, 120, 49)
    for f, color in (("cascade", "tab:blue"), ("argmax", "tab:red")):
        rows = per_trial[(per_trial["filter"] == f) & per_trial.completed]
        ax1.hist(rows.time_s, bins=bins, alpha=0.6, color=color, label=LABELS[f])
        seed_times = [t for t in SEED_TABLE1[f] if t is not None]
        ax1.plot(seed_times, np.zeros(len(seed_times)), "v", color=color, ms=7, mec="k")
        s = sweep[sweep["filter"] == f]
        ax2.errorbar(
            s.accuracy,
            1 - s.failure_rate,
            yerr=[s.failure_hi - s.failure_rate, s.failure_rate - s.failure_lo],
            color=color,
            marker="o",
            capsize=3,
            label=LABELS[f],
        )
        ax2.axhline(1 - seed_row(f)["failure_rate"], color=color, ls=":", lw=1)
    ax1.set(xlabel="execution time of completed runs [s] (triangles: seed Table I)", ylabel="runs")
    ax1.legend(fontsize=8)
    ax2.set(xlabel="synthetic user's 4-class accuracy", ylabel="completed within 120 s", ylim=(-0.02, 1.02))
    ax2.legend(fontsize=8, title="dotted: seed Table I", title_fontsize=8)
    fig.tight_layout()
    save_figure(fig, out, "table1")
