"""Gravity torque of an arm in JAX, read from its MuJoCo model: ``g(q)``, the joint torque that holds
the arm still against gravity (MuJoCo's ``qfrc_bias`` at rest; Pinocchio's ``rnea(q, 0, 0)``).

For moving bodies ``i`` of mass ``m_i`` with centre of mass ``c_i(q)`` and the gravity vector ``g``
(``model.opt.gravity``, m/s^2), the potential energy is ``U(q) = -sum_i m_i g . c_i(q)`` and the
holding torque is its gradient (the gravity term of the manipulator's equations of motion)::

    tau_g(q) = dU/dq = sum_i m_i J_com_i(q)^T (-g)                                        (N m)

where ``J_com_i`` is the (3, nv) linear Jacobian of ``c_i``. For a hinge ``j`` (world anchor ``a_j``,
unit world axis ``u_j``) the column is ``u_j x (c_i - a_j)`` when ``j`` is an ancestor of ``i``, else
0. Summing over the subtree of ``j`` (``(u x r) . f = u . (r x f)``)::

    tau_j = u_j . ((S_j - M_j a_j) x (-g)),   M_j = sum_{i in subtree(j)} m_i,   S_j = sum m_i c_i

The body frames come from :mod:`bcijax.ik.kinematics` (MuJoCo's ``mj_kinematics``), the centres of
mass from ``body_ipos`` (in each body's frame) and the masses from ``body_mass``: the MJCF file is the
one source of truth. Masses, centres of mass and gravity are array leaves of :class:`GravityModel`
(so a payload can be added or a mass swept under ``vmap``); the tree is a compile-time constant.

:func:`gravity_torque` is pure: ``jax.jit`` and ``jax.vmap`` apply, in float32 or float64 (the dtype
of ``q_rad``). tests/test_wam_servo.py checks it against Pinocchio and MuJoCo C.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.ik.kinematics import Kinematics, forward, from_model


class GravityModel(NamedTuple):
    """What :func:`gravity_torque` needs of a model (the tree is static; the rest are array leaves)."""

    kin: Kinematics  # the kinematic tree (compile-time constants, no leaves)
    body_mass_kg: jax.Array  # (nbody,) float, mass of each body (world: 0), kg
    body_com_body_m: jax.Array  # (nbody, 3) float, centre of mass in the body's frame, m
    gravity_world_m_s2: jax.Array  # (3,) float, gravity acceleration in the world frame, m/s^2
    subtree: jax.Array  # (nv, nbody) float 0/1: 1 where the body moves with hinge j


def gravity_model(mjmodel: mujoco.MjModel) -> GravityModel:
    """The :class:`GravityModel` of ``mjmodel`` (hinge joints only, at most one per body).

    Raises :class:`InvalidParameter` for a model with a joint other than a hinge (from
    :func:`bcijax.ik.kinematics.from_model`) or a negative or non-finite mass.
    """
    kin = from_model(mjmodel)
    mass = np.asarray(mjmodel.body_mass, np.float64)
    if not np.all(np.isfinite(mass) & (mass >= 0)):
        raise InvalidParameter("body_mass", mass.tolist(), "every body mass must be finite and >= 0 kg")
    subtree = np.zeros((kin.nv, len(kin.parent)))
    for b in range(1, len(kin.parent)):
        a = b
        while a > 0:  # every hinge between the root and b moves b
            if kin.body_dof[a] >= 0:
                subtree[kin.body_dof[a], b] = 1.0
            a = kin.parent[a]
    return GravityModel(
        kin=kin,
        body_mass_kg=jnp.asarray(mass),
        body_com_body_m=jnp.asarray(np.asarray(mjmodel.body_ipos, np.float64)),
        gravity_world_m_s2=jnp.asarray(np.asarray(mjmodel.opt.gravity, np.float64)),
        subtree=jnp.asarray(subtree),
    )


def gravity_torque(model: GravityModel, q_rad: jax.Array) -> jax.Array:
    """(nv,) joint torque that holds the arm at ``q_rad`` (nv,) against gravity, N m (module docstring).

    The result has the dtype of ``q_rad`` (integers are promoted to the default float). Use
    ``jax.vmap`` for a batch of configurations.
    """
    q = jnp.asarray(q_rad)
    if q.shape != (model.kin.nv,):
        raise InvalidParameter("q_rad", q.shape, f"must have shape ({model.kin.nv},): one angle per hinge")
    if not jnp.issubdtype(q.dtype, jnp.floating):
        q = q.astype(jnp.result_type(float))
    dtype = q.dtype
    frames = forward(model.kin, q)  # x (nbody, 3), R (nbody, 3, 3), anchor (nbody, 3), axis (nbody, 3)
    mass = model.body_mass_kg.astype(dtype)
    com_world = frames.x + jnp.einsum("bij,bj->bi", frames.R, model.body_com_body_m.astype(dtype))
    subtree = model.subtree.astype(dtype)
    M = subtree @ mass  # (nv,) kg, mass moved by each hinge
    S = subtree @ (mass[:, None] * com_world)  # (nv, 3) kg m, its first moment
    # the hinge of dof j sits on the body whose body_dof is j
    hinge_body = np.array([model.kin.body_dof.index(j) for j in range(model.kin.nv)])
    anchor, axis = frames.anchor[hinge_body], frames.axis[hinge_body]  # (nv, 3) each
    lever = S - M[:, None] * anchor  # (nv, 3) kg m
    up = -model.gravity_world_m_s2.astype(dtype)
    return jnp.sum(axis * jnp.cross(lever, up), axis=-1)
