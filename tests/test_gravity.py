"""Gravity torques of both arms: MuJoCo C's qfrc_bias at rest against Pinocchio (issue 14).

The WAM is gravity-compensated from the model, so its gravity torque must be the same in MuJoCo and in
Pinocchio's RNEA on the model Pinocchio builds from the same MJCF (as tests/test_kinematics.py does).
The Jaco2 has no inertial elements: both libraries derive every link's inertia from its capsule and mass.
A third reference is the gradient of the potential energy sum_i m_i g z_i (central differences on
MuJoCo's link centres of mass).
"""

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from arm_configs import random_configs

from bcijax.robots import load_model, model_path

N_CONFIGS = 20
G = 9.81


def _mujoco_gravity(model, data, q):
    data.qpos[:] = q
    data.qvel[:] = 0
    mujoco.mj_forward(model, data)
    return data.qfrc_bias.copy()


def _potential(model, data, q):
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    return float(np.sum(model.body_mass * G * data.xipos[:, 2]))


@pytest.mark.parametrize("arm", ["wam", "jaco2"])
def test_qfrc_bias_at_rest_equals_pinocchio_gravity(arm):
    model = load_model(arm)
    data = mujoco.MjData(model)
    np.testing.assert_array_equal(model.opt.gravity, [0, 0, -G])
    pmodel = pin.buildModelFromMJCF(str(model_path(arm)))
    pdata = pmodel.createData()
    np.testing.assert_array_equal(pmodel.gravity.linear, [0, 0, -G])
    # the same moving links: Pinocchio's joint j carries MuJoCo's body j + 1 (the base is fixed)
    moving = [model.jnt_bodyid[j] for j in range(model.njnt)]
    np.testing.assert_allclose(
        [pmodel.inertias[j + 1].mass for j in range(7)], model.body_mass[moving], rtol=1e-12
    )
    zero = np.zeros(model.nv)
    worst = 0.0
    for q in random_configs(model, N_CONFIGS, seed=50):
        g_mj = _mujoco_gravity(model, data, q)
        g_rnea = pin.rnea(pmodel, pdata, q, zero, zero).copy()
        g_grav = pin.computeGeneralizedGravity(pmodel, pdata, q).copy()
        scale = np.abs(g_mj).max()
        assert scale > 1.0  # N m: the shoulder carries the arm, so the check is not of zeros
        for g in (g_rnea, g_grav):
            err = np.abs(g - g_mj).max() / scale
            assert err <= 1e-9, (q, g, g_mj)
            worst = max(worst, err)
    assert worst <= 1e-9


@pytest.mark.parametrize("arm", ["wam", "jaco2"])
def test_qfrc_bias_at_rest_is_the_potential_gradient(arm):
    """g(q) = dU/dq with U = sum_i m_i g z_i(q): central differences, h = 1e-5 rad (error O(h^2))."""
    model = load_model(arm)
    data = mujoco.MjData(model)
    h = 1e-5
    for q in random_configs(model, 5, seed=51):
        g_mj = _mujoco_gravity(model, data, q)
        grad = np.empty(model.nv)
        for j in range(model.nv):
            dq = np.zeros(model.nv)
            dq[j] = h
            grad[j] = (_potential(model, data, q + dq) - _potential(model, data, q - dq)) / (2 * h)
        np.testing.assert_allclose(g_mj, grad, rtol=0, atol=1e-6)
