"""The controller of a pick-and-place trial, one period at a time: the start of a filter period (the
synthetic user and the classifier, then the filter), each control period (the mode machine and the
IK) and the end of a filter period. The in-graph trial (:mod:`bcijax.sim.pick_place_trial`) scans
these; the host-stepped runner (:mod:`bcijax.sim.host_stepped`) and the robot loop call the same
functions, with a plant or a driver between two control periods.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from bcijax.ik import kinematics, quaternion, srmtp
from bcijax.ik.tasks import task_layout
from bcijax.policies import mode_machine
from bcijax.sim.pick_place_config import FILTERS, N_CLASSES, TrialConfig, TrialParams
from bcijax.users import mi
from bcijax.users import pick_place_intention as intention


def _set_task_minima(model: srmtp.IKModel, params: srmtp.IKParams, sigma: jax.Array) -> jax.Array:
    """The smallest joint-limit task and the smallest other set task (clearance, spheres, box), by the
    task layout; inf where there is none."""
    layout = task_layout(model, params.sphere_radii_m.shape[-1])
    joints, rest = sigma[layout.joints], sigma[layout.cartesian]
    inf = jnp.asarray(jnp.inf, sigma.dtype)
    return jnp.stack([jnp.min(joints, initial=inf), jnp.min(rest, initial=inf)])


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
