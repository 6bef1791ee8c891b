"""One closed-loop MI pick-and-place trial (seed 000, section III.C), and batches of them.

Per 16 Hz filter step (the classifier period):

    synthetic user (sees the end effector and the mode) -> intention
    MI user (bcijax.users.mi)                           -> 4-class classifier probabilities
    filter (cascade, or raw argmax "without filters")   -> command (held for the filter period)

then ``control_per_filter`` control steps (64 Hz by default):

    mode machine (bcijax.policies.pick_place)           -> reference pose (eq. 14)
    set-based IK (bcijax.ik, fast path)                  -> joint velocities
    plant (bcijax.sim.plant)                             -> joint angles

A trial is one ``lax.scan`` of fixed length ``max_time_s``; after the last task the machine freezes.
It succeeds when every task completes within ``max_time_s`` (the seed's 120 s criterion) and no
set-based task (joint limits, table clearance) was violated by more than ``safety_tol``; the two
failure causes are reported separately. :func:`run_trials` runs a batch as one vmapped, jitted call
per chunk.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.batch import map_chunked
from bcijax.errors import InvalidParameter
from bcijax.filters import ArgmaxParams, CascadeParams, argmax_filter, cascade_filter
from bcijax.ik import kinematics, quaternion, srmtp
from bcijax.policies import pick_place
from bcijax.sim.plant import KINEMATIC, Plant
from bcijax.users import mi, pick_place_user

N_CLASSES = 4
FILTERS = {"cascade": cascade_filter, "argmax": argmax_filter}


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class TrialConfig:
    """Static structure of a trial (what changes shapes or code paths)."""

    ik: srmtp.IKModel  # the arm, its tool, its set-based tasks and the IK law/solver
    filter: str = "cascade"  # "cascade" (the seed's filters) or "argmax" (without filters)
    control_per_filter: int = 4  # control steps per filter step: 4 x 16 Hz = 64 Hz
    n_filter_steps: int = 1920  # trial length in filter steps: 120 s at 16 Hz
    plant: Plant = KINEMATIC
    safety_tol: float = 2e-3  # m or rad: a set-based task below -safety_tol is a safety failure
    log: bool = False  # also return the per-step log (16 Hz)

    def __post_init__(self):
        if self.filter not in FILTERS:
            raise InvalidParameter("filter", self.filter, f"must be one of {sorted(FILTERS)}")
        for name in ("control_per_filter", "n_filter_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise InvalidParameter(name, value, "must be a positive integer")


class TrialParams(NamedTuple):
    """Everything a trial depends on besides its PRNG key (all traced: sweep any leaf)."""

    mi: mi.MIUserParams  # the classifier output model; mi.dt_s is the filter period
    user: pick_place_user.PickPlaceUserParams
    filter: CascadeParams | ArgmaxParams
    policy: pick_place.PolicyParams
    ik: srmtp.IKParams  # ik.dt_s must be the control period
    tasks: pick_place.TaskSequence
    q0_rad: jax.Array  # (nv,) rad, start configuration
    reset_filter_on_switch: jax.Array  # () bool, restart the filter when the mode changes


class TrialResult(NamedTuple):
    """Summary of one trial."""

    completed: jax.Array  # () bool, every task done within the trial length
    time_s: jax.Array  # () s, completion time (inf if not completed)
    safety_violated: jax.Array  # () bool, a set-based task went below -safety_tol
    min_joint_margin_rad: jax.Array  # () rad, smallest joint-limit margin over the trial
    min_table_clearance_m: jax.Array  # () m, smallest table clearance (minus the required one)
    tasks_done: jax.Array  # () int32
    aborts: jax.Array  # () int32
    switches: jax.Array  # () int32, mode changes
    commands: jax.Array  # () int32, filter steps with a command
    wrong_commands: jax.Array  # () int32, commands different from a non-rest intention


class TrialLog(NamedTuple):
    """Per filter step (16 Hz) log of one trial (leading axis: time)."""

    time_s: jax.Array  # (T,) s
    mode: jax.Array  # (T,) int32, pick_place.Mode
    phase: jax.Array  # (T,) int32, pick_place.Phase
    task: jax.Array  # (T,) int32
    intention: jax.Array  # (T,) int32, Command value or REST
    command: jax.Array  # (T,) int32, filter output, Command value or -1
    probs: jax.Array  # (T, 4) classifier probabilities
    y_direction: jax.Array  # (T,) cascade filter 1 output (0.5 for argmax)
    y_sense: jax.Array  # (T,) cascade filter 2 output (0.5 for argmax)
    s: jax.Array  # (T,) user 1-D segment parameter
    p_des_m: jax.Array  # (T, 3) m, desired end-effector position
    quat_des: jax.Array  # (T, 4) desired orientation (w, x, y, z)
    p_ee_m: jax.Array  # (T, 3) m, actual end-effector position
    quat_ee: jax.Array  # (T, 4) actual orientation (w, x, y, z)
    q_rad: jax.Array  # (T, nv) rad
    object_m: jax.Array  # (T, 3) m, the object's grasp point


def _set_task_minima(model: srmtp.IKModel, sigma: jax.Array) -> jax.Array:
    n_joint = 2 * len(model.limited)
    return jnp.stack([jnp.min(sigma[:n_joint]), jnp.min(sigma[n_joint:])])


def trial(config: TrialConfig, params: TrialParams, key: jax.Array) -> tuple[TrialResult, TrialLog | None]:
    """One trial: its summary and (with ``config.log``) its 16 Hz log."""
    model, plant = config.ik, config.plant
    filt = FILTERS[config.filter]
    dt_c = params.mi.dt_s / config.control_per_filter
    k_init, k_run = jax.random.split(key)
    separation = mi.separation_for_accuracy(params.mi.accuracy, N_CLASSES)

    def pose(q):
        return kinematics.site_pose(model.kin, q, model.tool_site)

    plant0 = plant.init(params.q0_rad)
    p0, _ = pose(plant.position(plant0))
    policy0 = pick_place.init(params.policy, params.tasks, p0, params.tasks.target_m[0])
    dtype = p0.dtype
    carry0 = (
        mi.init(params.mi, k_init, N_CLASSES),
        filt.init(params.filter),
        pick_place_user.init(),
        policy0,
        plant0,
        jnp.full(2, jnp.inf, dtype),  # minima of the joint and the table tasks
        jnp.zeros(2, jnp.int32),  # commands, wrong commands
    )

    def control(inner, command, mode_at_tick):
        policy, plant_state, minima = inner
        q = plant.position(plant_state)
        frame = kinematics.site_jacobian(model.kin, q, model.tool_site)  # shared by the machine and the IK
        p_ee, R_ee, _ = frame
        # a command decided in one mode is not applied after the machine has left that mode
        command = jnp.where(policy.mode == mode_at_tick, command, -1)
        policy = pick_place.step(params.policy, params.tasks, policy, command, p_ee, R_ee, dt_c)
        R_des = quaternion.to_matrix(policy.quat_des)
        out = srmtp.step(model, params.ik, q, policy.p_des_m, R_des, frame)
        minima = jnp.minimum(minima, _set_task_minima(model, out.sigma))
        return (policy, plant.step(plant_state, out.qdot, dt_c), minima)

    def tick(carry, k):
        mi_state, f_state, user, policy, plant_state, minima, counts = carry
        q = plant.position(plant_state)
        p_ee, R_ee = pose(q)
        user, wanted = pick_place_user.intention(params.user, user, params.policy, params.tasks, policy, p_ee)
        mi_state, sample = mi.step(params.mi, mi_state, wanted, k, separation)
        f_state, f_out = filt.step(params.filter, f_state, sample.probs)
        command = f_out.command.astype(jnp.int32)
        issued = command >= 0
        counts = counts + jnp.stack([issued, issued & (wanted >= 0) & (command != wanted)]).astype(jnp.int32)
        inner = (policy, plant_state, minima)
        inner = jax.lax.fori_loop(
            0, config.control_per_filter, lambda _, c: control(c, command, policy.mode), inner
        )
        switched = inner[0].mode != policy.mode
        policy, plant_state, minima = inner
        # evidence accumulated for one mode's commands does not carry into the next mode
        restart = switched & params.reset_filter_on_switch
        fresh = filt.init(params.filter)
        f_state = jax.tree.map(lambda a, b: jnp.where(restart, a, b), fresh, f_state)
        carry = (mi_state, f_state, user, policy, plant_state, minima, counts)
        if not config.log:
            return carry, None
        half = jnp.asarray(0.5, dtype)
        log = TrialLog(
            time_s=policy.time_s,
            mode=policy.mode,
            phase=policy.phase,
            task=policy.task,
            intention=wanted,
            command=command,
            probs=sample.probs,
            y_direction=getattr(f_out, "y_direction", half),
            y_sense=getattr(f_out, "y_sense", half),
            s=policy.s,
            p_des_m=policy.p_des_m,
            quat_des=policy.quat_des,
            p_ee_m=p_ee,
            quat_ee=quaternion.from_matrix(R_ee),
            q_rad=q,
            object_m=policy.object_m,
        )
        return carry, log

    keys = jax.random.split(k_run, config.n_filter_steps)
    final, log = jax.lax.scan(tick, carry0, keys)
    _, _, _, policy, _, minima, counts = final
    violated = jnp.any(minima < -config.safety_tol)
    result = TrialResult(
        completed=policy.done,
        time_s=policy.done_time_s,
        safety_violated=violated,
        min_joint_margin_rad=minima[0],
        min_table_clearance_m=minima[1],
        tasks_done=policy.task,
        aborts=policy.aborts,
        switches=policy.switches,
        commands=counts[0],
        wrong_commands=counts[1],
    )
    return result, log


@functools.lru_cache(maxsize=16)
def _summary_fn(config: TrialConfig):
    def run(params, key):
        return trial(config, params, key)[0]

    return run


@functools.lru_cache(maxsize=16)
def trial_fn(config: TrialConfig):
    """``jit(trial)`` for one config, cached: ``trial_fn(config)(params, key) -> (result, log)``."""
    return jax.jit(functools.partial(trial, config))


def run_trials(
    config: TrialConfig,
    params: TrialParams,
    keys: jax.Array,
    chunk_size: int = 500,
    progress: str | None = None,
) -> TrialResult:
    """Summaries of one trial per PRNG key (``keys``: (n, 2)), as NumPy arrays, in vmapped chunks.

    One compilation per ``config`` and parameter shapes; ``params`` is shared by every trial.
    """
    if config.log:
        raise InvalidParameter("config.log", True, "run_trials returns summaries only: use trial() for a log")
    return map_chunked(_summary_fn(config), keys, shared=(params,), chunk_size=chunk_size, progress=progress)


def log_table(log: TrialLog):
    """A trial log as a pandas DataFrame, one row per filter step (vectors split into columns)."""
    import pandas as pd

    columns = {}
    for name, value in log._asdict().items():
        value = np.asarray(value)
        if value.ndim == 1:
            columns[name] = value
        else:
            for i in range(value.shape[1]):
                columns[f"{name}_{i}"] = value[:, i]
    return pd.DataFrame(columns)
