"""The seed 000 experiment as a ready trial: the Jaco2 table scene, the start, every component's defaults.

:func:`experiment` returns a :class:`~bcijax.sim.pick_place_trial.TrialConfig` and validated
:class:`~bcijax.sim.pick_place_trial.TrialParams` for the ``jaco2_table`` scene: the bottle and the two
ROAs (:mod:`bcijax.papers.gillini`, equal to the scene's sites), the start pose above the table in the
user 2-D orientation (:func:`start_configuration`), the default synthetic users, the seed's filter
cascade (or the raw argmax), and the set-based IK (fast path, recursive law) with the Jaco2's joint
limits and the whole-arm clearance to the table (every moving arm geom, :data:`CLEARANCE_M`).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bcijax.errors import BcijaxError
from bcijax.filters import argmax_params, cascade_params
from bcijax.ik import quaternion, srmtp
from bcijax.papers import gillini
from bcijax.policies import mode_machine
from bcijax.robots import load_model
from bcijax.sim.pick_place_trial import TrialConfig, TrialParams, check_trial_params, trial_params
from bcijax.users import mi_user_params
from bcijax.users import pick_place_intention as intention

#: Kinova's "home" configuration of the j2s7s300 (deg), from which the start configuration is solved.
KINOVA_HOME_DEG = (275.0, 175.0, 0.0, 43.0, 265.0, 257.0, 280.0)
#: (7,) rad: the start configuration, as solved by :func:`start_configuration` for
#: :data:`bcijax.papers.gillini.START_M` (float32; tests/test_pick_place_trial.py solves it again).
START_Q_RAD = (3.0104637, 3.794012, 0.3151383, 0.8283866, 3.5216846, 4.5970125, 4.4628954)
FILTER_HZ = 16.0  # the classifier's rate (docs/mi-filters.md)
CONTROL_HZ = 64.0  # the control rate: 4 control steps per filter step
#: m, surface distance every arm geom keeps from the table (the hand's capsule is 0.05 m above the table
#: when the grasp site is at the bottle's grasp point, 0.1 m high, in the user 2-D orientation)
CLEARANCE_M = 0.02
#: not IK obstacles: the bottle is grasped and carried, while the IK's obstacles are static (the scene's
#: bottle geom stays at its start pose, where the hand must go to grasp it)
IK_EXCLUDE = ("bottle",)


def scene_points() -> dict[str, np.ndarray]:
    """(3,) m each: the bottle's grasp point and the two ROA centres (at the grasp point's height), read
    from the ``jaco2_table`` scene file."""
    model = load_model("jaco2_table")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)

    def site(name):
        return data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)].copy()

    bottle = site("bottle_grasp")
    return {
        "bottle_m": bottle,
        "roa1_m": np.array([*site("roa1")[:2], bottle[2]]),
        "roa2_m": np.array([*site("roa2")[:2], bottle[2]]),
    }


@functools.lru_cache(maxsize=4)
def ik_model(law: str = "recursive") -> srmtp.IKModel:
    """The IK model of the Jaco2 on the table: tool site ``grasp``, whole-arm clearance to the table (the
    bottle excluded, :data:`IK_EXCLUDE`), Cholesky fast path."""
    return srmtp.ik_model(load_model("jaco2_table"), "grasp", law=law, exclude=IK_EXCLUDE, solver="cholesky")


def _ik_params(dtype=jnp.float32) -> srmtp.IKParams:
    return srmtp.ik_params(clearance_m=CLEARANCE_M, dt_s=1 / CONTROL_HZ, dtype=dtype)


@functools.lru_cache(maxsize=4)
def start_configuration(
    start_m: tuple[float, float, float] = gillini.START_M, candidates: int = 256
) -> np.ndarray:
    """(7,) rad: joint angles with the grasp site at ``start_m`` (m) in the user 2-D orientation.

    Solved by the IK itself: ``candidates`` closed-loop runs (10 s each) from fixed pseudo-random
    configurations; of those that converge (1e-4 m, 1e-3) inside every set-based task, the one closest
    to Kinova's home :data:`KINOVA_HOME_DEG` (joint distance modulo 2 pi). Raises
    :class:`~bcijax.errors.BcijaxError` if none converges.
    """
    model = ik_model()
    params = _ik_params()
    R = quaternion.to_matrix(jnp.asarray(gillini.quaternion("user_2d"), jnp.float32))
    p_t = jnp.asarray(start_m, jnp.float32)
    lower = np.array(
        [0.0 if i not in model.limited else model.lower[model.limited.index(i)] for i in range(7)]
    )
    upper = np.array(
        [2 * np.pi if i not in model.limited else model.upper[model.limited.index(i)] for i in range(7)]
    )
    rng = np.random.default_rng(0)
    q0 = jnp.asarray(rng.uniform(lower + 0.2, upper - 0.2, (candidates, 7)), jnp.float32)

    def solve(q):
        q_end, log = srmtp.rollout(model, params, q, p_t, R, round(10 * CONTROL_HZ))
        return q_end, log.pos_error_m[-1], log.ori_error[-1], jnp.min(log.sigma)

    q_end, pos, ori, sigma = (np.asarray(a) for a in jax.jit(jax.vmap(solve))(q0))
    ok = (pos < 1e-4) & (ori < 1e-3) & (sigma > 0)
    if not ok.any():
        raise BcijaxError(f"no IK run reached the start pose {start_m} (best error {pos.min():.2e} m)")
    home = np.deg2rad(KINOVA_HOME_DEG)
    wrapped = np.angle(np.exp(1j * (q_end - home)))
    best = np.flatnonzero(ok)[np.argmin(np.linalg.norm(wrapped[ok], axis=1))]
    return q_end[best]


def experiment(
    filter: str = "cascade",
    accuracy: float = gillini.USER_ACCURACY,
    max_time_s: float = gillini.TIME_LIMIT_S,
    law: str = "recursive",
    log: bool = False,
    dtype=jnp.float32,
) -> tuple[TrialConfig, TrialParams]:
    """The seed's experiment with every default.

    Args:
        filter: "cascade" (with filters) or "argmax" (without filters).
        accuracy: the MI user's 4-class accuracy.
        max_time_s: s, the trial length (rounded to filter periods).
        law: the IK law ("recursive" or "srmtp").
        log: also return the per-step log from :func:`~bcijax.sim.pick_place_trial.trial`.
    Returns:
        ``(config, params)``.
    """
    config = TrialConfig(
        ik=ik_model(law),
        filter=filter,
        control_per_filter=round(CONTROL_HZ / FILTER_HZ),
        n_filter_steps=round(max_time_s * FILTER_HZ),
        log=log,
    )
    filter_params = cascade_params(dtype=dtype) if filter == "cascade" else argmax_params(dtype=dtype)
    params = trial_params(
        config,
        mi=mi_user_params(4, accuracy=accuracy, dt_s=1 / FILTER_HZ, dtype=dtype),
        user=intention.pick_place_user_params(dtype=dtype),
        filter=filter_params,
        policy=mode_machine.policy_params(travel_z_m=gillini.START_M[2], dtype=dtype),
        ik=_ik_params(dtype),
        tasks=mode_machine.pick_and_place_tasks(dtype=dtype),
        q0_rad=np.asarray(START_Q_RAD, np.float32),
        object_m=gillini.BOTTLE_M,
        reset_filter_on_switch=True,
    )
    return config, params


def from_document(doc, filter: str | None = None, log: bool = False) -> tuple[TrialConfig, TrialParams]:
    """``(config, params)`` of a ``pick-place`` :class:`~bcijax.documents.Document`, validated.

    ``filter`` overrides the document's ``config.filter`` ("cascade" or "argmax": the document holds
    both filters' parameters).
    """
    c, p = doc.config, doc.params
    filter = c["filter"] if filter is None else filter
    config = TrialConfig(
        ik=ik_model(c["law"]),
        filter=filter,
        control_per_filter=c["control_per_filter"],
        n_filter_steps=c["n_filter_steps"],
        log=log,
    )
    params = trial_params_of(p, filter)
    check_trial_params(config, params)
    return config, params


def trial_params_of(p, filter: str) -> TrialParams:
    """The :class:`TrialParams` of a ``pick-place`` document's params (:class:`~bcijax.documents.
    PickPlaceParams`) with its ``filter`` ("cascade" or "argmax"): a restructuring only, so it also
    runs traced, on a batch of points (validate with :func:`check_trial_params` outside ``jit``)."""
    return TrialParams(
        mi=p.mi,
        user=p.user,
        filter=p.cascade if filter == "cascade" else p.argmax,
        policy=p.policy,
        ik=p.ik,
        tasks=p.tasks,
        q0_rad=p.start.q0_rad,
        object_m=p.start.object_m,
        reset_filter_on_switch=p.start.reset_filter_on_switch,
    )
