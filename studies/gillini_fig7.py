"""``gillini-fig7``: the end-effector path of one pick-and-place run with the filter cascade (seed Fig. 7).

The path is coloured by control mode as in the seed: green robot control, blue user 2-D control, red
user 1-D control. Also drawn: the start pose of the end effector (black, with its tool axes), the
bottle where it starts and where it is released, and the two ROAs (red and white discs on the table).

The seed shows one successful run of its user. The default synthetic user (accuracy 0.68) rarely
completes the task within 120 s (``gillini-table1``), so this figure uses a user of accuracy
:data:`bcijax.papers.gillini.FIG7_ACCURACY` and the first of
:data:`~bcijax.papers.gillini.FIG7_CANDIDATES` trials (keys from ``--seed``) that completes. The 16 Hz
log of that run is written as CSV.

The trial is the ``pick-place`` document's, always with its cascade (``config.filter`` is not used:
the figure is of the filter cascade); the study sets the MI user's accuracy to :data:`ACCURACY` on top
of the document's user and keeps every other parameter of the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from bcijax.ik import quaternion
from bcijax.papers import gillini
from bcijax.policies.mode_machine import Mode
from bcijax.sim import pick_place_setup, pick_place_trial
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register

if TYPE_CHECKING:
    from bcijax.documents import Document

ACCURACY = gillini.FIG7_ACCURACY
COLORS = {Mode.ROBOT: "tab:green", Mode.USER_2D: "tab:blue", Mode.USER_1D: "tab:red"}
CANDIDATES = gillini.FIG7_CANDIDATES


def logged_trial(config, plant: str):
    """``trial(params, key) -> (result, log)`` of one logged run on ``plant`` ("kinematic", "mjx" in
    the graph, "mujoco" host-stepped on MuJoCo C)."""
    if plant == "kinematic":
        return pick_place_trial.trial_fn(config)
    import dataclasses

    from bcijax.sim import host_physics, host_stepped, physics

    def physics_config(params):
        return physics.physics_config("jaco2", float(params.ik.dt_s))

    if plant == "mjx":
        from bcijax.sim.mjx_plant import mjx_plant

        def run_mjx(params, key):
            return pick_place_trial.trial_fn(
                dataclasses.replace(config, plant=mjx_plant(physics_config(params)))
            )(params, key)

        return run_mjx

    def run_mujoco(params, key):
        sim = host_physics.BatchPhysics(physics_config(params), 1)
        result, log = host_stepped.run_pick_place(config, params, jnp.asarray(key)[None], sim)
        return jax.tree.map(lambda a: a[0], result), jax.tree.map(lambda a: a[0], log)

    return run_mujoco


def completed_run(seed: int, doc: Document, plant: str = "kinematic"):
    """(key index, completed, params, log) of the first successful trial among :data:`CANDIDATES`
    (tried one by one with the logging trial; the first candidate's log if none succeeds) of the
    ``pick-place`` document ``doc`` with its cascade and the user's accuracy :data:`ACCURACY`, on
    ``plant``; with physics, a run that lost the bottle or touched the table does not count."""
    config, params = pick_place_setup.from_document(doc, filter="cascade", log=True)
    params = params._replace(mi=params.mi._replace(accuracy=jnp.full_like(params.mi.accuracy, ACCURACY)))
    keys = jax.random.split(jax.random.PRNGKey(seed), CANDIDATES)
    trial = logged_trial(config, plant)
    first = None
    for index, key in enumerate(keys):
        result, log = trial(params, key)
        first = log if first is None else first
        if bool(result.completed) and not bool(result.safety_violated) and not bool(result.object_lost):
            return index, True, params, log
    return 0, False, params, first


@register(
    "gillini-fig7",
    "end-effector path of one pick-and-place run coloured by control mode (seed Fig. 7)",
    kind="pick-place",
    plants=("kinematic", "mujoco", "mjx"),
    expected_s=15.0,
)
def run(trials: int, seed: int, out: Path, params: Document, plant: str = "kinematic") -> str:
    index, completed, params, log = completed_run(seed, params, plant)
    table = pick_place_trial.log_table(log)
    save_table(table, out, "fig7_log")
    p = np.asarray(log.p_ee_m)
    mode = np.asarray(log.mode)
    end = int(np.argmax(np.asarray(log.time_s) >= float(table.time_s.iloc[-1]))) + 1
    if completed:  # stop the path where the last task completed
        end = int(np.flatnonzero(np.asarray(log.task) >= params.tasks.kind.shape[0])[0]) + 1

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for k in range(1, end):
        ax.plot(
            p[k - 1 : k + 1, 0],
            p[k - 1 : k + 1, 1],
            p[k - 1 : k + 1, 2],
            color=COLORS[Mode(int(mode[k]))],
            lw=1.5,
        )
    R0 = np.asarray(quaternion.to_matrix(log.quat_ee[0]))
    ax.scatter(*p[0], color="k", s=40, label="start")
    for axis in range(3):
        tip = p[0] + 0.06 * R0[:, axis]
        ax.plot(*np.stack([p[0], tip]).T, color="k", lw=2 if axis == 2 else 1)
    tasks = params.tasks
    targets = np.asarray(tasks.target_m)
    theta = np.linspace(0, 2 * np.pi, 60)
    for centre, colour, name in ((targets[1], "tab:red", "ROA 1"), (targets[3], "0.95", "ROA 2")):
        ax.plot(
            centre[0] + 0.06 * np.cos(theta), centre[1] + 0.06 * np.sin(theta), 0 * theta, color="k", lw=0.8
        )
        disc = np.column_stack(
            [centre[0] + 0.06 * np.cos(theta), centre[1] + 0.06 * np.sin(theta), 0 * theta]
        )
        ax.add_collection3d(Poly3DCollection([disc], facecolor=colour, edgecolor="k", alpha=0.8))
        ax.text(centre[0], centre[1] + 0.08, 0, name, fontsize=8)
    for centre in (targets[0], targets[1], targets[3]):  # the bottle at start and on both ROAs
        for z in (0.0, 0.2):
            ax.plot(
                centre[0] + 0.035 * np.cos(theta),
                centre[1] + 0.035 * np.sin(theta),
                z + 0 * theta,
                color="tab:gray",
                lw=0.8,
            )
        ax.plot([centre[0]] * 2, [centre[1] + 0.035] * 2, [0.0, 0.2], color="tab:gray", lw=0.8)
    for m, colour in COLORS.items():
        ax.plot(
            [],
            [],
            color=colour,
            label={Mode.ROBOT: "robot", Mode.USER_2D: "user 2-D", Mode.USER_1D: "user 1-D"}[m],
        )
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", zlim=(0, 0.45))
    ax.set_box_aspect((np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()), 0.45))
    ax.legend(fontsize=8, loc="upper left")
    duration = float(table.time_s.iloc[end - 1])
    ax.set_title(
        f"trial {index}, accuracy {ACCURACY}, "
        f"{'completed' if completed else 'not completed'} in {duration:.0f} s",
        fontsize=9,
    )
    save_figure(fig, out, "fig7_path")
    shares = {m.name: float(np.mean(mode[:end] == m)) for m in Mode}
    return (
        f"trial {index} (accuracy {ACCURACY}) {'completed' if completed else 'did not complete'} in "
        f"{duration:.1f} s; time share by mode: " + ", ".join(f"{k} {v:.0%}" for k, v in shares.items())
    )
