"""The whole-arm judge's screen: conservative lower bounds of every (arm geom, obstacle) distance at every
logged step, in NumPy over a whole chunk, so that :func:`bcijax.sim.arm_check.judge` calls
``mj_geomDistance`` only where a pair may be near.

Independent of the code under test, like the judge: the poses come from a NumPy forward kinematics of the
MuJoCo model's own fields (``body_pos``, ``body_quat``, ``jnt_pos``, ``jnt_axis``, ``qpos0``, ``geom_pos``,
``geom_quat``), checked against MuJoCo C's ``geom_xpos`` / ``geom_xmat`` in the tests, nothing from
:mod:`bcijax.ik`.

The bound. Each arm geom is contained in a swept sphere (:func:`hull`): a capsule or cylinder in the
capsule of its radius and half-length (segment along its z axis), a sphere in itself, any other geom in
its bounding sphere ``geom_rbound`` about its centre. Each obstacle is contained in a box in its own frame:
a box itself, a sphere in its cube, a cylinder or capsule in its circumscribed box, an ellipsoid in the
box of its semi-axes, any other geom in the cube of ``geom_rbound``; a plane bounds nothing (no screen).
In the obstacle box's frame the swept sphere lies inside the axis-aligned box spanned by its segment's end
points grown by its radius, and the distance between two axis-aligned boxes is the norm of the per-axis
gaps. So ``bound <= distance`` for every configuration (the distance of containing sets is at most that
of the sets), and a step whose bound exceeds the judge's ``exact_below_m`` needs no exact distance.
"""

from __future__ import annotations

import mujoco
import numpy as np

_CAPSULE = (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER))
_SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
_BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
_ELLIPSOID = int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)
_PLANE = int(mujoco.mjtGeom.mjGEOM_PLANE)
_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation of unit quaternions ``(w, x, y, z)`` (..., 4)."""
    w, x, y, z = np.moveaxis(np.asarray(quat, np.float64), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _times(R: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``R @ B`` for a stack of rotations R (N, 3, 3) and one matrix (3, 3) or vector (3,): one BLAS call."""
    n = len(R)
    out = R.reshape(3 * n, 3) @ B
    return out.reshape(n, 3, 3) if B.ndim == 2 else out.reshape(n, 3)


def body_poses(m: mujoco.MjModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions (N, nbody, 3) m and rotations (N, nbody, 3, 3) of every body at the joint angles
    ``q`` (N, nq) of a model with hinge and slide joints only (MuJoCo's ``mj_kinematics``: a joint turns or
    slides its body by ``q - qpos0`` about or along its axis, through its anchor ``jnt_pos``; a turn by
    ``a`` about the unit axis ``u`` is ``I + sin(a) K + (1 - cos(a)) K^2``, ``K`` the cross-product matrix
    of ``u``)."""
    q = np.atleast_2d(np.asarray(q, np.float64))
    n = len(q)
    pos = np.zeros((n, m.nbody, 3))
    rot = np.zeros((n, m.nbody, 3, 3))
    rot[:, 0] = np.eye(3)
    body_rot = quat_to_matrix(m.body_quat)
    for b in range(1, m.nbody):  # parents come before their children in MuJoCo's body order
        parent = int(m.body_parentid[b])
        R = _times(rot[:, parent], body_rot[b])
        x = pos[:, parent] + _times(rot[:, parent], m.body_pos[b])
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            angle = q[:, m.jnt_qposadr[j]] - m.qpos0[m.jnt_qposadr[j]]
            if int(m.jnt_type[j]) == _HINGE:
                u = m.jnt_axis[j] / np.linalg.norm(m.jnt_axis[j])
                K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
                anchor = x + _times(R, m.jnt_pos[j])
                RK = _times(R, K)
                R = R + np.sin(angle)[:, None, None] * RK + (1 - np.cos(angle))[:, None, None] * _times(RK, K)
                x = anchor - _times(R, m.jnt_pos[j])
            elif int(m.jnt_type[j]) == _SLIDE:
                x = x + _times(R, m.jnt_axis[j]) * angle[:, None]
            else:
                raise ValueError(f"joint {j}: only hinge and slide joints are screened")
        pos[:, b], rot[:, b] = x, R
    return pos, rot


def geom_poses(m: mujoco.MjModel, q: np.ndarray, geoms) -> tuple[np.ndarray, np.ndarray]:
    """World centres (N, G, 3) m and rotations (N, G, 3, 3) of ``geoms`` at the joint angles ``q``."""
    geoms = np.asarray(geoms, np.int64)
    pos, rot = body_poses(m, q)
    R_b = rot[:, m.geom_bodyid[geoms]]
    centre = pos[:, m.geom_bodyid[geoms]] + np.einsum("ngij,gj->ngi", R_b, m.geom_pos[geoms])
    return centre, np.einsum("ngij,gjk->ngik", R_b, quat_to_matrix(m.geom_quat[geoms]))


def geom_axes(m: mujoco.MjModel, q: np.ndarray, geoms) -> tuple[np.ndarray, np.ndarray]:
    """World centres (N, G, 3) m and z axes (N, G, 3) of ``geoms`` at the joint angles ``q`` (what the
    screen needs of :func:`geom_poses`, computed without the full rotations)."""
    geoms = np.asarray(geoms, np.int64)
    pos, rot = body_poses(m, q)
    centre = np.empty((len(pos), len(geoms), 3))
    axis = np.empty_like(centre)
    z = quat_to_matrix(m.geom_quat[geoms])[:, :, 2]  # (G, 3): each geom's z axis in its body's frame
    for k, g in enumerate(geoms):
        R_b = rot[:, m.geom_bodyid[g]]
        centre[:, k] = pos[:, m.geom_bodyid[g]] + _times(R_b, m.geom_pos[g])
        axis[:, k] = _times(R_b, z[k])
    return centre, axis


def hull(m: mujoco.MjModel, g: int) -> tuple[float, float]:
    """``(half_length, radius)`` m of the swept sphere (a segment along the geom's z axis) containing
    geom ``g``."""
    t, size = int(m.geom_type[g]), m.geom_size[g]
    if t in _CAPSULE:
        return float(size[1]), float(size[0])
    if t == _SPHERE:
        return 0.0, float(size[0])
    return 0.0, float(m.geom_rbound[g])


def obstacle_box(m: mujoco.MjModel, o: int) -> np.ndarray | None:
    """(3,) m, the half sizes of a box in obstacle ``o``'s frame containing it; None for a plane (or any
    geom without a finite bound)."""
    t, size = int(m.geom_type[o]), m.geom_size[o]
    if t == _PLANE:
        return None
    if t in (_BOX, _ELLIPSOID):
        return np.array(size, np.float64)
    if t == _SPHERE:
        return np.full(3, size[0])
    if t == int(mujoco.mjtGeom.mjGEOM_CYLINDER):
        return np.array([size[0], size[0], size[1]])
    if t == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
        return np.array([size[0], size[0], size[1] + size[0]])
    r = float(m.geom_rbound[o])
    return np.full(3, r) if r > 0 else None


def _moves(m: mujoco.MjModel, body: int) -> bool:
    """Whether some joint moves ``body`` (on it or on one of its ancestors)."""
    while body != 0:
        if m.body_jntnum[body] > 0:
            return True
        body = int(m.body_parentid[body])
    return False


def lower_bounds(m: mujoco.MjModel, q: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(N, P) m: a lower bound of the signed distance of every (arm geom, obstacle) pair of ``pairs`` (P, 2)
    at each configuration of ``q`` (N, nq); 0 where the bounding boxes overlap, -inf for a pair without a
    bound (a plane obstacle). Obstacles must not move with ``q`` (the judge's obstacles do not)."""
    q = np.atleast_2d(np.asarray(q, np.float64))
    pairs = np.asarray(pairs, np.int64)
    arm = np.unique(pairs[:, 0])
    column = {int(g): k for k, g in enumerate(arm)}
    centre, axis = geom_axes(m, q, arm)
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, d)  # the obstacles' poses, fixed where no joint moves them
    out = np.full((len(q), len(pairs)), -np.inf)
    for p, (g, o) in enumerate(pairs):
        half = obstacle_box(m, int(o))
        if half is None or _moves(m, int(m.geom_bodyid[o])):
            continue
        length, radius = hull(m, int(g))
        k = column[int(g)]
        R_o = d.geom_xmat[o].reshape(3, 3)
        # the segment's end points in the obstacle's frame, R_o^T (x - x_o)
        mid = (centre[:, k] - d.geom_xpos[o]) @ R_o
        arm_half = np.abs(axis[:, k] @ R_o) * length + radius  # (N, 3) the segment's box, half sizes
        gap = np.maximum(0.0, np.abs(mid) - arm_half - half)  # per axis: the boxes' separation
        out[:, p] = np.sqrt(np.einsum("ni,ni->n", gap, gap))
    return out
