"""Closed-loop pick-and-place trials: a perfect user succeeds within a bound, nothing unsafe ever happens,
and a batch equals its trials run one by one. Batches are 8 trials everywhere, so that the tests and the
studies' small runs share one compilation per filter."""

import jax
import numpy as np
import pytest

from bcijax.policies.pick_place import Mode
from bcijax.sim import pick_place, seed000
from bcijax.users import mi_user_params, pick_place_user

BATCH = 8


def perfect(params):
    """Accuracy 1, no onset delay or lapses, no reaction time."""
    return params._replace(
        mi=mi_user_params(4, accuracy=1.0, onset_delay_s=0.0, onset_ramp_s=0.0, lapse_rate_hz=0.0),
        user=pick_place_user.pick_place_user_params(reaction_s=0.0),
    )


def path_bounds(params) -> tuple[float, float]:
    """Bounds of the completion time from V_des and the distances (s).

    User 2-D control moves one axis at a time: between consecutive targets the end effector travels at
    least the L1 distance minus Delta per axis, at V_des. User 1-D control covers each segment at
    v_1d. The robot motions (3 per task) take at most 5 s each, and each of the 12 hand-overs to the user
    costs at most 1 s of filter latency. Lower bound: the user's travel alone.
    """
    pol, tasks = params.policy, params.tasks
    v, v1, delta = float(pol.v_des_m_s), float(pol.v_1d_m_s), float(pol.delta_m)
    targets = np.asarray(tasks.target_m)[:, :2]
    exits = targets + np.asarray(tasks.exit_m)[:, :2]
    starts = np.vstack([seed000.START_M[:2], exits[:-1]])
    l1 = np.abs(targets - starts)
    travel = np.sum(l1) / v
    travel_min = np.sum(np.maximum(l1 - delta, 0.0)) / v
    one_d = np.sum(np.linalg.norm(np.asarray(tasks.approach_m), axis=1)) / v1
    n = len(targets)
    return travel_min + one_d, travel + one_d + 3 * n * 5.0 + 3 * n * 1.0


@pytest.fixture(scope="module")
def cascade():
    return seed000.experiment("cascade")


def test_a_perfect_user_always_completes_within_the_bound(cascade):
    config, params = cascade
    params = perfect(params)
    r = pick_place.run_trials(
        config, params, jax.random.split(jax.random.PRNGKey(5), BATCH), chunk_size=BATCH
    )
    lo, hi = path_bounds(params)
    assert np.all(r.completed) and not np.any(r.safety_violated)
    assert np.all((r.time_s >= lo) & (r.time_s <= hi)), (r.time_s, lo, hi)
    assert np.all(r.aborts == 0) and np.all(r.tasks_done == 4)


def test_no_trial_violates_joint_limits_or_the_table(cascade):
    config, params = cascade  # the default user (accuracy 0.68): erratic commands, many aborts
    r = pick_place.run_trials(
        config, params, jax.random.split(jax.random.PRNGKey(6), BATCH), chunk_size=BATCH
    )
    assert not np.any(r.safety_violated)
    assert np.min(r.min_joint_margin_rad) > -config.safety_tol
    assert np.min(r.min_table_clearance_m) > -config.safety_tol
    assert np.sum(r.aborts) > 0  # the erratic user did push the machine around


def test_a_batch_equals_its_trials_one_by_one(cascade):
    config, params = cascade
    params = perfect(params)._replace(mi=mi_user_params(4, accuracy=0.9))
    keys = jax.random.split(jax.random.PRNGKey(7), BATCH)
    batch = pick_place.run_trials(config, params, keys, chunk_size=BATCH)
    log_config = seed000.experiment("cascade", log=True)[0]
    for i in (0, 3):
        one, log = pick_place.trial_fn(log_config)(params, keys[i])
        for name, value in one._asdict().items():  # float32: vmapped and single rounding may differ
            expected = np.asarray(getattr(batch, name))[i]
            if expected.dtype.kind == "f":
                np.testing.assert_allclose(np.asarray(value), expected, rtol=1e-4, atol=1e-5, err_msg=name)
            else:
                assert np.asarray(value) == expected, name
        # the log is consistent with the summary
        modes = np.asarray(log.mode)
        assert set(np.unique(modes)) <= {int(m) for m in Mode}
        assert int(np.asarray(log.task)[-1]) == int(one.tasks_done)
        table = pick_place.log_table(log)
        assert len(table) == config.n_filter_steps and {"p_ee_m_2", "q_rad_6", "quat_des_0"} <= set(table)
