"""The parabolic velocity profile and seed 001's WAM reaching task with the arm in the loop.

Each jitted function is compiled once for the module (shared shapes and static step counts).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bcijax.errors import BcijaxError, InvalidParameter
from bcijax.ik import kinematics, srmtp
from bcijax.robots import load_model, wam_experiment_limits
from bcijax.sim import profile, wam_reach

SAFETY_TOL = 2e-3  # rad: smallest set-based task value allowed (the Table 1 joint limits)

_action = jax.jit(wam_reach.execute_action, static_argnames="steps")
_episode = jax.jit(wam_reach.arm_episode, static_argnames="steps")


@functools.lru_cache(maxsize=1)
def _setup():
    params = wam_reach.reach_params()
    return (
        wam_reach.reach_model(),
        params,
        wam_reach.action_steps(params),
        wam_reach.start_configuration(params),
    )


def _pointer(model, q):
    return np.asarray(kinematics.site_pose(model.kin, q, model.tool_site)[0])


def _target(params, rc):
    return np.asarray(wam_reach.cell_target_m(params, jnp.asarray(rc)))


# --- profile ------------------------------------------------------------------------------------------


def _profile(u):
    return [np.asarray(x) for x in profile.parabolic_profile(jnp.asarray(u, jnp.float64))]


def test_profile_ends_and_peaks():
    s, ds, d2s = _profile([0.0, 1.0])
    np.testing.assert_allclose(s, [0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(ds, [0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(d2s, [0.0, 0.0], atol=1e-15)
    u = np.linspace(0.0, 1.0, 40001)
    s, ds, d2s = _profile(u)
    assert ds.max() == pytest.approx(2.0, abs=1e-12) and u[ds.argmax()] == pytest.approx(0.5)
    assert d2s.max() == pytest.approx(8.0, abs=1e-12) and u[d2s.argmax()] == pytest.approx(0.25)
    assert d2s.min() == pytest.approx(-8.0, abs=1e-12) and u[d2s.argmin()] == pytest.approx(0.75)
    assert np.all(np.diff(s) >= 0) and np.all(ds >= 0)
    np.testing.assert_allclose(s + s[::-1], 1.0, atol=1e-12)  # s(u) = 1 - s(1 - u)
    quarter = u <= 0.25
    np.testing.assert_allclose(d2s[quarter], 32 * u[quarter], atol=1e-12)  # the triangular acceleration
    np.testing.assert_allclose(ds[quarter], 16 * u[quarter] ** 2, atol=1e-12)
    # clipped outside [0, 1]: at rest at the ends
    s, ds, d2s = _profile([-0.5, 1.5])
    np.testing.assert_allclose(np.stack([s, ds, d2s]), [[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]], atol=1e-15)


@pytest.mark.parametrize("knot", [0.25, 0.5, 0.75])
def test_profile_continuous_at_knots(knot):
    eps = 1e-9
    left, right = _profile([knot - eps]), _profile([knot + eps])
    for a, b in zip(left, right, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-7)  # jumps would be O(1)


def test_profile_derivatives_match_finite_differences():
    h = 1e-6
    u = np.linspace(0.001, 0.999, 997)
    s_p, ds_p, _ = _profile(u + h)
    s_m, ds_m, _ = _profile(u - h)
    _, ds, d2s = _profile(u)
    np.testing.assert_allclose((s_p - s_m) / (2 * h), ds, atol=1e-7)
    np.testing.assert_allclose((ds_p - ds_m) / (2 * h), d2s, atol=1e-5)


def test_segment_physical_units():
    p0, p1, T = jnp.array([0.1, -0.2, 0.3]), jnp.array([0.5, 0.2, 0.1]), 1.3
    t = jnp.linspace(0.0, T, 131)
    p, v, a = (np.asarray(x) for x in profile.segment(p0, p1, t, T))
    np.testing.assert_allclose(p[0], p0, atol=1e-15)
    np.testing.assert_allclose(p[-1], p1, atol=1e-12)
    np.testing.assert_allclose(v[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(a[[0, -1]], 0.0, atol=1e-12)
    d = np.asarray(p1 - p0)
    np.testing.assert_allclose(np.max(np.linalg.norm(v, axis=1)), 2 * np.linalg.norm(d) / T, rtol=1e-9)
    h = 1e-6
    pp, vp, _ = profile.segment(p0, p1, t[1:-1] + h, T)
    pm, vm, _ = profile.segment(p0, p1, t[1:-1] - h, T)
    np.testing.assert_allclose((pp - pm) / (2 * h), v[1:-1], atol=1e-7)
    np.testing.assert_allclose((vp - vm) / (2 * h), a[1:-1], atol=1e-5)
    p_after, v_after, _ = profile.segment(p0, p1, 2 * T, T)  # held at p1 after the move
    np.testing.assert_allclose(p_after, p1, atol=1e-15)
    np.testing.assert_allclose(v_after, 0.0, atol=1e-15)
    assert np.all(np.isfinite(np.asarray(profile.segment(p0, p1, 0.5, 0.0)[1])))  # no NaN for T = 0


# --- the arm --------------------------------------------------------------------------------------------


def test_reach_model_uses_table1_limits():
    model = wam_reach.reach_model()
    limits = wam_experiment_limits(load_model("wam_board"))
    np.testing.assert_allclose(model.lower, limits.lower_rad[list(model.limited)])
    np.testing.assert_allclose(model.upper, limits.upper_rad[list(model.limited)])
    assert model.upper[5] == pytest.approx(np.pi / 2)  # Table 1: J6 +-90 deg (the model allows 1.6)
    assert model.law == "recursive" and model.solver == "cholesky" and model.clearance
    assert "pointer|board" not in model.pairs.names and "flange|board" in model.pairs.names


def test_start_configuration_points_at_centre():
    model, params, _, q = _setup()
    np.testing.assert_allclose(_pointer(model, q), _target(params, wam_reach.CENTRE_RC), atol=1e-4)
    _, R = kinematics.site_pose(model.kin, q, model.tool_site)
    np.testing.assert_allclose(np.asarray(R), np.asarray(wam_reach.R_POINT), atol=2e-3)
    far = wam_reach.reach_params(cells_m=wam_reach.board_cells_m() + np.array([1.0, 0.0, 0.0]))
    with pytest.raises(BcijaxError, match="did not reach"):
        wam_reach.start_configuration(far)


def test_neighbour_move_and_goal_reached_hold():
    model, params, steps, q0 = _setup()
    q1, log = _action(model, params, q0, jnp.array([2, 2]), jnp.array([1, 2]), steps)  # up
    assert log.q_rad.shape == (steps, 7) and steps == 150
    np.testing.assert_allclose(_pointer(model, q1), _target(params, (1, 2)), atol=1e-3)
    np.testing.assert_allclose(np.asarray(log.p_ref_m[-1]), _target(params, (1, 2)), atol=1e-6)
    np.testing.assert_allclose(np.asarray(log.time_s)[[0, -1]], [0.0, 1.49], atol=1e-6)
    # the pointer tracks the profiled reference (feed-forward), with the orientation kept
    lag = np.linalg.norm(np.asarray(log.p_ref_m - log.p_pointer_m), axis=1)
    assert lag.max() < 3e-3 and float(log.ori_error.max()) < 1e-2
    assert float(log.sigma_min.min()) >= -SAFETY_TOL
    # goal-reached: from == to, the arm does not move
    q2, hold = _action(model, params, q1, jnp.array([1, 2]), jnp.array([1, 2]), steps)
    motion = np.linalg.norm(np.asarray(hold.p_pointer_m) - _pointer(model, q1), axis=1)
    assert motion.max() < 2e-4
    np.testing.assert_allclose(_pointer(model, q2), _target(params, (1, 2)), atol=1e-3)


def test_action_vmaps_over_episodes():
    model, params, steps, q0 = _setup()
    starts, ends = jnp.array([[2, 2], [2, 2]]), jnp.array([[2, 1], [3, 2]])
    batched = jax.vmap(lambda a, b: _action(model, params, q0, a, b, steps))(starts, ends)
    for i in range(2):
        q, _ = _action(model, params, q0, starts[i], ends[i], steps)
        np.testing.assert_allclose(np.asarray(batched[0][i]), np.asarray(q), atol=1e-5)
        np.testing.assert_allclose(_pointer(model, q), _target(params, tuple(ends[i].tolist())), atol=1e-3)


def _run_episode(states, n_steps, goal):
    model, params, steps, q0 = _setup()
    states, n, goal = wam_reach.check_episode(states, n_steps, goal)
    q, log = _episode(model, params, q0, states, n, goal, steps)
    return model, params, steps, q, log


def test_arm_episode_goes_back_and_forth():
    # right, up, goal-reached (beep), left; then one padded hold; then back off and point at the goal
    states = [(2, 2), (2, 3), (1, 3), (1, 3), (1, 2), (1, 2)]
    model, params, steps, q, log = _run_episode(states, 4, (1, 2))
    assert log.q_rad.shape == (len(states) + 1, steps, 7)
    np.testing.assert_allclose(_pointer(model, q), _target(params, (1, 2)), atol=1e-3)
    assert float(log.sigma_min.min()) >= -SAFETY_TOL
    assert float(jnp.min(srmtp.set_tasks(model, params.ik, q).sigma)) >= -SAFETY_TOL
    # every action ends at its state (the pointer at the start of the next row)
    ends = np.asarray(log.p_pointer_m[1:, 0])
    for k in range(len(states) - 1):
        np.testing.assert_allclose(ends[k], _target(params, states[k + 1]), atol=1e-3)
    # goal-reached and padded holds: no motion
    for k in (2, 4):
        row = np.asarray(log.p_pointer_m[k])
        assert np.linalg.norm(row - row[0], axis=1).max() < 5e-4
    # the back-off pose (end of row T): back_off_m further from the board, same cell in y and z
    back = ends[len(states) - 1]
    target = _target(params, (1, 2))
    assert back[0] <= target[0] - float(params.back_off_m) + 1e-3
    np.testing.assert_allclose(back[1:], target[1:], atol=1e-3)
    np.testing.assert_allclose(np.diff(np.asarray(log.time_s).ravel()), float(params.dt_s), atol=1e-5)


def test_arm_episode_keeps_limits_where_back_off_is_out_of_reach():
    # bottom-centre cell, the hardest back-off (the wrist J6 bends most): limits hold, goal reached
    states = [(2, 2), (3, 2), (4, 2), (4, 2), (4, 2), (4, 2)]
    model, params, _, q, log = _run_episode(states, 2, (4, 2))
    assert float(log.sigma_min.min()) >= -SAFETY_TOL
    np.testing.assert_allclose(_pointer(model, q), _target(params, (4, 2)), atol=1e-3)


# --- validation ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"action_period_s": 0.0}, "action_period_s"),
        ({"move_s": 2.0}, "move_s, action_period_s"),
        ({"move_s": -1.0}, "move_s"),
        ({"standoff_m": -0.01}, "standoff_m"),
        ({"back_off_m": float("nan")}, "back_off_m"),
        ({"dt_s": 0.0}, "dt_s"),
        ({"dt_s": 1.2}, "dt_s, move_s"),
        ({"cells_m": np.zeros((5, 5, 2))}, "cells_m"),
        ({"ik": srmtp.ik_params(dt_s=0.02)}, "dt_s, ik.dt_s"),
    ],
)
def test_reach_params_validation(kwargs, name):
    with pytest.raises(InvalidParameter) as info:
        wam_reach.reach_params(**kwargs)
    assert info.value.name == name
    assert str(info.value).startswith(f"{name}=") and "breaks the rule: " in str(info.value)


def test_reach_params_broadcast_a_sweep_and_check_it_elementwise():
    params = wam_reach.reach_params(move_s=[0.8, 1.0, 1.2])
    assert params.move_s.shape == (3,) and params.action_period_s.shape == (3,)
    assert params.cells_m.shape == (3, 5, 5, 3)
    with pytest.raises(InvalidParameter, match=r"move_s must be <= action_period_s \(at index \(2,\)\)"):
        wam_reach.reach_params(move_s=[0.8, 1.0, 1.6])


def test_action_steps():
    assert wam_reach.action_steps(wam_reach.reach_params()) == 150
    assert (
        wam_reach.action_steps(wam_reach.reach_params(action_period_s=[1.5, 1.5], move_s=[1.0, 0.8])) == 150
    )
    with pytest.raises(InvalidParameter) as info:  # a batch must share the number of steps (static)
        wam_reach.action_steps(wam_reach.reach_params(action_period_s=[1.5, 1.0]))
    assert info.value.name == "action_period_s"


@pytest.mark.parametrize(
    ("states", "n_steps", "goal", "name"),
    [
        ([(2, 2), (2, 4)], 1, (2, 2), "states_rc"),  # not a neighbour
        ([(2, 2), (3, 3)], 1, (2, 2), "states_rc"),  # diagonal
        ([(2, 2), (5, 2)], 1, (2, 2), "states_rc"),  # off the grid
        ([(2, 2), (2, 3)], 2, (2, 2), "n_steps"),
        ([(2, 2), (2, 3)], 0.5, (2, 2), "n_steps"),
        ([(2, 2), (2, 3)], 1, (2, 5), "goal_rc"),
        ([2, 2], 0, (2, 2), "states_rc"),
    ],
)
def test_check_episode_validation(states, n_steps, goal, name):
    with pytest.raises(InvalidParameter) as info:
        wam_reach.check_episode(states, n_steps, goal)
    assert info.value.name == name


def test_moves_go_through_the_plant_interface():
    """``move`` steps the plant it is given (init, step, position): a plant that never moves holds the
    pointer where it starts; one with its own state type (q, steps taken) reaches the same pose as the
    kinematic plant, having taken every step."""
    from bcijax.sim.plant import KINEMATIC, Plant

    model, params, _, q0 = _setup()
    frozen = Plant(init=lambda q: q, step=lambda x, qdot, dt: x, position=lambda x: x)
    counted = Plant(
        init=lambda q: (q, jnp.int32(0)),
        step=lambda x, qdot, dt: (x[0] + qdot * dt, x[1] + 1),
        position=lambda x: x[0],
    )
    a, b = _target(params, (2, 2)), _target(params, (2, 3))
    run = jax.jit(
        lambda q, plant: wam_reach.move(model, params, q, a, b, 40, plant=plant), static_argnames="plant"
    )
    q_frozen, log = run(q0, frozen)
    np.testing.assert_array_equal(q_frozen, q0)
    np.testing.assert_allclose(
        np.asarray(log.p_pointer_m), np.broadcast_to(_pointer(model, q0), (40, 3)), atol=1e-7
    )
    q_kin, _ = run(q0, KINEMATIC)
    q_cnt, _ = run(q0, counted)
    np.testing.assert_allclose(q_cnt, q_kin, atol=1e-6)
    assert not np.allclose(q_kin, q0)
    steps = jax.jit(lambda q: wam_reach._move(model, params, counted, counted.init(q), a, b, 40, 0.0)[0][1])(
        q0
    )
    assert int(steps) == 40


def test_host_stepped_reach_is_the_in_graph_reach():
    """``host_stepped.run_reach`` (the control step jitted, the kinematic plant on the host in float64)
    against ``wam_reach.moves`` in the graph (float32 state): two moves of 40 steps each, the final
    joints and every logged pointer position within float32 rounding."""
    from bcijax.sim import host_physics, host_stepped

    model, params, _, q0 = _setup()
    p_from = np.stack([_target(params, (2, 2)), _target(params, (2, 3))])
    p_to = np.stack([_target(params, (2, 3)), _target(params, (1, 3))])
    q_graph, log_graph, _ = jax.jit(lambda q: wam_reach.moves(model, params, q, p_from, p_to, 40))(q0)
    plant = host_physics.KinematicPhysics(1)
    q_host, log_host = host_stepped.run_reach(model, params, q0[None], p_from[None], p_to[None], 40, plant)
    assert log_host.p_pointer_m.shape == (1, 2, 40, 3) == (1, *log_graph.p_pointer_m.shape)
    np.testing.assert_allclose(q_host[0], q_graph, atol=2e-5)
    np.testing.assert_allclose(log_host.p_pointer_m[0], log_graph.p_pointer_m, atol=2e-5)
    np.testing.assert_allclose(log_host.time_s[0], log_graph.time_s, atol=1e-5)
    gap = np.linalg.norm(log_host.p_pointer_m[0, :, [0, -1]] - p_to[:, None], axis=-1)  # (moves, start/end)
    assert (gap[:, 1] < gap[:, 0] - 0.01).all()  # each move went towards its target
