"""The sweep objectives against the library entry points they wrap, called directly.

Each objective is a one-trial function of (params, key); the references are the functions the studies
use (filter_trial_metrics, online_episode, pick_place_trial.run_trials, srmtp.rollout), given the
same inputs, so a wrong argument, a wrong filter branch or a mislabelled metric fails here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bcijax import documents
from bcijax.sweeps import objectives

KEYS = jax.random.split(jax.random.PRNGKey(7), 3)


def _batched(name: str, doc: documents.Document):
    trial = objectives.get(name).build(doc)
    params = jax.tree.map(lambda a: jnp.broadcast_to(a, (len(KEYS), *jnp.shape(a))), doc.params)
    return jax.device_get(jax.jit(jax.vmap(trial))(params, KEYS))


def test_filter_stats_is_filter_trial_metrics():
    from bcijax.protocols import GILLINI_SEQUENCE_WITH_REST, count_segments, intentions_from_segments
    from bcijax.sim.filter_trials import filter_trial_metrics

    doc = documents.defaults("filters")
    got = _batched("filter-stats", doc)
    intentions = intentions_from_segments(GILLINI_SEQUENCE_WITH_REST)
    for i, key in enumerate(KEYS):
        m = filter_trial_metrics(
            doc.params, jnp.asarray(intentions), key, max_segments=count_segments(intentions)
        )
        for name in ("argmax", "smoothing", "cascade"):
            for field, value in getattr(m, name)._asdict().items():
                expected = np.asarray(value, np.float64)  # vmapped vs one call: float32 rounding
                np.testing.assert_allclose(got[f"{name}.{field}"][i], expected, rtol=1e-6, err_msg=field)


def test_errp_episode_is_online_episode():
    from bcijax.sim import errp as ee

    doc = documents.defaults("errp")
    got = _batched("errp-episode", doc)
    config = ee.EpisodeConfig(n=5, max_actions=doc.config["max_actions"])
    tabs = ee.tables(config, doc.params.inference)
    for i, key in enumerate(KEYS):
        k_goal, k_start, k_run = jax.random.split(key, 3)
        goal = int(jax.random.randint(k_goal, (), 0, 25))
        start = (goal + int(jax.random.randint(k_start, (), 1, 25))) % 25
        assert start != goal
        r, _ = ee.online_episode(config, doc.params.inference, doc.params.user, tabs, goal, start, k_run)
        assert got["n_actions"][i] == int(r.n_actions) and got["success"][i] == bool(r.success)
        assert got["wrong_goal"][i] == (bool(r.converged) and not bool(r.success))
        assert got["p_max"][i] == pytest.approx(float(r.p_max), abs=1e-6)


def test_pick_place_is_run_trials():
    """A short trial (4 s) of the default document, against pick_place_trial.run_trials."""
    from bcijax.sim import pick_place_setup, pick_place_trial

    doc = documents.defaults("pick-place")
    doc = doc._replace(config={**doc.config, "n_filter_steps": 64})
    got = _batched("pick-place", doc)
    config, params = pick_place_setup.from_document(doc)
    ref = pick_place_trial.run_trials(config, params, KEYS)  # shared params, broadcast by run_trials
    np.testing.assert_array_equal(got["commands"], np.asarray(ref.commands))
    np.testing.assert_array_equal(got["completed"], np.asarray(ref.completed))
    assert np.all(got["time_capped_s"] == 4.0) and np.all(np.isnan(got["time_s"]))  # nothing done in 4 s
    assert np.all(got["failed"] == 1.0)


def test_ik_reach_is_rollout():
    from bcijax.ik import quaternion, srmtp
    from bcijax.ik.tasks import task_layout
    from bcijax.sim import pick_place_setup

    doc = documents.defaults("ik")
    got = _batched("ik-reach", doc)
    model = objectives._ik_model("recursive", "cholesky")
    lo, hi = (np.asarray(b) for b in objectives.IK_TARGET_BOX_M)
    for i, key in enumerate(KEYS[:1]):
        k_p, k_r = jax.random.split(key)
        p_t = jnp.asarray(lo + np.asarray(jax.random.uniform(k_p, (3,))) * (hi - lo), jnp.float32)
        quat = jax.random.normal(k_r, (4,), jnp.float32)
        R_t = quaternion.to_matrix(quat / jnp.linalg.norm(quat))
        q0 = jnp.asarray(pick_place_setup.START_Q_RAD, jnp.float32)
        _, log = srmtp.rollout(model, doc.params.ik, q0, p_t, R_t, objectives.IK_STEPS)
        assert got["final_error_m"][i] == pytest.approx(float(log.pos_error_m[-1]), rel=1e-4, abs=1e-6)
        layout = task_layout(model, doc.params.ik.sphere_radii_m.shape[-1])
        joints = float(jnp.min(log.sigma[:, layout.joints]))
        assert got["min_joint_margin_rad"][i] == pytest.approx(joints, rel=1e-4, abs=1e-6)
    # the IK keeps every set: no run ends with a violated task, and no step was invalid
    assert np.all(got["violated"] == 0.0) and np.all(got["invalid_steps"] == 0.0)
