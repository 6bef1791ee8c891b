"""What a pick-and-place trial returns (:mod:`bcijax.sim.pick_place_trial`): its summary
(:class:`TrialResult`, from the final controller by :func:`finish`), its 16 Hz log (:class:`TrialLog`,
:func:`log_table`) and its joints at every control step (:class:`JointLog`, for the MuJoCo judge).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.policies import mode_machine
from bcijax.sim.pick_place_config import TrialConfig, TrialParams
from bcijax.sim.pick_place_control import Controller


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
