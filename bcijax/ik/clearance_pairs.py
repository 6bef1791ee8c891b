"""The static description of the whole-arm clearance: every (moving arm geom, obstacle) pair that is a task.

:func:`build_pairs` reads the arm's collision geoms (each a capsule: a segment on its body plus a radius)
and the scene's obstacles (:mod:`bcijax.ik.obstacles`) from the same ``MjModel`` as
:func:`bcijax.ik.kinematics.from_model`, leaves out the pairs whose distance cannot depend on ``q``, and
returns :class:`ClearancePairs`, fixed-shape NumPy arrays that :func:`bcijax.ik.clearance.clearance`
closes over; :func:`add_obstacles` adds user obstacles.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.ik.kinematics import Kinematics, forward, from_model
from bcijax.ik.obstacles import (
    BOX,
    CAPSULE,
    PLANE,
    SUPPORT,
    Obstacle,
    as_support,
    model_obstacle,
    user_obstacles,
)

PAIR_ORDER = (PLANE, BOX, SUPPORT, CAPSULE)  # the pairs' order by obstacle kind (boxes and supports first)
_INVARIANT_M = 1e-9  # arm geoms whose segment moves less than this over sampled q are excluded
_N_INVARIANT_SAMPLES = 64


class ClearancePairs(NamedTuple):
    """Static description of the clearance pairs; close over it (it is NumPy, not a traced pytree).

    G arm geoms, P pairs, pairs ordered by obstacle kind (``PAIR_ORDER``: planes, boxes, supports, capsules).
    """

    geom_names: tuple[str, ...]  # (G,) arm geom names
    geom_id: np.ndarray  # (G,) int, MuJoCo geom ids
    geom_body: np.ndarray  # (G,) int, body of each arm geom
    geom_a: np.ndarray  # (G, 3) m, segment start in body coordinates
    geom_b: np.ndarray  # (G, 3) m, segment end in body coordinates
    geom_radius: np.ndarray  # (G,) m
    geom_dof_mask: np.ndarray  # (G, nv) float, 1 where hinge j moves the geom's body
    geom_samples: np.ndarray  # (G, S, 2, 3) m, world segment ends at S random q (for the exclusion rules)
    dof_body: np.ndarray  # (nv,) int, the body of each hinge
    obstacles: tuple[Obstacle, ...]  # every obstacle (O)
    names: tuple[str, ...]  # (P,) "geom|obstacle"
    pair_geom: np.ndarray  # (P,) int, index into the arm geoms
    pair_obstacle: np.ndarray  # (P,) int, index into ``obstacles``
    kind: np.ndarray  # (P,) int, obstacle kind
    obs_pos: np.ndarray  # (P, 3) m
    obs_rot: np.ndarray  # (P, 3, 3)
    obs_size: np.ndarray  # (P, 3) m
    excluded: tuple[tuple[str, str], ...]  # (arm geom, or "geom|obstacle" pair, reason): not tasks


def _ancestors(parent: np.ndarray, body: int) -> list[int]:
    chain = []
    while body > 0:
        chain.append(body)
        body = int(parent[body])
    return chain


def _geom_segment(model: mujoco.MjModel, g: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Local segment (in body coordinates) and radius of an arm geom."""
    gtype = int(model.geom_type[g])
    pos, size = np.array(model.geom_pos[g]), model.geom_size[g]
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(model.geom_quat[g], np.float64))
    axis = R.reshape(3, 3)[:, 2]
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        return pos, pos.copy(), float(size[0])
    if gtype in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
        return pos - size[1] * axis, pos + size[1] * axis, float(size[0])
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
    raise InvalidParameter("arm geom", name, "must be a sphere, capsule or cylinder (as a capsule)")


def build_pairs(
    model: mujoco.MjModel,
    kin: Kinematics | None = None,
    *,
    exclude: tuple[tuple[str, str], ...] | tuple[str, ...] = (),
    boxes=(),
    spheres=(),
    planes=(),
) -> ClearancePairs:
    """Every (moving arm geom, obstacle) pair of ``model`` that is a task.

    Arm geoms: the geoms in the subtree of the arm's root body (the top ancestor of the hinges). Those
    whose world segment does not depend on ``q`` (on the fixed base, or a capsule that only spins about
    its own axis, e.g. the Jaco2's link 1) are excluded and listed in ``excluded``: their distance to
    any static obstacle is a constant, so their Jacobian row is zero and a task could never act. For
    the same reason a (geom, plane) pair is excluded when both segment ends keep their height above the
    plane (the WAM's link 2, a horizontal capsule on the J2 axis that J1 only spins, against the floor).
    Both rules are measured at q = 0 and 64 random q in [-pi, pi]^nv (spread below 1e-9 m).
    Obstacles: every collidable geom outside that subtree (fixed in the world: the scene has no free
    joints; a box the arm stands on as a support, see :func:`bcijax.ik.obstacles.as_support`), plus the
    user obstacles ``boxes``/``spheres``/``planes`` (see :func:`add_obstacles`).
    ``exclude``: obstacle names, or (arm geom, obstacle) name pairs, that are not tasks (e.g. a held
    object, or the pointer against the board it points at).
    """
    kin = from_model(model) if kin is None else kin
    parent = np.asarray(model.body_parentid)
    hinge_bodies = [int(model.jnt_bodyid[j]) for j in range(model.njnt)]
    if not hinge_bodies:
        raise InvalidParameter("model", model.nbody, "must have at least one hinge (an arm)")
    root = _ancestors(parent, hinge_bodies[0])[-1]
    arm_bodies = {b for b in range(model.nbody) if root in _ancestors(parent, b)}
    dof_body = np.zeros(kin.nv, int)
    for b, dof in enumerate(kin.body_dof):
        if dof >= 0:
            dof_body[dof] = b

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    base = np.array(data.xpos[root])  # the root body is fixed: its position does not depend on q
    geoms, excluded, obstacles = [], [], []
    for g in range(model.ngeom):
        body = int(model.geom_bodyid[g])
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
        if body in arm_bodies:
            a, b, r = _geom_segment(model, g)
            mask = np.zeros(kin.nv)
            for anc in _ancestors(parent, body):
                if kin.body_dof[anc] >= 0:
                    mask[kin.body_dof[anc]] = 1.0
            geoms.append((name, g, body, a, b, r, mask))
        else:
            obstacle = model_obstacle(model, g)
            if obstacle is not None:
                obstacles.append(as_support(obstacle, base))

    samples = _sample_segments(kin, [x[2] for x in geoms], [x[3] for x in geoms], [x[4] for x in geoms])
    kept, kept_samples = [], []
    for geom, ends in zip(geoms, samples, strict=True):
        spread = float(np.max(np.linalg.norm(ends - ends[:1], axis=-1)))
        if spread < _INVARIANT_M:
            excluded.append((geom[0], f"its segment moves {spread:.1e} m over random q: constant distance"))
        else:
            kept.append(geom)
            kept_samples.append(ends)
    pairs = ClearancePairs(
        geom_names=tuple(x[0] for x in kept),
        geom_id=np.array([x[1] for x in kept], int),
        geom_body=np.array([x[2] for x in kept], int),
        geom_a=np.array([x[3] for x in kept], float).reshape(-1, 3),
        geom_b=np.array([x[4] for x in kept], float).reshape(-1, 3),
        geom_radius=np.array([x[5] for x in kept], float),
        geom_dof_mask=np.array([x[6] for x in kept], float).reshape(-1, kin.nv),
        geom_samples=np.array(kept_samples, float).reshape(len(kept), _N_INVARIANT_SAMPLES + 1, 2, 3),
        dof_body=dof_body,
        obstacles=(),
        names=(),
        pair_geom=np.zeros(0, int),
        pair_obstacle=np.zeros(0, int),
        kind=np.zeros(0, int),
        obs_pos=np.zeros((0, 3)),
        obs_rot=np.zeros((0, 3, 3)),
        obs_size=np.zeros((0, 3)),
        excluded=tuple(excluded),
    )
    pairs = _with_obstacles(pairs, obstacles, exclude)
    return add_obstacles(pairs, boxes=boxes, spheres=spheres, planes=planes, exclude=exclude)


def _sample_segments(kin: Kinematics, bodies, a_local, b_local) -> list[np.ndarray]:
    """World segment ends (S, 2, 3) of each geom at q = 0 and at random q in [-pi, pi]^nv."""
    qs = np.random.default_rng(0).uniform(-np.pi, np.pi, size=(kin.nv, _N_INVARIANT_SAMPLES))
    qs = np.concatenate([np.zeros((kin.nv, 1)), qs], axis=1)
    with jax.enable_x64(True):
        frames = forward(kin, jnp.asarray(qs, jnp.float64))
        x, R = np.asarray(frames.x), np.asarray(frames.R)  # (nbody, 3, B), (nbody, 3, 3, B)
    out = []
    for body, a, b in zip(bodies, a_local, b_local, strict=True):
        ends = [(x[body] + np.einsum("ijb,j->ib", R[body], e)).T for e in (a, b)]  # (S, 3) each
        out.append(np.stack(ends, axis=1))
    return out


def _excluded(exclude, geom: str, obstacle: str) -> bool:
    for item in exclude:
        if isinstance(item, str):
            if item == obstacle:
                return True
        elif tuple(item) == (geom, obstacle):
            return True
    return False


def _with_obstacles(pairs: ClearancePairs, new: list[Obstacle], exclude) -> ClearancePairs:
    obstacles = list(pairs.obstacles)
    taken = {o.name for o in obstacles}
    for o in new:
        if o.name in taken:
            raise InvalidParameter("obstacle name", o.name, "must be unique among the scene's obstacles")
        taken.add(o.name)
        obstacles.append(o)
    rows, excluded = [], list(pairs.excluded)
    for oi, o in enumerate(obstacles[len(pairs.obstacles) :], start=len(pairs.obstacles)):
        for gi, gname in enumerate(pairs.geom_names):
            if _excluded(exclude, gname, o.name):
                continue
            if o.kind == PLANE:  # the distance to a plane is constant if both ends keep their height
                heights = pairs.geom_samples[gi] @ o.rot[:, 2]  # (S, 2)
                spread = float(np.max(np.ptp(heights, axis=0)))
                if spread < _INVARIANT_M:
                    excluded.append((f"{gname}|{o.name}", f"height moves {spread:.1e} m: constant distance"))
                    continue
            rows.append((o.kind, oi, gi))
    keep_old = [i for i in range(len(pairs.names)) if not _excluded(exclude, *pairs.names[i].split("|", 1))]
    rows += [(int(pairs.kind[i]), int(pairs.pair_obstacle[i]), int(pairs.pair_geom[i])) for i in keep_old]
    rows.sort(key=lambda r: (PAIR_ORDER.index(r[0]), r[1], r[2]))
    return pairs._replace(
        obstacles=tuple(obstacles),
        names=tuple(f"{pairs.geom_names[g]}|{obstacles[o].name}" for _, o, g in rows),
        pair_geom=np.array([g for _, _, g in rows], int),
        pair_obstacle=np.array([o for _, o, _ in rows], int),
        kind=np.array([k for k, _, _ in rows], int),
        obs_pos=np.array([obstacles[o].pos for _, o, _ in rows], float).reshape(-1, 3),
        obs_rot=np.array([obstacles[o].rot for _, o, _ in rows], float).reshape(-1, 3, 3),
        obs_size=np.array([obstacles[o].size for _, o, _ in rows], float).reshape(-1, 3),
        excluded=tuple(excluded),
    )


def add_obstacles(pairs: ClearancePairs, *, boxes=(), spheres=(), planes=(), exclude=()) -> ClearancePairs:
    """``pairs`` with user obstacles added (each against every arm geom, minus ``exclude``).

    boxes: mappings {"name", "pos" (3,) m, "half_size" (3,) m > 0, optional "rot" (3, 3)};
    spheres: {"name", "pos" (3,) m, "radius" m > 0}; planes: {"name", "point" (3,) m, "normal" (3,),
    nonzero; the obstacle is the half-space on the side opposite the normal}. Raises InvalidParameter on
    a bad value, naming it and the rule (:func:`bcijax.ik.obstacles.user_obstacles`).
    """
    new = user_obstacles(boxes=boxes, spheres=spheres, planes=planes)
    if not new:
        return pairs
    return _with_obstacles(pairs, new, exclude)
