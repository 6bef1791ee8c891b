"""Registered trial functions for sweeps and tuning: one synthetic trial -> a row of scalar metrics.

An :class:`Objective` names the parameter-file kind it takes and ``build(base) -> trial``, where
``trial(params, key) -> {metric: () array}`` is a pure function of one point's params pytree (the
kind's, e.g. :class:`~bcijax.documents.ErrPParams`) and one PRNG key, written for one trial. The static
structure (grid size, filter choice, trial length) comes from the base document's ``config`` and is the
same for every point. The sweep runner vmaps and jits it (:mod:`bcijax.sweeps.runner`). An objective
declares its metrics that are times censored at a limit (:class:`Censored`): the per-point table
reports their Kaplan-Meier median and restricted mean besides the means.

- ``filter-stats``: the seed's 4-class protocol with rest
  (:data:`bcijax.protocols.GILLINI_SEQUENCE_WITH_REST`) through the raw argmax, exponential
  smoothing and the cascade (:mod:`bcijax.sim.filter_trials`);
  metrics ``FILTER.FIELD`` of :class:`~bcijax.metrics.CommandMetrics`.
- ``errp-episode``: one online ErrP episode (seed 001, Algorithm 2) from a start to a goal drawn
  uniformly from the key (start != goal); metrics converged, success, wrong_goal, n_actions (max_actions
  where not converged: censored), p_max.
- ``pick-place``: one closed-loop pick and place on the kinematic Jaco2 (:mod:`bcijax.sim.pick_place_trial`,
  the IK's own safety report, not the MuJoCo judge); metrics failed (not completed, a failed grasp, a
  set task violated, or with physics an arm contact or a lost bottle), completed, time_s (completion
  time; NaN if not completed), time_capped_s (the trial length where not completed: right-censored),
  failed_grasp, safety_violated, aborts, commands, wrong_commands, arm_contact, object_lost, switches
  (mode changes), and the time spent in each control mode until the run ended (user_2d_s, robot_s,
  user_1d_s).
  ``pick-place-mujoco`` is the same trial on MuJoCo C physics, host-stepped a chunk at a time
  (:mod:`bcijax.sim.host_stepped`); ``pick-place-mjx`` on MJX physics in the graph
  (:mod:`bcijax.sim.mjx_plant`).
- ``ik-reach``: one closed-loop IK run (:func:`bcijax.ik.srmtp.rollout`, 250 steps) on the Jaco2 table
  scene from the pick-and-place start to a random target over or below the table (uniform in
  :data:`IK_TARGET_BOX_M`, random orientation); metrics final_error_m, min_joint_margin_rad,
  min_clearance_m (the IK's set-task values: < 0 is a violation), violated, invalid_steps.
- ``errp-table2``: one online ErrP run of the seed's Table 2 protocol, its target drawn from the key
  (two fixed targets from (4;2), self-chosen ones from the centre) (:mod:`bcijax.sweeps.errp_protocol`);
  metrics condition, goal, start, converged, success, wrong_goal, n_actions (censored), the online
  accuracies' counts correct_actions, correct_hits, error_actions, error_hits, and decoder_tpr, decoder_tnr.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax import documents, paramfile

Trial = Callable[[Any, jax.Array], dict[str, jax.Array]]
#: m, where the ik-reach targets fall (Jaco2 base frame; the table top is at z = 0)
IK_TARGET_BOX_M = ((-0.8, -0.6, -0.15), (0.0, 0.6, 0.5))
IK_STEPS = 250


class Censored(NamedTuple):
    """A time to an event, right-censored at a limit, that an objective's metrics carry: ``time`` holds
    the event's time where ``event`` is 1, and the limit where it is 0 (the trial ended first). The
    per-point table reports its Kaplan-Meier median and its restricted mean up to the limit, with 95%
    CIs, in the columns ``NAME.km_median`` and ``NAME.restricted_mean`` (each with ``.lo``, ``.hi``:
    :func:`bcijax.sweeps.runner.censored_columns`)."""

    name: str  # the columns' prefix in the per-point table
    time: str  # the metric with the event time, or the limit where censored (its unit: s, actions)
    event: str  # the metric that is 1 where the event happened, 0 where censored
    limit: Callable[[documents.Document], float]  # the censoring limit, from the base document


def trial_length_s(base: documents.Document) -> float:
    """s, a pick-place trial's length: ``config.n_filter_steps`` filter periods ``mi.dt_s``, multiplied
    in the document's dtype as the trial does (``time_capped_s`` of a run not completed)."""
    dt = np.asarray(base.params.mi.dt_s)
    return float(dt * dt.dtype.type(base.config["n_filter_steps"]))


#: The largest chunk (trials per compiled call) of the ``pick-place`` objective in the studies that tune
#: or calibrate on it (``tune-cascade``, ``gillini-table1-calibrated``): each makes a generation one
#: chunk, at most this, and at their default sizes both run chunks of 24 (one compiled program per
#: filter, shared through the compilation cache). 48 runs the cheapest trials of the sizes measured
#: (``benchmarks/bench_chunk.py``, one core: 205 ms a trial in chunks of 16, 152 ms in chunks of 48;
#: both cores: 127, 87 and 115 ms in chunks of 16, 48 and 128).
PICK_PLACE_CHUNK = 48

#: the pick-place objectives' completion time: censored at the trial length where not completed
PICK_PLACE_CENSORED = (Censored("time_s", "time_capped_s", "completed", trial_length_s),)


def _max_actions(base: documents.Document) -> float:
    """actions, an ErrP episode's cap (``config.max_actions``: ``n_actions`` of one not converged)."""
    return float(base.config["max_actions"])


#: the errp-episode objective's actions to convergence: censored at max_actions where not converged
ERRP_CENSORED = (Censored("n_actions", "n_actions", "converged", _max_actions),)


class Objective(NamedTuple):
    """A registered trial function."""

    name: str
    description: str
    kind: str  # the documents kind its params come from
    build: Callable[[documents.Document], Trial]
    fixed: tuple[str, ...] = ()  # leaves its protocol fixes at build time: a sweep may not vary them
    batched: bool = False  # build() returns a function of a whole chunk (params (C, ...), keys (C, 2)),
    # run as is (host-stepped physics), instead of a one-trial function the runner jits and vmaps
    censored: tuple[Censored, ...] = ()  # its metrics that are times censored at a limit


def _filter_stats(base: documents.Document) -> Trial:
    from bcijax.protocols import GILLINI_SEQUENCE_WITH_REST, count_segments, intentions_from_segments
    from bcijax.sim.filter_trials import filter_trial_metrics

    intentions = np.asarray(intentions_from_segments(GILLINI_SEQUENCE_WITH_REST))
    segments = count_segments(intentions)
    intentions = jnp.asarray(intentions)

    def trial(params, key):
        m = filter_trial_metrics(params, intentions, key, max_segments=segments)
        return {
            f"{name}.{field}": value
            for name in ("argmax", "smoothing", "cascade")
            for field, value in getattr(m, name)._asdict().items()
        }

    return trial


def _errp_episode(base: documents.Document) -> Trial:
    from bcijax.sim import errp as ee

    c = base.config
    config = ee.EpisodeConfig(
        n=c["n"], max_actions=c["max_actions"], strategy=c["strategy"], labelling=c["labelling"]
    )
    cells = c["n"] * c["n"]

    def trial(params, key):
        k_goal, k_start, k_run = jax.random.split(key, 3)
        goal = jax.random.randint(k_goal, (), 0, cells)
        start = (goal + jax.random.randint(k_start, (), 1, cells)) % cells
        tabs = ee.tables(config, params.inference)
        r, _ = ee.online_episode(config, params.inference, params.user, tabs, goal, start, k_run)
        return {
            "converged": r.converged,
            "success": r.success,
            "wrong_goal": r.converged & ~r.success,
            "n_actions": r.n_actions,
            "p_max": r.p_max,
        }

    return trial


def _pick_place_metrics(r, dt_s, n_filter_steps: int) -> dict:
    """The pick-place metrics of a :class:`~bcijax.sim.pick_place_trial.TrialResult` (one or a batch)."""
    ok = r.completed & ~r.failed_grasp & ~r.safety_violated & ~r.object_lost
    return {
        "failed": ~ok,
        "completed": r.completed,
        "time_s": jnp.where(r.completed, r.time_s, jnp.nan),
        "time_capped_s": jnp.where(r.completed, r.time_s, dt_s * n_filter_steps),
        "failed_grasp": r.failed_grasp,
        "safety_violated": r.safety_violated,
        "aborts": r.aborts,
        "commands": r.commands,
        "wrong_commands": r.wrong_commands,
        "arm_contact": r.arm_contact,
        "object_lost": r.object_lost,
        "switches": r.switches,
        "user_2d_s": r.user_2d_s,
        "robot_s": r.robot_s,
        "user_1d_s": r.user_1d_s,
    }


def _pick_place_on(plant: str) -> Callable[[documents.Document], Trial]:
    """The ``pick-place`` trial on ``plant``: "kinematic" or "mjx" (in the graph), "mujoco" (a chunk
    host-stepped on MuJoCo C, :func:`bcijax.sim.host_stepped.run_pick_place`)."""

    def build(base: documents.Document) -> Trial:
        import dataclasses

        from bcijax.sim import pick_place_setup, pick_place_trial

        config, tp0 = pick_place_setup.from_document(base)
        if plant != "kinematic":
            from bcijax.sim import physics

            physics_config = physics.physics_config("jaco2", float(tp0.ik.dt_s))
        if plant == "mjx":
            from bcijax.sim.mjx_plant import mjx_plant

            config = dataclasses.replace(config, plant=mjx_plant(physics_config))
        if plant == "mujoco":
            from bcijax.sim import host_physics, host_stepped

            plants = {}

            def chunk(params, keys):
                tp = jax.vmap(lambda p: pick_place_setup.trial_params_of(p, config.filter))(params)
                n = int(keys.shape[0])
                if n not in plants:
                    plants[n] = host_physics.BatchPhysics(physics_config, n)
                r = host_stepped.run_pick_place(config, tp, keys, plants[n], per_trial=True)
                return _pick_place_metrics(r, np.asarray(params.mi.dt_s), config.n_filter_steps)

            return chunk

        def trial(params, key):
            tp = pick_place_setup.trial_params_of(params, config.filter)
            r, _ = pick_place_trial.trial(config, tp, key)
            return _pick_place_metrics(r, params.mi.dt_s, config.n_filter_steps)

        return trial

    return build


@functools.lru_cache(maxsize=4)
def _ik_model(law: str, solver: str):
    from bcijax.ik import srmtp
    from bcijax.robots import load_model
    from bcijax.sim import pick_place_setup

    return srmtp.ik_model(
        load_model("jaco2_table"), "grasp", law=law, exclude=pick_place_setup.IK_EXCLUDE, solver=solver
    )


def _ik_reach(base: documents.Document) -> Trial:
    from bcijax.ik import quaternion, srmtp
    from bcijax.ik.tasks import task_layout
    from bcijax.sim import pick_place_setup

    model = _ik_model(base.config["law"], base.config["solver"])
    q0 = jnp.asarray(pick_place_setup.START_Q_RAD)
    lo, hi = (jnp.asarray(b) for b in IK_TARGET_BOX_M)

    def trial(params, key):
        ik = params.ik
        k_p, k_r = jax.random.split(key)
        p_t = (lo + jax.random.uniform(k_p, (3,)) * (hi - lo)).astype(ik.dt_s.dtype)
        quat = jax.random.normal(k_r, (4,), ik.dt_s.dtype)
        R_t = quaternion.to_matrix(quat / jnp.linalg.norm(quat))
        _, log = srmtp.rollout(model, ik, q0.astype(ik.dt_s.dtype), p_t, R_t, IK_STEPS)
        layout = task_layout(model, ik.sphere_radii_m.shape[-1])
        joints = jnp.min(log.sigma[:, layout.joints], initial=jnp.inf)
        cartesian = jnp.min(log.sigma[:, layout.cartesian], initial=jnp.inf)
        return {
            "final_error_m": log.pos_error_m[-1],
            "min_joint_margin_rad": joints,
            "min_clearance_m": cartesian,
            "violated": (joints < -1e-3) | (cartesian < -1e-3),
            "invalid_steps": jnp.sum(log.invalid),
        }

    return trial


def _errp_table2(base: documents.Document) -> Trial:
    from bcijax.sweeps import errp_protocol

    return errp_protocol.build(base)


OBJECTIVES: dict[str, Objective] = {
    o.name: o
    for o in (
        Objective(
            "filter-stats",
            "filter command metrics over the seed's 4-class protocol",
            "filters",
            _filter_stats,
            fixed=("user.dt_s",),  # the protocol's intention sequence is built at 16 Hz
        ),
        Objective(
            "errp-episode",
            "one online ErrP episode, random start and goal",
            "errp",
            _errp_episode,
            censored=ERRP_CENSORED,
        ),
        Objective(
            "pick-place",
            "one closed-loop MI pick and place (kinematic Jaco2)",
            "pick-place",
            _pick_place_on("kinematic"),
            fixed=("mi.dt_s", "ik.dt_s"),  # the trial's periods: config.control_per_filter, n_filter_steps
            censored=PICK_PLACE_CENSORED,
        ),
        Objective(
            "pick-place-mujoco",
            "pick-place with MuJoCo C physics, host-stepped (the chunk is one batch of simulations)",
            "pick-place",
            _pick_place_on("mujoco"),
            fixed=("mi.dt_s", "ik.dt_s"),  # also the physics scene's timestep
            batched=True,
            censored=PICK_PLACE_CENSORED,
        ),
        Objective(
            "pick-place-mjx",
            "pick-place with MJX physics in the graph (GPU; slow on a CPU)",
            "pick-place",
            _pick_place_on("mjx"),
            fixed=("mi.dt_s", "ik.dt_s"),
            censored=PICK_PLACE_CENSORED,
        ),
        Objective(
            "ik-reach", "one closed-loop IK run to a random target over or below the table", "ik", _ik_reach
        ),
        Objective(
            "errp-table2",
            "one online ErrP run of the seed's Table 2 protocol, with the online accuracies' counts",
            "errp",
            _errp_table2,
            censored=ERRP_CENSORED,
        ),
    )
}


def get(name: object, file: str = "<spec>") -> Objective:
    """The objective called ``name`` (:class:`~bcijax.paramfile.ParamFileError` otherwise)."""
    if name not in OBJECTIVES:
        raise paramfile.ParamFileError(
            file, "objective", name, f"unknown objective; registered: {', '.join(OBJECTIVES)}"
        )
    return OBJECTIVES[name]
