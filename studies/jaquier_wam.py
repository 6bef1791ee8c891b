"""``jaquier-wam``: one ErrP episode with the WAM in the loop (seed 001, sections 3.2-3.4, Algorithm 2).

The inference runs on the grid abstraction (``bcijax.sim.errp``, synthetic user s3 with the document's
decoder calibration, target (4;5) from start (4;2), the first of 16 episodes that converges on the true
goal, else the first; ``bcijax.papers.jaquier``); the visited states
then drive the arm (``bcijax.sim.wam_reach.arm_episode``): from the initial configuration pointing at
the centre the pointer goes to the start cell, performs every action in its 1.5 s period along the
parabolic velocity profile (goal-reached: no motion), then goes back from the board and points at the
inferred goal. Reported: the pointing error at every cell, the smallest joint-limit margin (Table 1),
and the duration.

The ``wam-reach`` document gives the inference parameters, the episode config (its grid size must be
the board's, ``reach.cells_m``), the reaching task (timing, board cells, the WAM's IK) and the user,
on which the study sets s3's decoder rates (tpr, tnr).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.errors import InvalidParameter
from bcijax.ik import kinematics
from bcijax.papers import jaquier
from bcijax.sim import errp as ee
from bcijax.sim import wam_reach
from bcijax.sim.plant import KINEMATIC
from bcijax.studies.jaquier_table2 import START_FIXED, cell, episode_config, subject_user
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register

if TYPE_CHECKING:
    from bcijax.documents import Document

TARGET = jaquier.TARGET_FIGS
SUBJECT = jaquier.WAM_SUBJECT


def grid_episode(seed: int, doc: Document):
    """The shown episode of s3 on the grid (``doc``: a ``wam-reach`` document): its result and log."""
    s = jaquier.SUBJECTS[SUBJECT]
    user = subject_user(doc.params.user, s.online_tpr, s.online_tnr)
    params = doc.params.inference
    config = episode_config(doc, log=True)
    rows, cols = doc.params.reach.cells_m.shape[:2]
    if (rows, cols) != (config.n, config.n):
        raise InvalidParameter(
            "config.n", config.n, f"must be the board's size, reach.cells_m is {rows}x{cols}"
        )
    n = config.n
    tabs = ee.tables(config, params)
    run = jax.vmap(
        lambda k: ee.episode_fn(config)(params, user, tabs, cell(TARGET, n), cell(START_FIXED, n), k)
    )
    result, log = run(jax.random.split(jax.random.PRNGKey(seed), jaquier.SHOWN_RUN_CANDIDATES))
    ok = np.flatnonzero(np.asarray(result.success))
    i = int(ok[0]) if ok.size else 0
    return jax.tree.map(lambda a: np.asarray(a)[i], result), jax.tree.map(lambda a: np.asarray(a)[i], log)


def arm_moves(model, params, q0, p_from, p_to, steps: int, plant: str):
    """The moves ``p_from -> p_to`` ((M, 3) m) from ``q0`` on ``plant`` ("kinematic", "mujoco": MuJoCo C
    host-stepped, "mjx": in the graph): final ``q``, the (M, steps) log and the plant's events (NumPy)."""
    if plant == "mujoco":
        from bcijax.sim import host_physics, host_stepped, physics

        sim = host_physics.BatchPhysics(physics.physics_config("wam", float(params.dt_s)), 1)
        q, log = host_stepped.run_reach(model, params, q0[None], p_from[None], p_to[None], steps, sim)
        return q[0], jax.tree.map(lambda a: a[0], log), jax.tree.map(lambda a: a[0], sim.events())
    pl = KINEMATIC
    if plant == "mjx":
        from bcijax.sim import physics
        from bcijax.sim.mjx_plant import mjx_plant

        pl = mjx_plant(physics.physics_config("wam", float(params.dt_s)))
    run = jax.jit(lambda q, a, b: wam_reach.moves(model, params, q, a, b, steps, pl))
    return jax.tree.map(np.asarray, run(q0, p_from, p_to))


@register(
    "jaquier-wam",
    "one ErrP episode with the WAM pointing at the grid (IK, parabolic profile)",
    kind="wam-reach",
    plants=("kinematic", "mujoco", "mjx"),
    expected_s=35.0,
)
def run(trials: int, seed: int, out: Path, params: Document, plant: str = "kinematic") -> str:
    doc = params
    result, log = grid_episode(seed, doc)
    n = doc.config["n"]
    states_rc = np.stack(np.divmod(log.states, n), axis=-1).astype(np.int32)
    n_steps = int(result.n_actions)
    goal_rc = np.array(np.divmod(int(result.inferred), n), np.int32)
    wam_reach.check_episode(states_rc, n_steps, goal_rc, n, n)
    model, params = wam_reach.reach_model(), doc.params.reach
    steps = wam_reach.action_steps(params)
    q = jnp.asarray(wam_reach.start_configuration(params))
    centre, first = (
        wam_reach.cell_target_m(params, jnp.asarray(rc)) for rc in ((n // 2, n // 2), states_rc[0])
    )
    p_from, p_to = wam_reach.episode_moves(
        params, jnp.asarray(states_rc[: n_steps + 1]), n_steps, jnp.asarray(goal_rc)
    )
    # go to the start cell, then the episode: one plant state throughout
    p_from, p_to = jnp.concatenate([centre[None], p_from]), jnp.concatenate([first[None], p_to])
    q_end, arm, events = arm_moves(model, params, q, p_from, p_to, steps, plant)
    arm = jax.tree.map(lambda a: np.asarray(a)[1:], arm)  # the episode's moves
    pointer = np.asarray(arm.p_pointer_m)  # (moves, steps, 3)
    reference = np.asarray(arm.p_ref_m)
    tips = np.concatenate(
        [pointer[1:, 0], np.asarray(kinematics.site_pose(model.kin, q_end, model.tool_site)[0])[None]]
    )
    aims = reference[:, -1]
    errors = np.linalg.norm(tips - aims, axis=-1)
    margin = float(np.min(np.asarray(arm.sigma_min)))
    duration = float(np.asarray(arm.time_s)[-1, -1] - np.asarray(arm.time_s)[0, 0]) + float(params.dt_s)
    table = pd.DataFrame(
        {
            "move": np.arange(len(errors)),
            "end_error_m": errors,
            "x_m": tips[:, 0],
            "y_m": tips[:, 1],
            "z_m": tips[:, 2],
        }
    )
    save_table(table, out, "wam_moves")
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    cells = np.asarray(params.cells_m)
    ax1.plot(cells[..., 1].ravel(), cells[..., 2].ravel(), "s", color="0.8", ms=14)
    ax1.plot(*cells[TARGET[0] - 1, TARGET[1] - 1, 1:], "r*", ms=14, label="target (4;5)")
    flat = pointer.reshape(-1, 3)
    ax1.plot(flat[:, 1], flat[:, 2], color="tab:blue", lw=1, label="pointer")
    ax1.set(
        xlabel="y [m] (robot's left is +y)", ylabel="z [m]", title=f"{n_steps} actions, then back and point"
    )
    ax1.invert_xaxis()
    ax1.legend(fontsize=8)
    t = np.asarray(arm.time_s).ravel()
    ax2.plot(t, np.asarray(arm.sigma_min).ravel(), color="k", lw=1)
    ax2.axhline(0, color="tab:red", ls="--", lw=1)
    ax2.set(xlabel="time [s]", ylabel="smallest joint-limit margin [rad]")
    fig.tight_layout()
    save_figure(fig, out, "wam_episode")
    return (
        f"{n_steps} actions, {'converged' if result.converged else 'did not converge'}, inferred "
        f"({goal_rc[0] + 1};{goal_rc[1] + 1}), {duration:.1f} s with the arm; "
        f"worst end-of-move pointing error {errors.max() * 1e3:.2f} mm, smallest joint margin "
        f"{margin:.3f} rad"
        + (
            ""
            if plant == "kinematic"
            else f"; {plant} physics: {int(events.contact_periods)} control periods with an arm contact "
            f"(safety), the pointer on the board in {int(events.touch_periods)}"
        )
    )
