"""Issue 27, part 3: no contact at the set boundary, judged by MuJoCo C (``mj_geomDistance``), not by the
IK's own geometry.

The held-out case: ``clearance_m = 0`` with a 2 mm activation distance, default gains, a target out of
reach below the table (an ``ik-safety`` scenario). The hand's capsule ends up lying almost flat on the
table; with one row per (capsule, obstacle) pair, the frozen pair fixed the rate of its witness point
only, while the capsule's other end went down (0.4 mm per step), became the witness the next step, and
so on: 6.0 mm into the table by step 471 (Cholesky; 1.7 mm at other gains with the SVD solver). The
capsules' far-end rows (:func:`bcijax.ik.clearance.clearance_with_far_ends`) make the other end a
set-based task too.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bcijax.ik import reference_tasks, srmtp, tasks
from bcijax.robots import load_model
from bcijax.sim import arm_check

JACO = load_model("jaco2_table")
CHECK = arm_check.arm_check(JACO)
# the ik-safety scenario (seed 0, 64 scenarios, number 32: "out of reach", default gains)
Q0 = [4.227079206878855, 4.562693296359315, 4.4527156928849925, 4.196039795352985, 1.293769947607476,
      2.9083230555525224, 5.822103218486191]  # fmt: skip
P_TARGET = [-1.2557474971569054, 0.7409852100338092, -2.2356533112778103]
R_TARGET = [
    [0.7163195013999939, -0.02848513424396515, -0.6971908807754517],
    [-0.43219155073165894, 0.7663186192512512, -0.47535911202430725],
    [0.5478110313415527, 0.6418289542198181, 0.5366179347038269],
]
STEPS = 500
TOLERANCE_M = 1e-3


@functools.lru_cache(maxsize=4)
def _run(solver: str):
    model = srmtp.ik_model(JACO, "grasp", solver=solver)
    params = srmtp.ik_params(clearance_m=0.0, clearance_activation_m=0.002)
    f32 = lambda a: jnp.asarray(np.asarray(a), jnp.float32)  # noqa: E731
    run = jax.jit(lambda pr, q0, p, R: srmtp.rollout(model, pr, q0, p, R, STEPS)[1])
    log = run(params, f32(Q0), f32(P_TARGET), f32(R_TARGET))
    return model, np.asarray(log.q, np.float64), np.asarray(log.active)


def test_every_capsule_against_a_face_has_its_far_end_as_a_set_task():
    """Every capsule pair against a face (the table; the bottle is a capsule: none) has a far-end row;
    its distance is at least the pair's (a point of the segment) and, where apart, the larger of
    MuJoCo's distances of spheres at the two ends (the NumPy/MuJoCo oracle,
    :mod:`bcijax.ik.reference_tasks`)."""
    model = srmtp.ik_model(JACO, "grasp")
    layout = tasks.task_layout(model)
    ends = layout.names[layout.rows("far_ends")]
    assert ends == tuple(
        f"{g}@far|table" for g in model.pairs.geom_names
    )  # every Jaco2 arm geom is a capsule
    params = srmtp.ik_params(clearance_m=0.0, dtype=jnp.float64)
    rng = np.random.default_rng(0)
    for q in rng.uniform(0.0, 2 * np.pi, (8, JACO.nv)):  # float64 (tests/conftest.py)
        sigma = np.asarray(tasks.set_tasks(model, params, jnp.asarray(q)).sigma)
        reference = reference_tasks.set_tasks(JACO, model, params, q)[0]
        apart = reference >= 0  # penetrating deeply, MuJoCo's depth differs by design (docs/ik.md)
        np.testing.assert_allclose(sigma[apart], reference[apart], atol=1e-9)
        for name in ends:
            geom, obstacle = name.split("|")
            pair = layout.index(f"{geom.split('@')[0]}|{obstacle}")
            assert sigma[layout.index(name)] >= sigma[pair] - 1e-12, name


@pytest.mark.parametrize("solver", ["svd", "cholesky"])
def test_no_contact_at_zero_clearance(solver):
    """The held-out run stays within 1 mm of the table by MuJoCo's distance on the whole arm, and the
    hand's far-end row engaged (the case the pair row alone let through)."""
    model, q, active = _run(solver)
    margins = arm_check.judge(CHECK, q[None], np.zeros_like(q)[None])
    assert margins.penetration_m[0] > -TOLERANCE_M, margins.penetration_m[0]
    layout = tasks.task_layout(model)
    assert active[:, layout.index("hand@far|table")].any()
