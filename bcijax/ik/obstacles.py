"""Static convex obstacles of the whole-arm clearance: their kinds, the scene's geoms read as obstacles
(a box the arm stands on as a *support*) and the validated user obstacles.

Plain NumPy / Python values, built once before anything is traced; :mod:`bcijax.ik.clearance_pairs`
pairs them with the arm's geoms and :mod:`bcijax.ik.segment_distance` measures them.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from bcijax.errors import InvalidParameter, check_range

PLANE, BOX, CAPSULE, SUPPORT = 0, 1, 2, 3  # obstacle kinds (a sphere is a capsule of half-length 0)
KIND_NAMES = ("plane", "box", "capsule", "support")

#: A scene box whose face the arm's root body is at most this far outside (and within) is a support.
SUPPORT_GAP_M = 0.05


class Obstacle(NamedTuple):
    """One static convex obstacle in world coordinates (plain NumPy / Python values)."""

    name: str
    kind: int  # PLANE, BOX, CAPSULE or SUPPORT (a box the arm stands on, see as_support)
    pos: np.ndarray  # (3,) m: a point of the plane / the box or capsule centre
    rot: np.ndarray  # (3, 3): local axes as columns; plane normal = column 2, capsule axis = column 2,
    #                  a support's face towards the arm = local +z
    size: np.ndarray  # (3,) m: box half-sizes; capsule (radius, half-length, 0); plane (0, 0, 0)
    geom_id: int  # MuJoCo geom id, -1 for a user-added obstacle


def model_obstacle(model: mujoco.MjModel, g: int) -> Obstacle | None:
    """A world-fixed scene geom as an obstacle (None for geoms that cannot collide)."""
    if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
        return None
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    pos, rot, size = (
        np.array(data.geom_xpos[g]),
        np.array(data.geom_xmat[g]).reshape(3, 3),
        model.geom_size[g],
    )
    gtype = int(model.geom_type[g])
    if gtype == mujoco.mjtGeom.mjGEOM_PLANE:
        return Obstacle(name, PLANE, pos, rot, np.zeros(3), g)
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
        return Obstacle(name, BOX, pos, rot, np.array(size, float), g)
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        return Obstacle(name, CAPSULE, pos, rot, np.array([size[0], 0.0, 0.0]), g)
    if gtype in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
        return Obstacle(name, CAPSULE, pos, rot, np.array([size[0], size[1], 0.0]), g)
    raise InvalidParameter("obstacle geom", name, "must be a plane, box, sphere, capsule or cylinder")


def as_support(obstacle: Obstacle, base: np.ndarray) -> Obstacle:
    """``obstacle`` as a SUPPORT if it is a box the arm stands on (its root body at world position
    ``base`` (3,) m within :data:`SUPPORT_GAP_M` outside one face, inside that face's extent), its frame
    turned so that this face is local +z; else unchanged.

    A support is the box outside it (the exact distance), but inside it the face opposite the arm is
    never the nearest: the distance is ``max(dx, dy, z - h_z)`` over the four sides and the face
    towards the arm. In a plain box a capsule whose axis had crossed a thin table's mid-plane would be
    pushed out through the bottom face, its gradient flipping sign at the mid-plane.
    """
    if obstacle.kind != BOX:
        return obstacle
    local = obstacle.rot.T @ (np.asarray(base, float) - obstacle.pos)
    half = obstacle.size
    for k in range(3):
        i, j = [a for a in range(3) if a != k]
        if not (abs(local[i]) <= half[i] and abs(local[j]) <= half[j]):
            continue
        for side in (1.0, -1.0):
            if -1e-9 <= side * local[k] - half[k] <= SUPPORT_GAP_M:
                z = side * obstacle.rot[:, k]
                x = obstacle.rot[:, i]
                rot = np.stack([x, np.cross(z, x), z], axis=1)
                size = np.array([half[i], half[j], half[k]])
                return obstacle._replace(kind=SUPPORT, rot=rot, size=size)
    return obstacle


def user_obstacles(*, boxes=(), spheres=(), planes=()) -> list[Obstacle]:
    """User obstacles as :class:`Obstacle` s, validated.

    boxes: mappings {"name", "pos" (3,) m, "half_size" (3,) m > 0, optional "rot" (3, 3)};
    spheres: {"name", "pos" (3,) m, "radius" m > 0}; planes: {"name", "point" (3,) m, "normal" (3,),
    nonzero; the obstacle is the half-space on the side opposite the normal}. Raises InvalidParameter on
    a bad value, naming it and the rule.
    """
    new = []
    for i, box in enumerate(boxes):
        name = str(box.get("name", f"box{i}"))
        pos = check_range(f"{name}.pos", box["pos"]).reshape(3)
        half = check_range(f"{name}.half_size", box["half_size"], 0.0, lo_open=True).reshape(3)
        rot = _rotation(f"{name}.rot", box.get("rot", np.eye(3)))
        new.append(Obstacle(name, BOX, pos, rot, half, -1))
    for i, sphere in enumerate(spheres):
        name = str(sphere.get("name", f"sphere{i}"))
        pos = check_range(f"{name}.pos", sphere["pos"]).reshape(3)
        radius = float(check_range(f"{name}.radius", sphere["radius"], 0.0, lo_open=True))
        new.append(Obstacle(name, CAPSULE, pos, np.eye(3), np.array([radius, 0.0, 0.0]), -1))
    for i, plane in enumerate(planes):
        name = str(plane.get("name", f"plane{i}"))
        point = check_range(f"{name}.point", plane["point"]).reshape(3)
        normal = check_range(f"{name}.normal", plane["normal"]).reshape(3)
        if not np.linalg.norm(normal) > 1e-9:
            raise InvalidParameter(f"{name}.normal", normal.tolist(), "must be a nonzero vector")
        new.append(Obstacle(name, PLANE, point, _frame_from_normal(normal), np.zeros(3), -1))
    return new


def _frame_from_normal(normal: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector ``normal``."""
    z = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _rotation(name: str, value) -> np.ndarray:
    R = check_range(name, value).reshape(-1)
    if R.size != 9:
        raise InvalidParameter(name, R.size, "must be a 3 x 3 rotation matrix (9 entries)")
    R = R.reshape(3, 3)
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
        raise InvalidParameter(name, R.tolist(), "must be a rotation matrix (R^T R = I, det R = 1)")
    return R
