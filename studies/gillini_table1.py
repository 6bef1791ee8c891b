"""``gillini-table1``: closed-loop pick and place with and without the filter cascade (seed 000, Table I).

Each trial is the seed's experiment (grasp the bottle, place it on ROA 1, regrasp it, place it on ROA 2)
on the ``jaco2_table`` scene, from the same start and the same bottle and ROA positions, run by
:mod:`bcijax.sim.pick_place_trial` with the default synthetic user (4-class accuracy
:data:`bcijax.papers.gillini.USER_ACCURACY`). "With filters" is the seed's cascade; "without filters"
is the raw argmax of the classifier output. A run fails when it takes longer than 120 s (the seed's
criterion) or when a grasp closes outside the grasp tolerances. Safety failures are counted separately
and judged by MuJoCo C on the whole arm (:mod:`bcijax.sim.arm_check`, every control step): a joint past
its ``jnt_range`` by more than :data:`TOLERANCE_RAD`, a velocity over its actuator's ``ctrlrange`` by
more than :data:`TOLERANCE_RAD` per second, or any arm geom more than :data:`TOLERANCE_M` into the table
(the bottle, which the gripper grasps and carries, is not an obstacle here).

Reported: execution times of the completed runs (mean, std, median, 95% CI of the mean); the same
times as censored data, every unsuccessful run censored at the trial length, 120 s (the Kaplan-Meier
median and the restricted mean up to it, with 95% CIs: :func:`censored_times`), for ours and for the
seed's 10 runs; the failure rate (Wilson 95% CI) and its causes, aborts per run, next to the seed's
Table I (10 runs each). A sweep
over the user's accuracy (``trials // 5`` runs per point, at least one) shows what kind of user
the seed's numbers imply. The default size is :data:`~bcijax.papers.gillini.TABLE1_TRIALS` runs per
condition (the main job); ``--trials 1000`` is the full study (docs/pick-place.md).

Both conditions are the ``pick-place`` document's trial (:func:`~bcijax.sim.pick_place_setup.from_document`
with its cascade, then with its argmax; ``config.filter`` is not used, the study runs both); the main
condition keeps the document's MI user, and the accuracy sweep sets the user's accuracy on top of it.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax import survival
from bcijax.papers import gillini
from bcijax.robots import load_model
from bcijax.sim import arm_check, pick_place_setup, pick_place_trial
from bcijax.stats import mean_ci, proportion_ci
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register
from bcijax.sweeps.objectives import trial_length_s

if TYPE_CHECKING:
    from bcijax.documents import Document

LABELS = {"cascade": "with filters (cascade)", "argmax": "without filters (raw argmax)"}
FILTERS = ("cascade", "argmax")
CHUNK = 50  # trials per compiled call (their joint logs, 0.43 MB each, are judged and dropped per chunk)
TOLERANCE_M = 1e-3  # penetration into the table beyond this is a safety failure
TOLERANCE_RAD = 5e-3  # joint-range violation beyond this (rad), velocity beyond this (rad/s)


def judge() -> arm_check.ArmCheck:
    """The whole-arm check of the trials: every moving arm geom against the table (MuJoCo C)."""
    return arm_check.arm_check(load_model("jaco2_table"), obstacles=("table",))


def user_accuracy(doc: Document) -> float:
    """The main condition's 4-class accuracy: the document's MI user's (as the file writes it)."""
    return float(str(np.asarray(doc.params.mi.accuracy)[()]))


def judged(config, batch, keys, chunk: int, progress: str, plant: str = "kinematic"):
    """Every trial of ``batch`` (one parameter set per key) run on ``plant`` and judged by
    :func:`judge`: ``(summaries, margins)``. ``kinematic`` and ``mjx`` run in the graph
    (:func:`~bcijax.sim.pick_place_trial.judged_trials`), ``mujoco`` host-stepped on MuJoCo C
    (:func:`~bcijax.sim.host_stepped.judged_pick_place`)."""
    n = int(keys.shape[0])
    physics_config = None
    if plant != "kinematic":
        from bcijax.sim import physics

        physics_config = physics.physics_config("jaco2", float(batch.ik.dt_s[0]))
    if plant == "mujoco":
        from bcijax.sim import host_physics, host_stepped

        return host_stepped.judged_pick_place(
            config,
            batch,
            keys,
            judge(),
            lambda m: host_physics.BatchPhysics(physics_config, m),
            chunk_size=min(n, 250),
            per_trial=True,
            progress=progress,
        )
    if plant == "mjx":
        import dataclasses

        from bcijax.sim.mjx_plant import mjx_plant

        config = dataclasses.replace(config, plant=mjx_plant(physics_config))
    return pick_place_trial.judged_trials(
        config,
        batch,
        keys,
        judge(),
        chunk_size=chunk,
        progress=progress,
        per_trial=True,
        processes=arm_check.default_processes() if n >= 100 else 1,
    )


def trials_tables(
    filter: str, trials: int, n_sweep: int, seed: int, doc: Document, plant: str = "kinematic"
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per-trial rows of the main condition (``trials`` runs of the ``pick-place`` document ``doc``,
    keys from ``seed``) and of the accuracy sweep (``n_sweep`` runs per accuracy, the same keys from
    ``seed + 1`` at every accuracy), all in one batch with one accuracy per trial (one compilation per
    filter), on ``plant`` (:func:`judged`)."""
    config, params = pick_place_setup.from_document(doc, filter=filter)
    accuracies = np.concatenate(
        [np.full(trials, user_accuracy(doc)), np.repeat(gillini.SWEEP_ACCURACIES, n_sweep)]
    )
    keys = jnp.concatenate(
        [
            jax.random.split(jax.random.PRNGKey(seed), trials),
            jnp.tile(
                jax.random.split(jax.random.PRNGKey(seed + 1), n_sweep), (len(gillini.SWEEP_ACCURACIES), 1)
            ),
        ]
    )
    n = len(accuracies)
    batch = jax.tree.map(lambda a: jnp.broadcast_to(a, (n, *jnp.shape(a))), params)
    batch = batch._replace(mi=batch.mi._replace(accuracy=jnp.asarray(accuracies, params.mi.accuracy.dtype)))
    chunk = trials if trials < 100 else min(CHUNK, n)
    r, m = judged(config, batch, keys, chunk, f"{filter} trials", plant)
    table = pd.DataFrame({k: np.asarray(v) for k, v in r._asdict().items()})
    table = table.rename(columns={"safety_violated": "ik_reported_violation"})
    pair = m.distance_m.argmin(axis=1)
    table["arm_joint_margin_rad"] = m.joint_rad
    table["arm_velocity_margin_rad_s"] = m.velocity_rad_s
    table["arm_penetration_m"] = m.penetration_m
    table["arm_worst_pair"] = np.asarray(judge().pair_names)[pair]
    table["arm_worst_time_s"] = m.distance_step[np.arange(n), pair] * float(batch.ik.dt_s[0])
    table["safety_violated"] = (
        (m.joint_rad < -TOLERANCE_RAD)
        | (m.velocity_rad_s < -TOLERANCE_RAD)
        | (m.penetration_m < -TOLERANCE_M)
        | table.arm_contact  # physics plants: a simulated contact with the table
    )
    table.insert(
        0,
        "trial",
        np.concatenate([np.arange(trials), np.tile(np.arange(n_sweep), len(gillini.SWEEP_ACCURACIES))]),
    )
    table.insert(1, "filter", filter)
    table.insert(2, "accuracy", accuracies)
    return table.iloc[:trials].reset_index(drop=True), table.iloc[trials:].reset_index(drop=True)


def censored_times(time_s, ok, limit_s: float = gillini.TIME_LIMIT_S) -> dict:
    """Survival statistics of the execution times (:mod:`bcijax.survival`): every run that did not
    succeed counts as censored at the time limit (it did not finish within it). The Kaplan-Meier median
    and the restricted mean up to the limit, each with its 95% CI; unlike the mean over the successful
    runs, neither leaves out the runs that time out."""
    ok = np.asarray(ok, bool)
    capped = np.where(ok, np.asarray(time_s, np.float64), limit_s)
    median = survival.median(capped, ok)
    mean = survival.restricted_mean(capped, ok, limit_s)
    return {
        "time_km_median_s": median.value,
        "time_km_median_lo_s": median.lo,
        "time_km_median_hi_s": median.hi,
        "time_restricted_mean_s": mean.value,
        "time_restricted_mean_lo_s": mean.lo,
        "time_restricted_mean_hi_s": mean.hi,
    }


def seed_row(filter: str) -> dict:
    """Table I's row for ``filter`` with the same censored statistics as ours."""
    runs = gillini.TABLE1_TIMES_S[filter]
    ok = [r is not None for r in runs]
    times = [gillini.TIME_LIMIT_S if r is None else float(r) for r in runs]
    return {**gillini.table1_row(filter), **censored_times(times, ok)}


def summarise(table: pd.DataFrame, limit_s: float = gillini.TIME_LIMIT_S) -> dict:
    """Times of the successful runs, their censored statistics (censored at the trial length
    ``limit_s``), and the failure rate with its causes, for one condition."""
    n = len(table)
    ok = table.completed & ~table.safety_violated & ~table.object_lost
    times = table.loc[ok, "time_s"].to_numpy()
    t = mean_ci(times)
    failed = proportion_ci(int(n - len(times)), n)
    return {
        "runs": n,
        **censored_times(table.time_s.to_numpy(), ok.to_numpy(), limit_s),
        "time_mean_s": t.mean,
        "time_mean_lo_s": t.lo,
        "time_mean_hi_s": t.hi,
        "time_std_s": t.std,
        "time_median_s": float(np.median(times)) if len(times) else np.nan,
        "failure_rate": failed.p,
        "failure_lo": failed.lo,
        "failure_hi": failed.hi,
        "timeouts": int((~table.completed & ~table.failed_grasp).sum()),
        "failed_grasps": int(table.failed_grasp.sum()),
        "safety_failures": int(table.safety_violated.sum()),
        "arm_contacts": int(table.arm_contact.sum()),
        "objects_lost": int(table.object_lost.sum()),
        "worst_penetration_m": float(max(0.0, -table.arm_penetration_m.min())),
        "worst_joint_violation_rad": float(max(0.0, -table.arm_joint_margin_rad.min())),
        "ik_reported_violations": int(table.ik_reported_violation.sum()),
        "aborts_per_run": float(table.aborts.mean()),
        "wrong_command_share": float(table.wrong_commands.sum() / max(1, table.commands.sum())),
    }


@register(
    "gillini-table1",
    "closed-loop MI pick and place with and without the filter cascade, against seed 000 Table I",
    default_trials=gillini.TABLE1_TRIALS,
    kind="pick-place",
    plants=("kinematic", "mujoco", "mjx"),
    expected_s=130.0,
    full_trials=gillini.TABLE1_FULL_TRIALS,
)
def run(trials: int, seed: int, out: Path, params: Document, plant: str = "kinematic") -> str:
    n_sweep = max(1, trials // gillini.SWEEP_DIVISOR)
    main_accuracy = user_accuracy(params)
    limit_s = trial_length_s(params)
    tables = {f: trials_tables(f, trials, n_sweep, seed, params, plant) for f in FILTERS}
    per_trial = pd.concat([tables[f][0] for f in FILTERS])
    save_table(per_trial, out, "table1_trials")
    rows = []
    for f in FILTERS:
        rows.append(
            {"source": "bcijax", "filter": f, "accuracy": main_accuracy, **summarise(tables[f][0], limit_s)}
        )
        rows.append({"source": "seed Table I", "filter": f, "accuracy": np.nan, **seed_row(f)})
    summary = pd.DataFrame(rows)
    save_table(summary, out, "table1_summary")

    sweep_rows = []
    for accuracy in gillini.SWEEP_ACCURACIES:
        for f in FILTERS:
            sweep = tables[f][1]
            sweep_rows.append(
                {"filter": f, "accuracy": accuracy, **summarise(sweep[sweep.accuracy == accuracy], limit_s)}
            )
    sweep = pd.DataFrame(sweep_rows)
    save_table(sweep, out, "table1_accuracy_sweep")
    _plot(per_trial, sweep, out)

    ours = summary[summary.source == "bcijax"].set_index("filter")
    parts = [
        f"{f}: {ours.loc[f, 'time_mean_s']:.0f} +/- {ours.loc[f, 'time_std_s']:.0f} s, "
        f"restricted mean {ours.loc[f, 'time_restricted_mean_s']:.0f} s "
        f"(seed {seed_row(f)['time_restricted_mean_s']:.0f} s), "
        f"failed {ours.loc[f, 'failure_rate']:.0%} ({ours.loc[f, 'timeouts']:.0f} over 120 s, "
        f"{ours.loc[f, 'failed_grasps']:.0f} failed grasps, {ours.loc[f, 'safety_failures']:.0f} unsafe by "
        f"MuJoCo, worst {ours.loc[f, 'worst_penetration_m'] * 1e3:.1f} mm into the table"
        + ("" if plant == "kinematic" else f", {ours.loc[f, 'objects_lost']:.0f} bottles lost")
        + ") "
        f"(seed: {gillini.table1_row(f)['time_mean_s']:.0f} s, {gillini.table1_row(f)['failure_rate']:.0%})"
        for f in FILTERS
    ]
    return f"{trials} runs per condition at accuracy {main_accuracy} ({plant} plant); " + "; ".join(parts)


def _plot(per_trial: pd.DataFrame, sweep: pd.DataFrame, out: Path) -> None:
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.6))
    bins = np.linspace(0, 120, 49)
    for f, color in (("cascade", "tab:blue"), ("argmax", "tab:red")):
        rows = per_trial[(per_trial["filter"] == f) & per_trial.completed]
        ax1.hist(rows.time_s, bins=bins, alpha=0.6, color=color, label=LABELS[f])
        seed_times = [t for t in gillini.TABLE1_TIMES_S[f] if t is not None]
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
        ax2.axhline(1 - gillini.table1_row(f)["failure_rate"], color=color, ls=":", lw=1)
    ax1.set(xlabel="execution time of completed runs [s] (triangles: seed Table I)", ylabel="runs")
    ax1.legend(fontsize=8)
    ax2.set(xlabel="synthetic user's 4-class accuracy", ylabel="completed within 120 s", ylim=(-0.02, 1.02))
    ax2.legend(fontsize=8, title="dotted: seed Table I", title_fontsize=8)
    fig.tight_layout()
    save_figure(fig, out, "table1")
