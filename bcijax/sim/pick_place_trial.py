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
from bcijax.ik.tasks import task_layout
from bcijax.params import Integer, ParamSpec, Real, Rule
from bcijax.policies import mode_machine
from bcijax.sim import arm_check
from bcijax.sim.plant import KINEMATIC, Plant
from bcijax.users import mi
from bcijax.users import pick_place_intention as intention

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
    place_tol_m: float = 0.06  # m, physics: a placed object within this of the target (the ROA radius)
    upright_tol_rad: float = 0.35  # rad, physics: a placed object tilted by more has fallen over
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
    user: intention.PickPlaceUserParams
    filter: CascadeParams | ArgmaxParams
    policy: mode_machine.PolicyParams
    ik: srmtp.IKParams  # ik.dt_s is the control period, mi.dt_s / control_per_filter (PERIOD_SPEC)
    tasks: mode_machine.TaskSequence
    q0_rad: jax.Array  # (nv,) rad, start configuration
    object_m: jax.Array  # (3,) m, where the object's grasp point is at the start (base frame)
    reset_filter_on_switch: jax.Array  # () bool, restart the filter when the mode changes


class _Periods(NamedTuple):
    """The periods a trial's components must agree on (a view of TrialConfig and TrialParams)."""

    mi_dt_s: jax.Array  # () s, the classifier (filter) period
    ik_dt_s: jax.Array  # () s, the IK's integration period
    control_per_filter: jax.Array  # () int, control steps per filter step (TrialConfig)


#: The cross-field rule on the trial's periods.
PERIOD_SPEC = ParamSpec(
    _Periods,
    {
        "mi_dt_s": Real(0.0, lo_open=True),
        "ik_dt_s": Real(0.0, lo_open=True),
        "control_per_filter": Integer(1),
    },
    rules=[
        Rule(
            ("mi_dt_s", "ik_dt_s", "control_per_filter"),
            lambda f, c, n: np.abs(f - n * c) <= 1e-6 * f,
            "ik.dt_s must equal the control period mi.dt_s / control_per_filter (relative tolerance 1e-6)",
        )
    ],
)


def check_trial_params(config: TrialConfig, params: TrialParams) -> None:
    """Raise :class:`~bcijax.errors.InvalidParameter` if ``params`` do not fit ``config``.

    Rules: :data:`PERIOD_SPEC` (``ik.dt_s = mi.dt_s / control_per_filter``, elementwise over batch
    axes); ``q0_rad`` has one angle per joint of ``config.ik``; ``object_m`` is a 3-vector.
    Needs concrete values (call it outside ``jit``).
    """
    PERIOD_SPEC.build(
        {
            "mi_dt_s": np.asarray(params.mi.dt_s, np.float64),
            "ik_dt_s": np.asarray(params.ik.dt_s, np.float64),
            "control_per_filter": config.control_per_filter,
        }
    )
    nv = len(config.ik.vmax)
    if np.shape(params.q0_rad)[-1:] != (nv,):
        raise InvalidParameter("q0_rad", np.shape(params.q0_rad), f"must end with one angle per joint ({nv})")
    if np.shape(params.object_m)[-1:] != (3,):
        raise InvalidParameter("object_m", np.shape(params.object_m), "must be a 3-vector (m, base frame)")


def trial_params(
    config: TrialConfig,
    *,
    mi: mi.MIUserParams,
    user: intention.PickPlaceUserParams,
    filter: CascadeParams | ArgmaxParams,
    policy: mode_machine.PolicyParams,
    ik: srmtp.IKParams,
    tasks: mode_machine.TaskSequence,
    q0_rad,
    object_m=None,
    reset_filter_on_switch: bool = True,
) -> TrialParams:
    """Validated :class:`TrialParams` for ``config`` (:func:`check_trial_params`).

    ``object_m`` defaults to the first task's target (the object is where the first grasp expects it).
    """
    dtype = policy.v_des_m_s.dtype
    params = TrialParams(
        mi=mi,
        user=user,
        filter=filter,
        policy=policy,
        ik=ik,
        tasks=tasks,
        q0_rad=jnp.asarray(q0_rad, dtype),
        object_m=jnp.asarray(tasks.target_m[0] if object_m is None else object_m, dtype),
        reset_filter_on_switch=jnp.asarray(reset_filter_on_switch, bool),
    )
    check_trial_params(config, params)
    return params


class TrialResult(NamedTuple):
    """Summary of one trial."""

    completed: jax.Array  # () bool, every task done within the trial length
    time_s: jax.Array  # () s, completion time (inf if not completed)
    failed_grasp: jax.Array  # () bool, a grasp closed outside the tolerances (the run stopped there)
    safety_violated: jax.Array  # () bool, a set-based task went below -safety_tol
    min_joint_margin_rad: jax.Array  # () rad, smallest joint-limit margin over the trial
    min_table_clearance_m: jax.Array  # () m, smallest table clearance (minus the required one)
    tasks_done: jax.Array  # () int32
    aborts: jax.Array  # () int32
    switches: jax.Array  # () int32, mode changes
    commands: jax.Array  # () int32, filter steps with a command
    wrong_commands: jax.Array  # () int32, commands different from a non-rest intention
    arm_contact: jax.Array  # () bool, the arm touched an obstacle (physics plants; also safety_violated)
    object_lost: jax.Array  # () bool, the object slipped, or was not left standing at its target (physics)
    user_2d_s: jax.Array  # () s, time in user 2-D control until the run ended (done, failed grasp, limit)
    robot_s: jax.Array  # () s, time in robot control until then
    user_1d_s: jax.Array  # () s, time in user 1-D control until then


#: TrialResult's time per control mode, in mode_machine.Mode order.
MODE_TIMES = ("user_2d_s", "robot_s", "user_1d_s")


class TrialLog(NamedTuple):
    """Per filter step (16 Hz) log of one trial (leading axis: time)."""

    time_s: jax.Array  # (T,) s
    mode: jax.Array  # (T,) int32, mode_machine.Mode
    phase: jax.Array  # (T,) int32, mode_machine.Phase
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
    holding: jax.Array  # (T,) bool, the gripper holds the object


class JointLog(NamedTuple):
    """One trial's joints at every control step (leading axis: n_filter_steps x control_per_filter)."""

    q_rad: jax.Array  # (T_c, nv) rad, joint angles at the start of each control step
    qdot_rad_s: jax.Array  # (T_c, nv) rad/s, the commanded joint velocities of that step


def _set_task_minima(model: srmtp.IKModel, params: srmtp.IKParams, sigma: jax.Array) -> jax.Array:
    """The smallest joint-limit task and the smallest other set task (clearance, spheres, box), by the
    task layout; inf where there is none."""
    layout = task_layout(model, params.sphere_radii_m.shape[-1])
    joints, rest = sigma[layout.joints], sigma[layout.cartesian]
    inf = jnp.asarray(jnp.inf, sigma.dtype)
    return jnp.stack([jnp.min(joints, initial=inf), jnp.min(rest, initial=inf)])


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


class Controller(NamedTuple):
    """Everything a trial carries besides the plant: the jitted control step's state (one trial)."""

    mi: mi.MIUserState
    filter: object  # the filter's state (cascade or argmax)
    user: intention.PickPlaceUserState
    policy: mode_machine.PolicyState
    minima: jax.Array  # (2,) minima of the joint and the table tasks
    counts: jax.Array  # (5,) int32, commands, wrong commands, filter periods in each Mode (run not over)
    command: jax.Array  # () int32, this filter period's command (-1: none)
    mode_at_tick: jax.Array  # () int32, the machine's mode when the filter period began


class TickAux(NamedTuple):
    """What :func:`tick_begin` saw, for the log."""

    p_ee_m: jax.Array
    R_ee: jax.Array
    q_rad: jax.Array
    wanted: jax.Array
    probs: jax.Array
    f_out: object


def controller_init(config: TrialConfig, params: TrialParams, key: jax.Array, q0_rad: jax.Array):
    """The :class:`Controller` at the start of a trial with the arm at ``q0_rad`` and the (2, 2) keys
    ``(k_init, k_run)`` split from ``key``: returns ``(controller, k_run)``; the filter period ``i``
    uses ``jax.random.split(k_run, n_filter_steps)[i]``."""
    model = config.ik
    filt = FILTERS[config.filter]
    k_init, k_run = jax.random.split(key)
    p0, _ = kinematics.site_pose(model.kin, q0_rad, model.tool_site)
    dtype = p0.dtype
    policy0 = mode_machine.init(params.policy, params.tasks, p0, params.object_m)
    ctrl = Controller(
        mi=mi.init(params.mi, k_init, N_CLASSES),
        filter=filt.init(params.filter),
        user=intention.init(),
        policy=policy0,
        minima=jnp.full(2, jnp.inf, dtype),
        counts=jnp.zeros(2 + len(mode_machine.Mode), jnp.int32),
        command=jnp.asarray(-1, jnp.int32),
        mode_at_tick=policy0.mode,
    )
    return ctrl, k_run


class Sample(NamedTuple):
    """What the user and the classifier produced at the start of a filter period (:func:`tick_sample`)."""

    p_ee_m: jax.Array  # (3,) m, the end effector the user saw
    R_ee: jax.Array  # (3, 3)
    q_rad: jax.Array  # (nv,) rad
    wanted: jax.Array  # () int32, the user's intention (Command value, or -1: rest)
    probs: jax.Array  # (4,) the classifier's output


def tick_sample(config: TrialConfig, params: TrialParams, ctrl: Controller, q: jax.Array, key: jax.Array):
    """The synthetic side of a filter period's start: the user sees the end effector at ``q`` and the
    classifier emits a sample (PRNG ``key``). Returns ``(controller, sample)``. On the robot the
    classifier stream replaces this (:func:`tick_filter` takes its sample)."""
    model = config.ik
    separation = mi.separation_for_accuracy(params.mi.accuracy, N_CLASSES)
    p_ee, R_ee = kinematics.site_pose(model.kin, q, model.tool_site)
    user, wanted = intention.intention(params.user, ctrl.user, params.policy, params.tasks, ctrl.policy, p_ee)
    mi_state, sample = mi.step(params.mi, ctrl.mi, wanted, key, separation)
    return ctrl._replace(mi=mi_state, user=user), Sample(p_ee, R_ee, q, wanted, sample.probs)


def tick_filter(
    config: TrialConfig, params: TrialParams, ctrl: Controller, probs: jax.Array, wanted: jax.Array
):
    """The device's side of a filter period's start: the filter decides this period's command from the
    classifier's ``probs`` (4,) (a sample that is not a probability vector gives no command, as inside
    every filter); ``wanted`` (the intention, -1 when unknown, as on the robot) only counts wrong
    commands. Returns ``(controller, filter output)``."""
    filt = FILTERS[config.filter]
    f_state, f_out = filt.step(params.filter, ctrl.filter, probs)
    command = f_out.command.astype(jnp.int32)
    issued = command >= 0
    running = ~(ctrl.policy.done | ctrl.policy.grasp_failed)
    in_mode = [running & (ctrl.policy.mode == int(m)) for m in mode_machine.Mode]
    counts = ctrl.counts + jnp.stack([issued, issued & (wanted >= 0) & (command != wanted), *in_mode]).astype(
        jnp.int32
    )
    ctrl = ctrl._replace(filter=f_state, counts=counts, command=command, mode_at_tick=ctrl.policy.mode)
    return ctrl, f_out


def tick_begin(config: TrialConfig, params: TrialParams, ctrl: Controller, q: jax.Array, key: jax.Array):
    """The start of a filter period: :func:`tick_sample` then :func:`tick_filter`. Returns
    ``(controller, aux)``."""
    ctrl, sample = tick_sample(config, params, ctrl, q, key)
    ctrl, f_out = tick_filter(config, params, ctrl, sample.probs, sample.wanted)
    return ctrl, TickAux(*sample, f_out)


def control(config: TrialConfig, params: TrialParams, ctrl: Controller, q: jax.Array, object_m=None):
    """One control period: the mode machine and the IK at the measured joints ``q`` (and, from a
    physics plant, the measured object position ``object_m`` (3,) m; NaN or None: none). Returns
    ``(controller, qdot, grip)``: the joint-velocity command (nv,) rad/s and the gripper command (()
    bool, closed)."""
    model = config.ik
    dt_c = params.mi.dt_s / config.control_per_filter
    policy = ctrl.policy
    if object_m is not None:  # the physical object (NaN: the plant has none), not the machine's idea of it
        measured = jnp.asarray(object_m, policy.object_m.dtype)
        policy = policy._replace(object_m=jnp.where(jnp.isnan(measured), policy.object_m, measured))
    frame = kinematics.site_jacobian(model.kin, q, model.tool_site)  # shared by the machine and the IK
    p_ee, R_ee, _ = frame
    # a command decided in one mode is not applied after the machine has left that mode
    command = jnp.where(policy.mode == ctrl.mode_at_tick, ctrl.command, -1)
    policy = mode_machine.step(params.policy, params.tasks, policy, command, p_ee, R_ee, dt_c)
    R_des = quaternion.to_matrix(policy.quat_des)
    out = srmtp.step(model, params.ik, q, policy.p_des_m, R_des, frame)
    minima = jnp.minimum(ctrl.minima, _set_task_minima(model, params.ik, out.sigma))
    return ctrl._replace(policy=policy, minima=minima), out.qdot, policy.holding


def tick_end(config: TrialConfig, params: TrialParams, ctrl: Controller) -> Controller:
    """The end of a filter period: evidence accumulated for one mode's commands does not carry into
    the next mode (the filter restarts when the machine switched during the period)."""
    filt = FILTERS[config.filter]
    restart = (ctrl.policy.mode != ctrl.mode_at_tick) & params.reset_filter_on_switch
    fresh = filt.init(params.filter)
    return ctrl._replace(filter=jax.tree.map(lambda a, b: jnp.where(restart, a, b), fresh, ctrl.filter))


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


def finish(
    config: TrialConfig, params: TrialParams, ctrl: Controller, events, final_object=None
) -> TrialResult:
    """The :class:`TrialResult` of a trial's final controller, the plant's :class:`PlantEvents` and
    (from a physics plant) the object's final pose ``(p (3,) m, quat (4,))``.

    With a physics plant, a control period with a contact between an arm geom and an obstacle is a
    safety failure, and the object is lost when it slipped out of the gripper or, on a completed trial,
    does not stand (tilt <= ``config.upright_tol_rad``) within ``config.place_tol_m`` (horizontal) of
    the last task's target.
    """
    policy, minima, counts = ctrl.policy, ctrl.minima, ctrl.counts
    contact = jnp.asarray(events.contact_periods) > 0
    violated = jnp.any(minima < -config.safety_tol) | contact
    lost = jnp.asarray(events.slipped, bool)
    if final_object is not None:
        p_obj, quat = final_object
        target = params.tasks.target_m[-1]
        off = jnp.linalg.norm(p_obj[:2] - target[:2])
        # the object's z axis against the vertical: cos(tilt) = 1 - 2 (x^2 + y^2) of its quaternion
        cos_tilt = 1.0 - 2.0 * (quat[1] ** 2 + quat[2] ** 2)
        misplaced = (off > config.place_tol_m) | (cos_tilt < np.cos(config.upright_tol_rad))
        lost = lost | (policy.done & misplaced)
    return TrialResult(
        completed=policy.done,
        time_s=policy.done_time_s,
        failed_grasp=policy.grasp_failed,
        safety_violated=violated,
        min_joint_margin_rad=minima[0],
        min_table_clearance_m=minima[1],
        tasks_done=policy.task,
        aborts=policy.aborts,
        switches=policy.switches,
        commands=counts[0],
        wrong_commands=counts[1],
        arm_contact=contact,
        object_lost=lost,
        **{
            name: counts[2 + int(m)].astype(params.mi.dt_s.dtype) * params.mi.dt_s
            for name, m in zip(MODE_TIMES, mode_machine.Mode, strict=True)
        },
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
