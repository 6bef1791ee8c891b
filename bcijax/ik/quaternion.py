"""Unit quaternions and rotation matrices, one convention: MuJoCo's, scalar first ``q = (w, x, y, z)``.

Seed 000 writes its desired orientations as 4-vectors such as ``[-0.5 0.5 0.5 -0.5]`` without naming
the order; its software is ROS-based, whose ``geometry_msgs/Quaternion`` and Eigen's ``coeffs()`` are
``(x, y, z, w)``. bcijax reads them as ``(x, y, z, w)``: use :func:`from_xyzw` to convert.

Rotation matrices map body coordinates to world coordinates (``p_world = R @ p_body``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def from_xyzw(q_xyzw: jax.Array) -> jax.Array:
    """``(x, y, z, w)`` -> ``(w, x, y, z)``."""
    q_xyzw = jnp.asarray(q_xyzw)
    return jnp.concatenate([q_xyzw[..., 3:], q_xyzw[..., :3]], axis=-1)


def multiply(a: jax.Array, b: jax.Array, xp=jnp) -> jax.Array:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``), in array module ``xp`` (jax.numpy or
    numpy: the host-stepped plants call it on NumPy arrays)."""
    aw, ax, ay, az = xp.moveaxis(a, -1, 0)
    bw, bx, by, bz = xp.moveaxis(b, -1, 0)
    return xp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def conjugate(q: jax.Array, xp=jnp) -> jax.Array:
    """The conjugate (the inverse rotation of a unit quaternion)."""
    return q * xp.asarray([1.0, -1.0, -1.0, -1.0], q.dtype)


def rotate(q: jax.Array, v: jax.Array, xp=jnp) -> jax.Array:
    """Vectors ``v`` (..., 3) rotated by unit quaternions ``q`` (..., 4): ``q (0, v) q*``."""
    pure = xp.concatenate([xp.zeros_like(v[..., :1]), v], axis=-1)
    return multiply(multiply(q, pure, xp), conjugate(q, xp), xp)[..., 1:]


def to_matrix(q: jax.Array) -> jax.Array:
    """Rotation matrix of a unit quaternion (normalised first)."""
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = jnp.moveaxis(q, -1, 0)
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def from_matrix(R: jax.Array) -> jax.Array:
    """Unit quaternion with ``w >= 0`` of a rotation matrix (Shepperd's method, branch-free)."""
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    # four candidate formulas; take the one with the largest (hence safe) square root
    cands = jnp.stack([trace, m00, m11, m22], axis=-1)
    k = jnp.argmax(cands, axis=-1)
    s_w = jnp.sqrt(jnp.maximum(1 + trace, 1e-12)) * 2
    s_x = jnp.sqrt(jnp.maximum(1 + m00 - m11 - m22, 1e-12)) * 2
    s_y = jnp.sqrt(jnp.maximum(1 - m00 + m11 - m22, 1e-12)) * 2
    s_z = jnp.sqrt(jnp.maximum(1 - m00 - m11 + m22, 1e-12)) * 2
    r21, r12 = R[..., 2, 1], R[..., 1, 2]
    r02, r20 = R[..., 0, 2], R[..., 2, 0]
    r10, r01 = R[..., 1, 0], R[..., 0, 1]
    qw = jnp.stack([s_w / 4, (r21 - r12) / s_w, (r02 - r20) / s_w, (r10 - r01) / s_w], -1)
    qx = jnp.stack([(r21 - r12) / s_x, s_x / 4, (r01 + r10) / s_x, (r02 + r20) / s_x], -1)
    qy = jnp.stack([(r02 - r20) / s_y, (r01 + r10) / s_y, s_y / 4, (r12 + r21) / s_y], -1)
    qz = jnp.stack([(r10 - r01) / s_z, (r02 + r20) / s_z, (r12 + r21) / s_z, s_z / 4], -1)
    q = jnp.choose(k[..., None], [qw, qx, qy, qz], mode="clip")
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return jnp.where(q[..., :1] < 0, -q, q)


def axis_angle_matrix(axis: jax.Array, angle: jax.Array) -> jax.Array:
    """Rodrigues: rotation by ``angle`` (rad) about the unit vector ``axis``."""
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    c, s = jnp.cos(angle), jnp.sin(angle)
    t = 1 - c
    return jnp.stack(
        [
            jnp.stack([c + x * x * t, x * y * t - z * s, x * z * t + y * s], -1),
            jnp.stack([y * x * t + z * s, c + y * y * t, y * z * t - x * s], -1),
            jnp.stack([z * x * t - y * s, z * y * t + x * s, c + z * z * t], -1),
        ],
        -2,
    )


def orientation_error(R_desired: jax.Array, R: jax.Array) -> jax.Array:
    """Orientation error for IK (world frame, rad): ``e = eta eps_d - eta_d eps - eps_d x eps``.

    With ``(eta, eps)`` and ``(eta_d, eps_d)`` the unit quaternions of ``R`` and ``R_desired``
    (Siciliano et al., Robotics, eq. 3.91). ``e = 0`` iff the orientations agree; for small errors
    ``2 e`` is the rotation vector taking ``R`` to ``R_desired``, and ``e = sin(theta / 2) * axis`` in
    general, so the IK drives it along the shortest rotation (the sign of ``q`` is fixed by ``w >= 0``).
    """
    q = from_matrix(R)
    qd = from_matrix(R_desired)
    qd = jnp.where(jnp.sum(q * qd, axis=-1, keepdims=True) < 0, -qd, qd)  # same hemisphere
    eta, eps = q[..., 0:1], q[..., 1:]
    eta_d, eps_d = qd[..., 0:1], qd[..., 1:]
    return eta * eps_d - eta_d * eps - jnp.cross(eps_d, eps)
