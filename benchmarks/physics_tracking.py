"""How far the physics plants are from the kinematic one: joint tracking of the IK's commands.

For each arm, one closed-loop run on MuJoCo C physics (host-stepped), logging the measured joints at
the start of every control step and the commanded velocities. Reported per arm: the velocity the arm
actually had over each control period, ``(q[t+1] - q[t]) / dt``, against the command of that period
(RMS and worst, rad/s), what the kinematic plant would have done instead (the one-period position
difference, rad), and the same run's outcome on both plants.

- Jaco2: the pick-and-place trial (``pick-place`` defaults, 4-class accuracy 0.95, key 5: it completes
  on both plants), 120 s at 64 Hz.
- WAM: the ``jaquier-wam`` study's moves (start cell, then s3's episode), 100 Hz.

    python benchmarks/physics_tracking.py
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from bcijax import documents
from bcijax.sim import host_physics, host_stepped, physics, pick_place_setup, pick_place_trial


def tracking(q: np.ndarray, qdot: np.ndarray, dt: float) -> dict:
    """Realised against commanded joint velocity over each control period (q, qdot: (T, nv))."""
    realised = np.diff(q, axis=0) / dt
    err = realised - qdot[:-1]
    return {
        "rms_rad_s": float(np.sqrt(np.mean(err**2))),
        "worst_rad_s": float(np.abs(err).max()),
        "worst_period_rad": float(np.abs(err).max() * dt),
        "command_rms_rad_s": float(np.sqrt(np.mean(qdot**2))),
    }


def jaco2() -> dict:
    mp = documents.to_mapping(documents.defaults("pick-place"))
    documents.replace_leaf(mp, "mi.accuracy", 0.95)
    config, params = pick_place_setup.from_document(documents.from_mapping(mp), "cascade", False)
    keys = jax.random.split(jax.random.PRNGKey(5), 1)
    dt = float(params.ik.dt_s)
    kin = pick_place_trial.run_trials(config, params, keys, chunk_size=1)
    sim = host_physics.BatchPhysics(physics.physics_config("jaco2", dt), 1)
    t0 = time.perf_counter()
    phys, log = host_stepped.run_pick_place(config, params, keys, sim, joints=True)
    wall = time.perf_counter() - t0
    out = tracking(np.asarray(log.q_rad[0], float), np.asarray(log.qdot_rad_s[0], float), dt)
    out.update(
        arm="jaco2",
        kinematic_time_s=float(kin.time_s[0]),
        physics_time_s=float(phys.time_s[0]),
        physics_completed=bool(phys.completed[0]),
        object_lost=bool(phys.object_lost[0]),
        arm_contact=bool(phys.arm_contact[0]),
        wall_s=wall,
    )
    return out


def wam() -> dict:
    from bcijax.sim import wam_reach
    from bcijax.studies import jaquier_wam

    doc = documents.defaults("wam-reach")
    result, log = jaquier_wam.grid_episode(0, doc)
    n = doc.config["n"]
    states = np.stack(np.divmod(log.states, n), axis=-1).astype(np.int32)
    n_steps = int(result.n_actions)
    goal = np.array(np.divmod(int(result.inferred), n), np.int32)
    model, params = wam_reach.reach_model(), doc.params.reach
    steps = wam_reach.action_steps(params)
    q0 = jnp.asarray(wam_reach.start_configuration(params))
    centre, first = (wam_reach.cell_target_m(params, jnp.asarray(rc)) for rc in ((n // 2, n // 2), states[0]))
    p_from, p_to = wam_reach.episode_moves(
        params, jnp.asarray(states[: n_steps + 1]), n_steps, jnp.asarray(goal)
    )
    p_from, p_to = jnp.concatenate([centre[None], p_from]), jnp.concatenate([first[None], p_to])
    _, log_k, _ = jaquier_wam.arm_moves(model, params, q0, p_from, p_to, steps, "kinematic")
    t0 = time.perf_counter()
    _, log_p, events = jaquier_wam.arm_moves(model, params, q0, p_from, p_to, steps, "mujoco")
    wall = time.perf_counter() - t0
    q = np.asarray(log_p.q_rad, float).reshape(-1, 7)
    # the commands are not in the reach log: the kinematic plant's per-step difference is the command
    qk = np.asarray(log_k.q_rad, float).reshape(-1, 7)
    pointer_k = np.asarray(log_k.p_pointer_m).reshape(-1, 3)
    pointer_p = np.asarray(log_p.p_pointer_m).reshape(-1, 3)
    out = {
        "arm": "wam",
        "pointer_path_difference_worst_m": float(np.linalg.norm(pointer_k - pointer_p, axis=1).max()),
        "pointer_path_difference_rms_m": float(
            np.sqrt(np.mean(np.sum((pointer_k - pointer_p) ** 2, axis=1)))
        ),
        "joint_difference_worst_rad": float(np.abs(qk - q).max()),
        "contact_periods": int(events.contact_periods),
        "touch_periods": int(events.touch_periods),
        "wall_s": wall,
        "control_steps": int(q.shape[0]),
    }
    return out


if __name__ == "__main__":
    import pandas as pd

    rows = [jaco2(), wam()]
    for r in rows:
        print(pd.Series(r).to_string(), "\n")
