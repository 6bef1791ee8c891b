"""Closed-loop pick-and-place trials: a perfect user succeeds within a bound, nothing unsafe ever happens,
a batch equals its trials run one by one, the log follows eqs. 10-13 step by step, objects never jump,
and a grasp away from the object fails. Batches are 8 trials everywhere, so that the tests and the
studies' small runs share one compilation per filter."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bcijax.commands import Command
from bcijax.errors import InvalidParameter
from bcijax.ik import modes
from bcijax.papers import gillini
from bcijax.policies.mode_machine import Mode
from bcijax.robots import load_model
from bcijax.sim import pick_place_setup, pick_place_trial
from bcijax.users import mi_user_params, pick_place_intention

BATCH = 8


def perfect(params):
    """Accuracy 1, no onset delay or lapses, no reaction time."""
    return params._replace(
        mi=mi_user_params(4, accuracy=1.0, onset_delay_s=0.0, onset_ramp_s=0.0, lapse_rate_hz=0.0),
        user=pick_place_intention.pick_place_user_params(reaction_s=0.0),
    )


def path_bounds(params) -> tuple[float, float]:
    """Bounds of the completion time from V_des and the distances (s).

    User 2-D control moves one axis at a time: between consecutive targets the end effector travels at
    least the L1 distance minus Delta per axis, at V_des. User 1-D control covers each segment at
    v_1d. The robot motions (4 per task) take at most 5 s each, and each of the 12 hand-overs to the user
    costs at most 1 s of filter latency. Lower bound: the user's travel alone.
    """
    pol, tasks = params.policy, params.tasks
    v, v1, delta = float(pol.v_des_m_s), float(pol.v_1d_m_s), float(pol.delta_m)
    targets = np.asarray(tasks.target_m)[:, :2]
    exits = targets + np.asarray(tasks.exit_m)[:, :2]
    starts = np.vstack([gillini.START_M[:2], exits[:-1]])
    l1 = np.abs(targets - starts)
    travel = np.sum(l1) / v
    travel_min = np.sum(np.maximum(l1 - delta, 0.0)) / v
    one_d = np.sum(np.linalg.norm(np.asarray(tasks.approach_m), axis=1)) / v1
    n = len(targets)
    return travel_min + one_d, travel + one_d + 4 * n * 5.0 + 3 * n * 1.0


@pytest.fixture(scope="module")
def cascade():
    return pick_place_setup.experiment("cascade")


@pytest.fixture(scope="module")
def logged():
    """The jitted trial with a log (one compilation for every test here and gillini-fig7)."""
    config = pick_place_setup.experiment("cascade", log=True)[0]
    return config, pick_place_trial.trial_fn(config)


def test_the_seed_constants_are_the_scenes():
    scene = pick_place_setup.scene_points()  # read from jaco2_table.xml by MuJoCo
    for name, value in (
        ("bottle_m", gillini.BOTTLE_M),
        ("roa1_m", gillini.ROA1_M),
        ("roa2_m", gillini.ROA2_M),
    ):
        np.testing.assert_allclose(scene[name], value, atol=1e-12, err_msg=name)


def test_the_start_configuration_is_the_solved_start_pose(cascade):
    """The stored start configuration is what the IK solves again, and puts the grasp site at the start
    in the user 2-D orientation (forward kinematics by MuJoCo), inside the joint limits. The solve runs
    on the first 64 of the 256 default candidates (the generator draws them row by row, so they are the
    default's first 64; the stored pose is among them): a quarter of the time."""
    _, params = cascade
    q = np.asarray(pick_place_setup.START_Q_RAD, np.float64)
    np.testing.assert_allclose(pick_place_setup.start_configuration(candidates=64), q, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(params.q0_rad), q.astype(np.float32))
    model = load_model("jaco2_table")
    data = mujoco.MjData(model)
    data.qpos[:7] = q
    mujoco.mj_kinematics(model, data)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "grasp")
    np.testing.assert_allclose(data.site_xpos[site], gillini.START_M, atol=2e-4)
    R_2d = Rotation.from_quat(gillini.QUAT_XYZW["user_2d"]).as_matrix()  # scipy reads (x, y, z, w)
    assert np.degrees(Rotation.from_matrix(data.site_xmat[site].reshape(3, 3) @ R_2d.T).magnitude()) < 0.2
    limited = model.jnt_limited[:7].astype(bool)
    lo, hi = model.jnt_range[:7, 0], model.jnt_range[:7, 1]
    assert np.all((q[limited] > lo[limited]) & (q[limited] < hi[limited]))


def test_the_periods_must_agree(cascade):
    config, params = cascade
    bad_ik = params.ik._replace(dt_s=jnp.asarray(0.02, jnp.float32))
    rule = r"ik\.dt_s must equal the control period mi\.dt_s / control_per_filter"
    with pytest.raises(
        InvalidParameter, match=r"mi_dt_s, ik_dt_s, control_per_filter=\{'mi_dt_s': 0\.0625, "
    ):
        pick_place_trial.check_trial_params(config, params._replace(ik=bad_ik))
    with pytest.raises(InvalidParameter, match=rule + r".*\(at index \(1,\)\)"):  # checked per element
        pick_place_trial.run_trials(
            config,
            jax.tree.map(lambda a: jnp.stack([a, a]), params)._replace(
                ik=params.ik._replace(dt_s=jnp.asarray([1 / 64, 1 / 60], jnp.float32))
            ),
            jax.random.split(jax.random.PRNGKey(0), 2),
            per_trial=True,
        )
    with pytest.raises(InvalidParameter, match=rule):  # the jitted single trial checks too
        pick_place_trial.trial_fn(config)(
            params._replace(mi=mi_user_params(4, dt_s=0.05)), jax.random.PRNGKey(0)
        )
    with pytest.raises(
        InvalidParameter, match=r"q0_rad=\(6,\) breaks the rule: must end with one angle per joint"
    ):
        pick_place_trial.check_trial_params(config, params._replace(q0_rad=params.q0_rad[:6]))


def test_a_perfect_user_always_completes_within_the_bound(cascade):
    config, params = cascade
    params = perfect(params)
    r = pick_place_trial.run_trials(
        config, params, jax.random.split(jax.random.PRNGKey(5), BATCH), chunk_size=BATCH
    )
    lo, hi = path_bounds(params)
    assert np.all(r.completed) and not np.any(r.safety_violated) and not np.any(r.failed_grasp)
    assert np.all((r.time_s >= lo) & (r.time_s <= hi)), (r.time_s, lo, hi)
    assert np.all(r.aborts == 0) and np.all(r.tasks_done == 4)


def test_no_trial_violates_joint_limits_or_the_table(cascade):
    config, params = cascade  # the default user (accuracy 0.68): erratic commands, many aborts
    r = pick_place_trial.run_trials(
        config, params, jax.random.split(jax.random.PRNGKey(6), BATCH), chunk_size=BATCH
    )
    assert not np.any(r.safety_violated)
    assert np.min(r.min_joint_margin_rad) > -config.safety_tol
    assert np.min(r.min_table_clearance_m) > -config.safety_tol
    assert np.sum(r.aborts) > 0  # the erratic user did push the machine around


def _check_log_against_eqs_10_to_13(config, params, log):
    """Replays eqs. 10-13 on the logged commands, by hand, for every filter step whose mode did not change
    (the logged state is after the step's ``control_per_filter`` control periods)."""
    n_c = config.control_per_filter
    dt_c = float(params.mi.dt_s) / n_c
    v, v1 = float(params.policy.v_des_m_s), float(params.policy.v_1d_m_s)
    lo, hi = (
        np.asarray(params.policy.workspace_min_m, float),
        np.asarray(params.policy.workspace_max_m, float),
    )
    lengths = np.linalg.norm(np.asarray(params.tasks.approach_m, float), axis=1)
    mode, task, cmd = (np.asarray(a) for a in (log.mode, log.task, log.command))
    s, p_des = np.asarray(log.s, float), np.asarray(log.p_des_m, float)
    n_1d = n_2d = 0
    for k in range(1, len(mode)):
        if mode[k] != mode[k - 1] or task[k] != task[k - 1] or task[k] >= len(lengths):
            continue  # a mode change inside the step, or the run is over (the machine is frozen)
        if mode[k] == Mode.USER_1D:  # eq. 13 (normalised by the segment length), n_c times
            sign = {Command.FORWARD: 1.0, Command.BACKWARD: -1.0}.get(int(cmd[k]), 0.0)
            expected = s[k - 1]
            for _ in range(n_c):
                expected = min(max(expected + sign * v1 / lengths[task[k]] * dt_c, 0.0), 1.0)
            assert s[k] == pytest.approx(expected, abs=2e-5), k
            n_1d += sign != 0
        elif mode[k] == Mode.USER_2D:  # eqs. 10-11 with the workspace clamp; z held
            step = {
                Command.RIGHT: (v, 0.0),
                Command.LEFT: (-v, 0.0),
                Command.FORWARD: (0.0, v),
                Command.BACKWARD: (0.0, -v),
            }.get(int(cmd[k]), (0.0, 0.0))
            xy = p_des[k - 1, :2]
            for _ in range(n_c):
                xy = np.clip(xy + np.array(step) * dt_c, lo, hi)
            np.testing.assert_allclose(p_des[k, :2], xy, atol=2e-6, err_msg=str(k))
            assert p_des[k, 2] == p_des[k - 1, 2]
            n_2d += step != (0.0, 0.0)
    assert n_1d > 20 and n_2d > 100  # both equations were exercised by real commands


def _check_objects_never_jump(params, log):
    """The object is still unless held; holding starts only within the grasp tolerance of the gripper;
    while it is grasped, carried or released, it moves no more than the gripper does around that step
    (plus its turn about the held offset, at most the grasp tolerance, and 0.5 mm for the curvature of
    the path within a step)."""
    obj, p_ee = np.asarray(log.object_m, float), np.asarray(log.p_ee_m, float)
    held = np.asarray(log.holding)
    tol = float(params.policy.grasp_tol_m)
    step = np.append(np.linalg.norm(np.diff(p_ee, axis=0), axis=1), 0.0)  # m, gripper motion in step k
    q = np.asarray(log.quat_ee, float)
    turn = np.append(2 * np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=1)), 0, 1)), 0.0)  # rad
    # the logged object is where it was after the step's last control period: between p_ee[k], p_ee[k + 1]
    for k in range(1, len(obj)):
        jump = np.linalg.norm(obj[k] - obj[k - 1])
        if not held[k - 1] and not held[k]:
            assert jump == 0.0, k
        else:
            bound = step[k - 1] + step[k] + (turn[k - 1] + turn[k]) * tol + 5e-4
            assert jump <= bound, (k, jump, bound)
        if held[k] and not held[k - 1]:
            assert np.linalg.norm(obj[k - 1] - p_ee[k]) <= tol + step[k - 1] + step[k], k
    assert held.any() and not held[-1]


def test_a_batch_equals_its_trials_one_by_one_and_the_log_follows_the_equations(cascade, logged):
    config, params = cascade
    log_config, trial = logged
    params = perfect(params)._replace(mi=mi_user_params(4, accuracy=0.9))
    keys = jax.random.split(jax.random.PRNGKey(7), BATCH)
    batch = pick_place_trial.run_trials(config, params, keys, chunk_size=BATCH)
    for i in (0, 3):
        one, log = trial(params, keys[i])
        for name, value in one._asdict().items():  # float32: vmapped and single rounding may differ
            expected = np.asarray(getattr(batch, name))[i]
            if expected.dtype.kind == "f":
                np.testing.assert_allclose(np.asarray(value), expected, rtol=1e-4, atol=1e-5, err_msg=name)
            else:
                assert np.asarray(value) == expected, name
        _check_log_against_eqs_10_to_13(log_config, params, log)
        _check_objects_never_jump(params, log)
        # the bottle ends where the gripper let it go: within the reach tolerance of ROA 2, plus its
        # offset in the gripper (at most the grasp tolerance)
        if bool(one.completed):
            end = np.asarray(params.tasks.target_m[3])
            slack = float(params.policy.reach_tol_m) + float(params.policy.grasp_tol_m)
            assert np.linalg.norm(np.asarray(log.object_m)[-1] - end) <= slack + 1e-6
        table = pick_place_trial.log_table(log)
        assert len(table) == config.n_filter_steps and {"p_ee_m_2", "q_rad_6", "quat_des_0"} <= set(table)
        _check_mode_times(params, one, log)


def test_a_compacted_batch_equals_the_same_trials_in_small_batches(cascade):
    """A chunk of COMPACT_MIN_BATCH trials (the IK's mode search compacted over the batch,
    bcijax.ik.native_batch) gives the results of the same trials run BATCH at a time (batch-last, the
    search in place), which equal their trials run one by one (the test above)."""
    config, params = cascade
    params = params._replace(mi=mi_user_params(4, accuracy=0.8))
    keys = jax.random.split(jax.random.PRNGKey(21), modes.COMPACT_MIN_BATCH)
    big = pick_place_trial.run_trials(config, params, keys, chunk_size=len(keys))
    small = pick_place_trial.run_trials(config, params, keys, chunk_size=BATCH)
    for name, value in big._asdict().items():
        expected = np.asarray(getattr(small, name))
        if expected.dtype.kind == "f":  # float32: the batch's rounding may differ, over 7,680 steps a
            # few ulps of the joint angles (4.8e-7 rad at 2 pi)
            np.testing.assert_allclose(np.asarray(value), expected, rtol=1e-5, atol=2e-5, err_msg=name)
        else:
            np.testing.assert_array_equal(np.asarray(value), expected, err_msg=name)
    for name in pick_place_trial.MODE_TIMES:  # the batch went through every control mode
        assert np.any(np.asarray(getattr(big, name)) > 0), name
    # and inside the clearance tasks' activation band, where they are candidates of the mode search
    assert np.min(big.min_table_clearance_m) < float(params.ik.clearance_activation_m)


def _check_mode_times(params, result, log):
    """The result's time per control mode is the log's count of filter periods in that mode until the
    run ended (the log's row k is stamped at the end of period k, so period 0 is the start's mode)."""
    dt = float(params.mi.dt_s)
    end = float(result.time_s) if bool(result.completed) else len(log.mode) * dt
    mode = np.concatenate([[int(Mode.USER_2D)], np.asarray(log.mode)[:-1]])  # the mode at each start
    starts = np.arange(len(mode)) * dt
    for name, m in zip(pick_place_trial.MODE_TIMES, Mode, strict=True):
        counted = np.sum((mode == int(m)) & (starts < end - 1e-6)) * dt
        assert abs(float(getattr(result, name)) - counted) <= dt + 1e-6, (
            name,
            float(getattr(result, name)),
            counted,
        )
    total = sum(float(getattr(result, name)) for name in pick_place_trial.MODE_TIMES)
    assert abs(total - end) <= dt + 1e-6, (total, end)


def test_a_grasp_away_from_the_object_fails_and_the_object_stays(cascade, logged):
    """The bottle is 5 cm from where the first grasp expects it: the gripper closes beside it."""
    config, params = cascade
    _, trial = logged
    params = perfect(params)
    moved = np.asarray(params.tasks.target_m[0]) + np.array([0.0, 0.05, 0.0])
    params = params._replace(object_m=jnp.asarray(moved, jnp.float32))
    result, log = trial(params, jax.random.PRNGKey(11))
    assert bool(result.failed_grasp) and not bool(result.completed) and np.isinf(float(result.time_s))
    assert int(result.tasks_done) == 0
    np.testing.assert_array_equal(
        np.asarray(log.object_m), np.broadcast_to(moved.astype(np.float32), (len(log.time_s), 3))
    )
    assert not np.asarray(log.holding).any()
    r = pick_place_trial.run_trials(
        config, params, jax.random.split(jax.random.PRNGKey(11), BATCH), chunk_size=BATCH
    )
    assert np.all(r.failed_grasp) and not np.any(r.completed)
