"""``--plant`` on the studies, the host-stepped runner's 16 Hz log, and the host-stepped sweep objective.

The references are independent of the code under test: the in-graph trial (its own ``lax.scan``) for
the host-stepped runner's log, and the host runner called directly for the objective's chunk.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bcijax import cli, documents
from bcijax.sim import host_physics, host_stepped, physics, pick_place_setup
from bcijax.sweeps import objectives

KEYS = jax.random.split(jax.random.PRNGKey(11), 2)
N_TICKS = 48  # 3 s


def _doc(dtype: str = "float64") -> documents.Document:
    mapping = documents.to_mapping(documents.defaults("pick-place"))
    mapping["dtype"] = dtype
    mapping["config"]["n_filter_steps"] = N_TICKS
    return documents.from_mapping(mapping)


def test_plant_refused_by_a_study_without_physics(capsys):
    """A study that runs no arm names the plants it takes; nothing is run."""
    assert cli.main(["study", "run", "gillini-fig1", "--plant", "mujoco", "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err
    assert "--plant" in err and "'mujoco'" in err and "kinematic" in err


def test_plant_choices_are_checked(capsys):
    with pytest.raises(SystemExit):
        cli.main(["study", "run", "gillini-table1", "--plant", "bullet"])
    assert "invalid choice: 'bullet'" in capsys.readouterr().err


def test_physics_studies_register_every_plant():
    from bcijax import studies

    for name in ("gillini-table1", "gillini-fig7", "jaquier-wam"):
        assert studies.get(name).plants == ("kinematic", "mujoco", "mjx")


def test_host_log_rows_follow_the_run():
    """The host-stepped runner's 16 Hz TrialLog (``config.log``; the same compiled step as without the
    log): one row per filter period, the clock at the period's end, the joints at its start (the
    first row at q0), probabilities that sum to 1, commands in range, and the last row's task and
    mode those of the run's result. (The in-graph log itself is checked in tests/test_pick_place_trial.py.)"""
    doc = _doc("float32")
    config, tp = pick_place_setup.from_document(doc, "cascade", log=True)
    sim = host_physics.BatchPhysics(physics.physics_config("jaco2", float(tp.ik.dt_s)), len(KEYS))
    result, log = host_stepped.run_pick_place(config, tp, KEYS, sim)
    assert log.time_s.shape == (len(KEYS), N_TICKS)
    dt = float(tp.mi.dt_s)
    np.testing.assert_allclose(
        log.time_s, np.broadcast_to(dt * np.arange(1, N_TICKS + 1), log.time_s.shape), rtol=1e-5
    )
    np.testing.assert_allclose(
        log.q_rad[:, 0], np.broadcast_to(np.asarray(tp.q0_rad), (len(KEYS), 7)), atol=1e-6
    )
    assert np.all(np.abs(np.diff(log.q_rad, axis=1)) <= 0.84 * dt * 1.05 + 1e-6)  # the velocity limits
    np.testing.assert_allclose(log.probs.sum(axis=-1), 1.0, rtol=1e-5)
    assert np.all((log.command >= -1) & (log.command <= 3))
    np.testing.assert_array_equal(log.task[:, -1], result.tasks_done)
    changes = np.sum(
        np.diff(np.concatenate([np.zeros((len(KEYS), 1), int), log.mode], axis=1), axis=1) != 0, axis=1
    )
    assert np.all(changes <= result.switches)  # a mode left and re-entered within a period is not in the log


def test_pick_place_mujoco_objective_is_the_host_runner():
    """The ``pick-place-mujoco`` objective's chunk equals run_pick_place on BatchPhysics (3 s trials),
    and its metrics carry the physics outcomes."""
    doc = _doc("float32")
    chunk = objectives.get("pick-place-mujoco").build(doc)
    assert objectives.get("pick-place-mujoco").batched
    params = jax.tree.map(lambda a: jnp.broadcast_to(a, (len(KEYS), *jnp.shape(a))), doc.params)
    got = jax.device_get(chunk(params, KEYS))
    config, tp = pick_place_setup.from_document(doc)
    sim = host_physics.BatchPhysics(physics.physics_config("jaco2", float(tp.ik.dt_s)), len(KEYS))
    ref = host_stepped.run_pick_place(dataclasses.replace(config, log=False), tp, KEYS, sim)
    np.testing.assert_array_equal(got["commands"], ref.commands)
    np.testing.assert_array_equal(got["arm_contact"], ref.arm_contact)
    np.testing.assert_array_equal(got["object_lost"], ref.object_lost)
    assert np.all(np.asarray(got["time_capped_s"]) == np.float32(N_TICKS * float(tp.mi.dt_s)))
    assert set(got) >= {"failed", "completed", "arm_contact", "object_lost", "safety_violated"}
