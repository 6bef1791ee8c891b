"""The pipelined host-stepped runners (issue 27, part 4): the batch split into lanes whose control steps
overlap the other lanes' plant steps (``bcijax.sim.pipelined``) must give the unsplit runner's results.

- Lanes: contiguous rows covering the batch, sizes within one of each other; invalid counts refused.
- Plant views: stepping a ``BatchPhysics`` (and a ``KinematicPhysics``) lane by lane through its row
  views, with the grasp weld closing and opening, leaves every simulation's state, the counters and the
  weld exactly where stepping the whole batch does (MuJoCo C and NumPy, no JAX: an independent check of
  the plant side).
- Pick-and-place on MuJoCo C (float64, 4 trials of 40 s, one with its bottle moved away so that its
  grasp fails): two lanes (batches of 2) against one (the batch of 4), with the robot loop's latency,
  every result field, the joint log, the plant's events and object poses bit for bit.
- WAM reaching on MuJoCo C (float64, four episodes, two moves): two lanes against one, the final joints
  and every log leaf bit for bit; a plant without row views (a driver) runs one lane, with the same
  results.

A lane has at least two trials (``pipelined.MIN_LANE``): XLA compiles a batch of one without its batch
axis, and the WAM step's velocities then differ from a batch's in the last bit (measured 4.4e-16).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bcijax import documents
from bcijax.errors import InvalidParameter
from bcijax.sim import host_physics, host_stepped, physics, pick_place_setup, pipelined, wam_reach

DT_C = 1.0 / 64  # s, the pick-and-place control period


def test_lane_rows_cover_the_batch_in_even_contiguous_parts():
    for n, lanes, k in [
        (1, 2, 1),
        (2, 2, 1),
        (3, 2, 1),
        (4, 2, 2),
        (7, 2, 2),
        (7, 3, 3),
        (1000, 2, 2),
        (5, 8, 2),
    ]:
        rows = pipelined.lane_rows(n, lanes)
        assert len(rows) == k
        assert np.array_equal(np.concatenate([np.arange(n)[r] for r in rows]), np.arange(n))
        sizes = [r.stop - r.start for r in rows]
        assert max(sizes) - min(sizes) <= 1 and min(sizes) >= min(n, pipelined.MIN_LANE)
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(InvalidParameter, match="lanes"):
            pipelined.lane_rows(4, bad)


def _commands(rng, periods, n):
    qdot = rng.uniform(-0.4, 0.4, (periods, n, 7))
    closed = np.zeros((periods, n), bool)
    closed[10:30, ::2] = True  # every other simulation welds the bottle at period 10, releases it at 30
    return qdot, closed


def _state(plant):
    b = plant.batch
    return [b.bind("qpos").copy(), b.bind("qvel").copy(), *plant.events(), *plant.grip_state, *plant.drive]


def test_batch_physics_rows_step_as_the_whole_batch():
    """4 Jaco2 scenes, 50 periods of random velocity commands from the start pose, the weld closing and
    opening on two of them: stepped whole, and stepped as lanes [0, 1) and [1, 4) in turn (the
    pipelined runner's order), every state array equal bit for bit."""
    config = physics.physics_config("jaco2", DT_C)
    q0 = np.asarray(pick_place_setup.START_Q_RAD, float)
    qdot, closed = _commands(np.random.default_rng(0), 50, 4)
    whole, split = host_physics.BatchPhysics(config, 4), host_physics.BatchPhysics(config, 4)
    whole.reset(q0)
    split.reset(q0)
    parts = [split.part(slice(0, 1)), split.part(slice(1, 4))]
    assert [p.n for p in parts] == [1, 3]
    for t in range(50):
        whole.grip(closed[t])
        whole.step(qdot[t], DT_C)
        for p in parts:
            p.grip(closed[t, p.rows])
            p.step(qdot[t, p.rows], DT_C)
    assert whole.grip_state.relpose[0].tolist() != [0, 0, 0, 1, 0, 0, 0]  # the weld closed
    for got, want in zip(_state(split), _state(whole), strict=True):
        np.testing.assert_array_equal(got, want)
    for p in parts:
        np.testing.assert_array_equal(p.position(), whole.position()[p.rows])
        for got, want in zip(p.object_pose(), whole.object_pose(), strict=True):
            np.testing.assert_array_equal(got, want[p.rows])
    with pytest.raises(InvalidParameter, match="qdot_rad_s"):
        parts[1].step(qdot[0], DT_C)  # 4 rows of commands for a view of 3


def test_kinematic_rows_step_as_the_whole_plant():
    qdot, _ = _commands(np.random.default_rng(1), 20, 5)
    whole, split = host_physics.KinematicPhysics(5), host_physics.KinematicPhysics(5)
    q0 = np.linspace(0.1, 0.7, 7)
    whole.reset(q0)
    split.reset(q0)
    parts = [split.part(r) for r in pipelined.lane_rows(5, 2)]
    for t in range(20):
        whole.step(qdot[t], DT_C)
        for p in parts:
            p.step(qdot[t, p.rows], DT_C)
    np.testing.assert_array_equal(split.position(), whole.position())
    assert [p.object_pose()[0].shape for p in parts] == [(2, 3), (3, 3)]


class _Driver:
    """A plant behind the runner's interface without row views (as a robot driver)."""

    def __init__(self, plant):
        self.plant, self.n = plant, plant.n

    def __getattr__(self, name):
        if name == "part":
            raise AttributeError(name)
        return getattr(self.plant, name)


@pytest.fixture(scope="module")
def reach():
    """Float64 WAM reaching: the model, params, four episodes' two moves each ((4, 2, 3) m), 40 steps."""
    params = wam_reach.reach_params(dtype=jnp.float64)
    cell = lambda rc: np.asarray(wam_reach.cell_target_m(params, jnp.asarray(rc)))  # noqa: E731
    path = [
        ((2, 2), (2, 3), (1, 3)),
        ((1, 1), (2, 1), (3, 2)),
        ((3, 3), (3, 2), (2, 2)),
        ((0, 2), (1, 2), (1, 1)),
    ]
    p_from = np.array([[cell(a), cell(b)] for a, b, _ in path])
    p_to = np.array([[cell(b), cell(c)] for _, b, c in path])
    q0 = np.array(wam_reach.INITIAL_Q_RAD)
    return wam_reach.reach_model(), params, q0, p_from, p_to, 40


def _run_reach(reach, plant, lanes, latency=0):
    model, params, q0, p_from, p_to, steps = reach
    return host_stepped.run_reach(
        model, params, q0, p_from, p_to, steps, plant, lanes=lanes, latency_periods=latency
    )


def test_reach_on_mujoco_does_not_depend_on_the_pipeline(reach):
    """Four episodes on MuJoCo C, with the robot loop's latency of one period: two lanes (two episodes
    each) against one lane (the batch of 4), the final joints, the plant's state and every log leaf
    bit for bit; the arms moved towards their targets."""
    config = physics.physics_config("wam", float(reach[1].dt_s))
    runs = []
    for lanes in (2, 1):
        plant = host_physics.BatchPhysics(config, 4)
        q, log = _run_reach(reach, plant, lanes, latency=1)
        runs.append((q, log, plant.batch.bind("qvel").copy(), *plant.events()))
    (q2, log2, *rest2), (q1, log1, *rest1) = runs
    np.testing.assert_array_equal(q2, q1)
    for name, got, want in zip(log1._fields, log2, log1, strict=True):
        np.testing.assert_array_equal(got, want, err_msg=name)
    for got, want in zip(rest2, rest1, strict=True):
        np.testing.assert_array_equal(got, want)
    assert log2.p_pointer_m.shape == (4, 2, 40, 3)
    p_to = reach[4]
    gap = np.linalg.norm(log2.p_pointer_m[:, :, [0, -1]] - p_to[:, :, None], axis=-1)
    assert (gap[..., 1] < gap[..., 0]).all() and (gap[..., 1] < gap[..., 0] - 0.01).mean() >= 0.75


def test_reach_on_a_driver_without_row_views_runs_one_lane(reach):
    """A plant without ``part`` (a driver) runs the batch as one lane, with the results of the
    kinematic plant's two lanes."""
    q_lanes, log_lanes = _run_reach(reach, host_physics.KinematicPhysics(4), lanes=2)
    driver = _Driver(host_physics.KinematicPhysics(4))
    assert not hasattr(driver, "part")
    q_one, log_one = _run_reach(reach, driver, lanes=2)
    np.testing.assert_array_equal(q_one, q_lanes)
    for got, want in zip(jax.tree.leaves(log_one), jax.tree.leaves(log_lanes), strict=True):
        np.testing.assert_array_equal(got, want)


class _Displaced(host_physics.BatchPhysics):
    """BatchPhysics that moves the bottle of simulation 1 by 5 cm after every reset."""

    def reset(self, q0_rad):
        super().reset(q0_rad)
        a = self.layout.object_qpos
        self._qpos[1, a] += 0.05
        self.batch.forward()


def test_pick_place_on_mujoco_does_not_depend_on_the_pipeline():
    """Float64, user accuracy 0.95, keys 5 (twice: the second with its bottle moved), 6, 7, 40 s each,
    the robot loop's latency of one period: two lanes against one, bit for bit; the trials got as far
    as a grasp (the moved bottle's failed)."""
    mapping = documents.to_mapping(documents.defaults("pick-place", "float64"))
    documents.replace_leaf(mapping, "mi.accuracy", 0.95)
    mapping["config"]["n_filter_steps"] = 640
    config, params = pick_place_setup.from_document(documents.from_mapping(mapping), "cascade", False)
    pc = physics.physics_config("jaco2", float(params.mi.dt_s) / config.control_per_filter)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in (5, 5, 6, 7)])
    runs = []
    for lanes in (2, 1):
        plant = _Displaced(pc, 4)
        result, joints = host_stepped.run_pick_place(
            config, params, keys, plant, joints=True, latency_periods=1, lanes=lanes
        )
        runs.append((result, joints, plant.events(), plant.object_pose(), plant.batch.bind("qvel").copy()))
    split, whole = runs
    assert whole[0].failed_grasp[1] and not whole[0].failed_grasp[0]
    for got, want in zip(jax.tree.leaves(split), jax.tree.leaves(whole), strict=True):
        np.testing.assert_array_equal(got, want)
    for name, got, want in zip(split[0]._fields, split[0], whole[0], strict=True):
        np.testing.assert_array_equal(got, want, err_msg=name)
