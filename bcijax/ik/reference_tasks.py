"""The IK's set-based tasks in NumPy and MuJoCo C, independent of :mod:`bcijax.ik.tasks` and
:mod:`bcijax.ik.clearance`: the oracle the tests (and :mod:`bcijax.ik.reference`) compare against.

:func:`set_tasks` gives the values, gradient rows and thresholds of every set-based task in the order of
:func:`bcijax.ik.tasks.task_layout` (its row names say which pair each row is):

- joint limits: ``q_i - lower_i - margin`` and ``upper_i - margin - q_i``, gradient ``+-e_i``;
- clearance pairs ("geom|obstacle"): ``mj_geomDistance(geom, obstacle) - clearance_m``. The distances
  come from a probe model built with ``mujoco.MjSpec``: every obstacle of the pairs as a world geom
  (a scene geom at the pose MuJoCo's ``mj_kinematics`` gives it, a cylinder as the capsule of the same
  radius and half-length; a user obstacle as given), and every arm geom as a geom of the same type and
  size on a mocap body placed at the arm geom's ``geom_xpos`` / ``geom_xmat`` for ``q``;
- the capsules' far ends ("geom@far|obstacle"): the larger of the same distances for a sphere of the
  capsule's radius at each end of its axis (local ``z = -half`` and ``+half``), on the same mocap body;
- spheres ("geom|sphere{k}"): ``|p* - c| - radius - r``, the closest point ``p*`` of the arm geom's
  segment (from MuJoCo's geom frame) to the centre ``c`` in closed form;
- box faces: the tool site's position (``site_xpos``) against ``box_min_m`` / ``box_max_m``, gradient
  rows from ``mj_jacSite``.

The gradients of the distances are **central finite differences** on ``q`` (step ``fd_step_rad``), not
an analytic Jacobian. Where a capsule penetrates a box deeper than its radius, ``mj_geomDistance``
differs from :mod:`bcijax.ik.clearance` (docs/ik.md); compare there only with that in mind.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from bcijax.errors import BcijaxError
from bcijax.ik.model import IKModel, IKParams
from bcijax.ik.tasks import task_layout

FD_STEP_RAD = 1e-5  # G within ~1e-8 of the analytic rows (mj_geomDistance of capsules is that close)
_CYLINDER_AS_CAPSULE = {int(mujoco.mjtGeom.mjGEOM_CYLINDER): int(mujoco.mjtGeom.mjGEOM_CAPSULE)}


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, np.float64).ravel())
    return q


def _geom_id(mj: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, name)


@functools.lru_cache(maxsize=16)
def _probe(mj: mujoco.MjModel, model: IKModel):
    """(probe MjModel, arm geom ids in ``mj``, arm geom ids in the probe, their mocap ids, obstacle geom
    ids in the probe by name) for the pairs of ``model``; cached per (MjModel object, model)."""
    data = mujoco.MjData(mj)
    mujoco.mj_kinematics(mj, data)
    spec = mujoco.MjSpec()
    pairs = model.pairs
    obstacle_probe = {}
    for o in pairs.obstacles:
        g = _geom_id(mj, o.name)
        if g >= 0:  # a scene geom: MuJoCo's own type, size and world pose
            gtype = int(mj.geom_type[g])
            kind = _CYLINDER_AS_CAPSULE.get(gtype, gtype)
            size, pos, rot = np.array(mj.geom_size[g]), data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)
        elif o.kind == 0:  # user plane: point, frame with the normal as z
            kind, size, pos, rot = int(mujoco.mjtGeom.mjGEOM_PLANE), np.array([0.0, 0.0, 1.0]), o.pos, o.rot
        elif o.kind == 1:  # user box: half-sizes
            kind, size, pos, rot = int(mujoco.mjtGeom.mjGEOM_BOX), o.size, o.pos, o.rot
        else:  # user sphere
            kind, size, pos, rot = (
                int(mujoco.mjtGeom.mjGEOM_SPHERE),
                np.array([o.size[0], 0, 0]),
                o.pos,
                o.rot,
            )
        spec.worldbody.add_geom(
            name=f"obstacle:{o.name}", type=mujoco.mjtGeom(kind), size=size, pos=pos, quat=_quat(rot)
        )
        obstacle_probe[o.name] = len(obstacle_probe)
    arm = []
    for name in pairs.geom_names:
        g = _geom_id(mj, name)
        gtype = int(mj.geom_type[g])
        body = spec.worldbody.add_body(name=f"probe:{name}", mocap=True)
        body.add_geom(
            name=f"arm:{name}",
            type=mujoco.mjtGeom(_CYLINDER_AS_CAPSULE.get(gtype, gtype)),
            size=np.array(mj.geom_size[g]),
        )
        if gtype != int(mujoco.mjtGeom.mjGEOM_SPHERE) and mj.geom_size[g][1] > 0:  # the capsule's ends
            for end, z in (("a", -1.0), ("b", 1.0)):
                body.add_geom(
                    name=f"arm:{name}@{end}",
                    type=mujoco.mjtGeom.mjGEOM_SPHERE,
                    size=np.array([mj.geom_size[g][0], 0.0, 0.0]),
                    pos=np.array([0.0, 0.0, z * mj.geom_size[g][1]]),
                )
        arm.append(g)
    probe = spec.compile()
    obstacle_ids = {
        n: mujoco.mj_name2id(probe, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle:{n}") for n in obstacle_probe
    }
    arm_ids = {
        n: mujoco.mj_name2id(probe, mujoco.mjtObj.mjOBJ_GEOM, f"arm:{n}")
        for g in pairs.geom_names
        for n in (g, f"{g}@a", f"{g}@b")
    }
    mocap = [int(probe.body_mocapid[probe.geom_bodyid[arm_ids[n]]]) for n in pairs.geom_names]
    return probe, arm, arm_ids, mocap, obstacle_ids


def _distances(mj, model, params, q):
    """(clearance pair distances minus the margin, then the capsules' far ends' (P + E,), sphere
    distances (K * G,)) at ``q``."""
    pairs = model.pairs
    data = mujoco.MjData(mj)
    data.qpos[: len(q)] = q
    mujoco.mj_kinematics(mj, data)
    clearance_m = float(np.asarray(params.clearance_m))
    layout = task_layout(model)
    names = layout.names[layout.rows("clearance").start : layout.rows("far_ends").stop]
    out_pairs = np.zeros(len(names))
    if len(names):
        probe, arm, arm_ids, mocap, obstacle_ids = _probe(mj, model)
        pdata = mujoco.MjData(probe)
        for g, m in zip(arm, mocap, strict=True):
            pdata.mocap_pos[m] = data.geom_xpos[g]
            pdata.mocap_quat[m] = _quat(data.geom_xmat[g].reshape(3, 3))
        mujoco.mj_kinematics(probe, pdata)
        for i, name in enumerate(names):
            geom, obstacle = name.split("|", 1)
            probes = [f"{geom[:-4]}@a", f"{geom[:-4]}@b"] if geom.endswith("@far") else [geom]
            d = max(
                mujoco.mj_geomDistance(probe, pdata, arm_ids[g], obstacle_ids[obstacle], 10.0, None)
                for g in probes
            )
            out_pairs[i] = d - clearance_m
    centers = np.asarray(params.sphere_centers_m, np.float64).reshape(-1, 3)
    radii = np.asarray(params.sphere_radii_m, np.float64).reshape(-1)
    out_spheres = []
    for c, rho in zip(centers, radii, strict=True):
        for name in pairs.geom_names:
            g = _geom_id(mj, name)
            centre, axis = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)[:, 2]
            half = 0.0 if mj.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE else float(mj.geom_size[g][1])
            a, b = centre - half * axis, centre + half * axis
            t = 0.0 if half == 0 else float(np.clip((c - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0))
            out_spheres.append(np.linalg.norm(a + t * (b - a) - c) - rho - float(mj.geom_size[g][0]))
    return out_pairs, np.array(out_spheres)


def set_tasks(
    mj: mujoco.MjModel, model: IKModel, params: IKParams, q: np.ndarray, fd_step_rad: float = FD_STEP_RAD
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(sigma (n,), G (n, nv), threshold (n,))`` of every set-based task at ``q`` (nv,) rad, in the
    order of :func:`bcijax.ik.tasks.task_layout` (``params`` unbatched). See the module docstring."""
    q = np.asarray(q, np.float64)
    nv = mj.nv
    p = {k: float(v) for k, v in params._asdict().items() if np.ndim(v) == 0}
    sigma, G, threshold = [], [], []
    for i, lo in zip(model.limited, model.lower, strict=True):
        sigma.append(q[i] - lo - p["joint_margin_rad"])
        G.append(np.eye(nv)[i])
        threshold.append(p["joint_activation_rad"])
    for i, hi in zip(model.limited, model.upper, strict=True):
        sigma.append(hi - p["joint_margin_rad"] - q[i])
        G.append(-np.eye(nv)[i])
        threshold.append(p["joint_activation_rad"])

    d_pairs, d_spheres = _distances(mj, model, params, q)
    plus, minus = [], []
    for j in range(nv):
        e = np.zeros(nv)
        e[j] = fd_step_rad
        plus.append(np.concatenate(_distances(mj, model, params, q + e)))
        minus.append(np.concatenate(_distances(mj, model, params, q - e)))
    fd = ((np.array(plus) - np.array(minus)) / (2 * fd_step_rad)).T  # (P + K G, nv)
    sigma.extend(d_pairs)
    sigma.extend(d_spheres)
    G.extend(fd)
    threshold.extend([p["clearance_activation_m"]] * len(d_pairs))
    threshold.extend([p["sphere_activation_m"]] * len(d_spheres))

    if model.workspace_box:
        data = mujoco.MjData(mj)
        data.qpos[:nv] = q
        mujoco.mj_kinematics(mj, data)
        mujoco.mj_comPos(mj, data)
        jacp = np.zeros((3, nv))
        mujoco.mj_jacSite(mj, data, jacp, None, model.tool_site)
        pos = data.site_xpos[model.tool_site]
        lo, hi = np.asarray(params.box_min_m, np.float64), np.asarray(params.box_max_m, np.float64)
        for axis in range(3):
            sigma.append(pos[axis] - lo[axis])
            G.append(jacp[axis].copy())
        for axis in range(3):
            sigma.append(hi[axis] - pos[axis])
            G.append(-jacp[axis].copy())
        threshold.extend([p["box_activation_m"]] * 6)
    sigma, G, threshold = np.array(sigma), np.array(G).reshape(-1, nv), np.array(threshold)
    n_set = task_layout(model, len(np.asarray(params.sphere_radii_m).reshape(-1))).n_set
    if sigma.shape != (n_set,):  # the layout's order, row for row
        raise BcijaxError(f"reference set tasks: {sigma.shape[0]} rows, the layout has {n_set}")
    return sigma, G, threshold
