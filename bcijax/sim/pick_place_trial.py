"""One closed-loop MI pick-and-place trial (seed 000, section III.C), and batches of them.

Per 16 Hz filter step (the classifier period):

    synthetic user (sees the end effector and the mode) -> intention
    MI user (bcijax.users.mi)                           -> 4-class classifier probabilities
    filter (cascade, or raw argmax "without filters")   -> command (held for the filter period)

then ``control_per_filter`` control steps (64 Hz by default):

    mode machine (bcijax.policies.mode_machine)         -> reference pose (eq. 14)
    set-based IK (bcijax.ik, fast path)                  -> joint velocities
    plant (bcijax.sim.plant)                             -> joint angles

The control period is ``T_c = mi.dt_s / control_per_filter``, and the IK integrates at ``ik.dt_s``:
:func:`trial_params` (and every entry point here) refuses parameters where the two differ
(:data:`PERIOD_SPEC`).

A trial is one ``lax.scan`` of fixed length (``n_filter_steps`` filter periods); after the last task,
or a failed grasp, the machine freezes. It succeeds when every task completes within that time (the
seed's 120 s criterion), no grasp failed and no set-based task (joint limits, table clearance) was
violated by more than ``safety_tol``, as the IK reports them; the failure causes are reported
separately. :func:`run_trials` runs a batch as one vmapped, jitted call per chunk.

:func:`judged_trials` also logs the joint angles and commanded velocities at every control step and
judges them with :mod:`bcijax.sim.arm_check` (MuJoCo C on the whole arm, independent of the IK), a
chunk at a time so that memory stays bounded (a trial's log is ``n_filter_steps * control_per_filter``
steps, 7,680 by default: 0.43 MB in float32).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.batch import map_chunked
from bcijax.errors import InvalidParameter
from bcijax.ik import quaternion
from bcijax.sim import arm_check
from bcijax.sim.pick_place_config import (  # noqa: F401  (the trial's names, as before the split)
    FILTERS,
    N_CLASSES,
    PERIOD_SPEC,
    TrialConfig,
    TrialParams,
    check_trial_params,
    trial_params,
)
from bcijax.sim.pick_place_control import (  # noqa: F401  (the trial's names, as before the split)
    Controller,
    Sample,
    TickAux,
    control,
    controller_init,
    tick_begin,
    tick_end,
    tick_filter,
    tick_sample,
)
from bcijax.sim.pick_place_results import (  # noqa: F401  (the trial's names, as before the split)
    MODE_TIMES,
    JointLog,
    TrialLog,
    TrialResult,
    finish,
    log_table,
)
from bcijax.sim.plant import Plant


def trial(config: TrialConfig, params: TrialParams, key: jax.Array) -> tuple[TrialResult, TrialLog | None]:
    """One closed-loop trial from PRNG ``key`` (2,) uint32: its :class:`TrialResult` and (with
    ``config.log``) its :class:`TrialLog`, one row per filter step. ``params`` must satisfy
    :func:`check_trial_params` (not checked here: this runs under ``jit``)."""
    result, log, _ = _trial(config, params, key, joints=False)
    return result, log


def trial_joints(config: TrialConfig, params: TrialParams, key: jax.Array) -> tuple[TrialResult, JointLog]:
    """:func:`trial`'s result and its :class:`JointLog` (every control step), for the MuJoCo judge."""
    result, _, joints = _trial(config, params, key, joints=True)
    return result, joints


def _object_obs(plant: Plant, plant_state):
    return None if plant.object_pose is None else plant.object_pose(plant_state)[0]


def _trial(config: TrialConfig, params: TrialParams, key: jax.Array, joints: bool):
    plant = config.plant
    dt_c = params.mi.dt_s / config.control_per_filter
    plant0 = plant.init(params.q0_rad)
    ctrl0, k_run = controller_init(config, params, key, plant.position(plant0))
    dtype = ctrl0.minima.dtype

    def inner_step(carry):
        ctrl, plant_state = carry
        q = plant.position(plant_state)
        ctrl, qdot, grip = control(config, params, ctrl, q, _object_obs(plant, plant_state))
        plant_state = plant.step(plant.grip(plant_state, grip), qdot, dt_c)
        return (ctrl, plant_state), (q, qdot)

    def tick(carry, k):
        ctrl, plant_state = carry
        ctrl, aux = tick_begin(config, params, ctrl, plant.position(plant_state), k)
        inner = (ctrl, plant_state)
        if joints:
            inner, (q_c, qdot_c) = jax.lax.scan(
                lambda c, _: inner_step(c), inner, None, length=config.control_per_filter
            )
        else:
            inner = jax.lax.fori_loop(0, config.control_per_filter, lambda _, c: inner_step(c)[0], inner)
        ctrl, plant_state = inner
        ctrl = tick_end(config, params, ctrl)
        carry = (ctrl, plant_state)
        joint_log = JointLog(q_c, qdot_c) if joints else None
        if not config.log:
            return carry, (None, joint_log)
        return carry, (_log_row(ctrl, aux, dtype), joint_log)

    keys = jax.random.split(k_run, config.n_filter_steps)
    (ctrl, plant_state), (log, joint_log) = jax.lax.scan(tick, (ctrl0, plant0), keys)
    if joints:  # (n_filter_steps, control_per_filter, nv) -> one row per control step
        joint_log = jax.tree.map(lambda a: a.reshape(-1, a.shape[-1]), joint_log)
    final_object = None if plant.object_pose is None else plant.object_pose(plant_state)
    result = finish(config, params, ctrl, plant.events(plant_state), final_object)
    return result, log, joint_log


def _log_row(ctrl: Controller, aux: TickAux, dtype) -> TrialLog:
    policy, f_out = ctrl.policy, aux.f_out
    half = jnp.asarray(0.5, dtype)
    return TrialLog(
        time_s=policy.time_s,
        mode=policy.mode,
        phase=policy.phase,
        task=policy.task,
        intention=aux.wanted,
        command=ctrl.command,
        probs=aux.probs,
        y_direction=getattr(f_out, "y_direction", half),
        y_sense=getattr(f_out, "y_sense", half),
        s=policy.s,
        p_des_m=policy.p_des_m,
        quat_des=policy.quat_des,
        p_ee_m=aux.p_ee_m,
        quat_ee=quaternion.from_matrix(aux.R_ee),
        q_rad=aux.q_rad,
        object_m=policy.object_m,
        holding=policy.holding,
    )


@functools.lru_cache(maxsize=16)
def _summary_fn(config: TrialConfig):
    def run(params, key):
        return trial(config, params, key)[0]

    return run


@functools.lru_cache(maxsize=16)
def _trial_jit(config: TrialConfig):
    return jax.jit(functools.partial(trial, config))


def trial_fn(config: TrialConfig):
    """``trial_fn(config)(params, key) -> (result, log)``: the jitted trial (cached per config), with
    ``params`` checked by :func:`check_trial_params` before each call."""
    jitted = _trial_jit(config)

    def run(params: TrialParams, key: jax.Array):
        check_trial_params(config, params)
        return jitted(params, key)

    return run


def run_trials(
    config: TrialConfig,
    params: TrialParams,
    keys: jax.Array,
    chunk_size: int = 500,
    progress: str | None = None,
    per_trial: bool = False,
) -> TrialResult:
    """Summaries of one trial per PRNG key (``keys``: (n, 2)), as NumPy arrays with leading axis n.

    ``params`` is shared by every trial, or (``per_trial``) has a leading axis n on every leaf, e.g. a
    sweep over the user's accuracy in one batch. Shared parameters stay shared (traced, not broadcast),
    so the IK runs the batch in its batch-last layout with the mode-search compaction
    (:mod:`bcijax.ik.native_batch`); per-trial parameters do too, except per-trial spheres. One
    compilation per ``config``, chunk size and form. The batch runs in chunks of ``chunk_size``
    (:func:`bcijax.batch.map_chunked`).
    """
    if config.log:
        raise InvalidParameter("config.log", True, "run_trials returns summaries only: use trial() for a log")
    check_trial_params(config, params)
    if per_trial:
        return map_chunked(_summary_fn(config), params, keys, chunk_size=chunk_size, progress=progress)
    fn = _summary_fn(config)
    return map_chunked(fn, keys, shared=(params,), chunk_size=chunk_size, progress=progress)


@functools.lru_cache(maxsize=16)
def _joints_fn(config: TrialConfig):
    return functools.partial(trial_joints, config)


def judged_trials(
    config: TrialConfig,
    params: TrialParams,
    keys: jax.Array,
    check: arm_check.ArmCheck,
    chunk_size: int = 50,
    progress: str | None = None,
    per_trial: bool = False,
    processes: int = 1,
) -> tuple[TrialResult, arm_check.Margins]:
    """:func:`run_trials` with every trial judged by :func:`bcijax.sim.arm_check.judge` on ``check``
    (MuJoCo C): summaries and the whole-arm margins (leading axis n, NumPy). The trials run ``chunk_size``
    at a time (one compilation per ``config`` and chunk size), their joint logs judged and dropped, in
    ``processes`` spawned processes (1: in this one)."""
    if config.log:
        raise InvalidParameter(
            "config.log", True, "judged_trials returns summaries only: use trial() for a log"
        )
    n = int(np.shape(keys)[0])
    check_trial_params(config, params)
    size = min(chunk_size, n)
    pool = None
    if processes > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn"))
    results, margins = [], []
    try:
        for start in range(0, n, size):
            index = np.arange(start, min(start + size, n))
            if per_trial:
                part = jax.tree.map(lambda a, i=index: a[i], params)
                batch, shared = (part, keys[index]), ()
            else:  # shared parameters stay shared (the IK then runs batch-last, see run_trials)
                batch, shared = (keys[index],), (params,)
            result, joints = map_chunked(
                _joints_fn(config), *batch, shared=shared, chunk_size=size, progress=progress
            )
            results.append(result)
            if pool is None:
                margins.append(arm_check.judge(check, joints.q_rad, joints.qdot_rad_s))
            else:
                margins.append(pool.submit(arm_check.judge, check, joints.q_rad, joints.qdot_rad_s))
        margins = [m if pool is None else m.result() for m in margins]
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    cat = lambda *parts: np.concatenate(parts, axis=0)  # noqa: E731
    return jax.tree.map(cat, *results), arm_check.Margins(*(cat(*f) for f in zip(*margins, strict=True)))
