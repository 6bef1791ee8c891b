"""The set-based tasks of the IK: their values ``sigma`` (the set is ``sigma >= 0``), gradient rows and
activation thresholds, in a fixed order described by a named :class:`TaskLayout`.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.ik import clearance as arm_clearance
from bcijax.ik import kinematics
from bcijax.ik.model import IKModel, IKParams


@dataclasses.dataclass(frozen=True)
class TaskLayout:
    """Where each kind of set-based task sits in the set-task vector (static, from the :class:`IKModel`).

    Rows, in order: ``joint_lower`` (the lower limit of each ``model.limited[j]``), ``joint_upper``,
    ``clearance`` (one row per clearance pair, ``model.pairs.names``, "geom|obstacle"),
    ``far_ends`` (for each pair of a capsule of nonzero length and an obstacle with faces, the end of
    its segment farther from the obstacle, "geom@far|obstacle", :func:`far_end_names`), ``spheres``
    (for each sphere k, one row per arm geom, "geom|sphere{k}"), ``box`` (the tool's six faces, with
    ``workspace_box``).
    ``groups`` maps every kind to its rows (always all six, possibly empty); ``names`` labels every row.
    """

    n_set: int
    joint_lower: slice
    joint_upper: slice
    groups: tuple[tuple[str, slice], ...]
    names: tuple[str, ...]

    @property
    def n_limited(self) -> int:
        return self.joint_lower.stop - self.joint_lower.start

    @property
    def joints(self) -> slice:
        """Both joint-limit blocks (lower then upper)."""
        return slice(self.joint_lower.start, self.joint_upper.stop)

    @property
    def cartesian(self) -> slice:
        """Every task after the joint limits (clearance pairs, spheres, box faces)."""
        return slice(self.joint_upper.stop, self.n_set)

    @property
    def distances(self) -> slice:
        """The surface-distance rows: clearance pairs, their segment ends, then spheres (sigma in m
        above the margin)."""
        return slice(self.rows("clearance").start, self.rows("spheres").stop)

    def rows(self, kind: str) -> slice:
        """The rows of one kind of task (a name of ``groups``)."""
        groups = dict(self.groups)
        if kind not in groups:
            raise KeyError(f"unknown task kind {kind!r} (kinds: {', '.join(groups)})")
        return groups[kind]

    def index(self, name: str) -> int:
        """The row of the task called ``name`` (an entry of ``names``, e.g. "link3|table")."""
        return self.names.index(name)

    def obstacle_rows(self, obstacle: str) -> np.ndarray:
        """(k,) int: the rows of every distance task against ``obstacle`` (a scene, user or sphere name),
        the segment ends' rows included."""
        return np.array([i for i, n in enumerate(self.names) if n.split("|")[-1] == obstacle], int)


def far_end_names(pairs: arm_clearance.ClearancePairs) -> tuple[str, ...]:
    """The names of the far-end rows ("geom@far|obstacle"), one for each pair of
    :func:`bcijax.ik.clearance.far_end_pairs`: the end of the capsule farther from the obstacle, a
    set-based task of its own beside its pair (why: :func:`bcijax.ik.clearance.clearance_with_far_ends`)."""
    names = []
    for k in arm_clearance.far_end_pairs(pairs):
        geom, obstacle = pairs.names[k].split("|", 1)
        names.append(f"{geom}@far|{obstacle}")
    return tuple(names)


def task_layout(model: IKModel, n_spheres: int = 0) -> TaskLayout:
    """The :class:`TaskLayout` of :func:`set_tasks` for ``model`` and ``n_spheres`` spherical obstacles."""
    n = len(model.limited)
    groups, names, row = [], [], 0

    def add(kind, labels):
        nonlocal row
        groups.append((kind, slice(row, row + len(labels))))
        names.extend(labels)
        row += len(labels)

    add("joint_lower", [f"joint{i}_lower" for i in model.limited])
    add("joint_upper", [f"joint{i}_upper" for i in model.limited])
    add("clearance", list(model.pairs.names))
    add("far_ends", list(far_end_names(model.pairs)))
    add("spheres", [f"{g}|sphere{k}" for k in range(n_spheres) for g in model.pairs.geom_names])
    add(
        "box",
        [f"box_{side}_{axis}" for side in ("min", "max") for axis in "xyz"] if model.workspace_box else [],
    )
    return TaskLayout(row, slice(0, n), slice(n, 2 * n), tuple(groups), tuple(names))


class SetTasks(NamedTuple):
    """Values, gradients and activation thresholds of every set-based task (fixed order)."""

    sigma: jax.Array  # (n_set,) task values; the set is sigma >= 0
    G: jax.Array  # (n_set, nv) gradient rows d sigma / d q
    threshold: jax.Array  # (n_set,) activation thresholds a_j


def _sphere_tasks(model: IKModel, params: IKParams, q: jax.Array):
    """Surface distance (n_obs * G, ...) and its Jacobian (n_obs * G, nv, ...) of every arm geom (capsule
    ``A B``, radius ``r``) to every sphere (centre ``c``, radius ``rho``): ``|p* - c| - rho - r`` with
    ``p* = A + clip((c - A).(B - A) / |B - A|^2, 0, 1) (B - A)``; gradient ``n^T J_p(p*)``, ``n`` the unit
    vector from ``c`` to ``p*`` (0 where ``p* = c``)."""
    pairs = model.pairs
    batch = q.shape[1:]
    nb = len(batch)
    frames = kinematics.forward(model.kin, q)
    A, B = arm_clearance.segment_ends(pairs, frames)  # (G, 3, ...)
    c = params.sphere_centers_m.reshape(-1, 1, 3, *(1,) * nb)  # (K, 1, 3, 1...)
    rho = params.sphere_radii_m.reshape(-1, 1, *(1,) * nb)  # (K, 1, 1...)
    ab = (B - A)[None]  # (1, G, 3, ...)
    length2 = jnp.sum(ab * ab, axis=2)
    t = jnp.sum((c - A[None]) * ab, axis=2) / jnp.where(length2 > 0, length2, 1.0)
    t = jnp.where(length2 > 0, jnp.clip(t, 0.0, 1.0), 0.0)  # (K, G, ...)
    p = A[None] + t[:, :, None] * ab  # (K, G, 3, ...)
    d = p - c
    dist = jnp.sqrt(jnp.sum(d * d, axis=2))
    safe = jnp.where(dist > 1e-12, dist, 1.0)
    n = jnp.where(dist[:, :, None] > 1e-12, d / safe[:, :, None], 0.0)
    radius = jnp.asarray(pairs.geom_radius, q.dtype).reshape(1, -1, *(1,) * nb)
    n_geoms = len(pairs.geom_names)
    n_rows = c.shape[0] * n_geoms
    rows = (n_rows, 3, *batch)  # (K, G) flattened, sphere-major
    geoms = np.tile(np.arange(n_geoms), c.shape[0])
    jac = arm_clearance.distance_jacobian(pairs, frames, geoms, p.reshape(rows), n.reshape(rows))
    return (dist - rho - radius).reshape(n_rows, *batch), jac


def set_tasks(
    model: IKModel, params: IKParams, q: jax.Array, tool: tuple[jax.Array, jax.Array] | None = None
) -> SetTasks:
    """All set-based tasks, in the order of :func:`task_layout`.

    Joint limits (lower then upper, for each limited joint, minus ``joint_margin_rad``); then each
    clearance pair's surface distance minus ``clearance_m`` (:func:`bcijax.ik.clearance.clearance`,
    gradient the distance Jacobian, threshold ``clearance_activation_m``); then the same for the
    far ends of the capsules against faces (:func:`far_end_names`); then each sphere's surface
    distance to each arm geom (``|p* - c| - radius - r``, the radius holding the margin); then the
    tool's box faces. ``tool``: the tool's (position (3, ...), position Jacobian (3, nv, ...)), when
    the caller has computed them (only the box faces use it).

    ``q`` may carry trailing batch axes, (nv, ...), as in :mod:`bcijax.ik.kinematics`; the outputs
    then have them too: ``sigma`` (n_set, ...), ``G`` (n_set, nv, ...). With batch axes the obstacle
    and box parameters are shared by the batch (vmap for per-arm obstacles).
    """
    nv = model.kin.nv
    batch = q.shape[1:]
    expand = (slice(None),) + (None,) * len(batch)  # (k,) -> (k, 1, ...): broadcast over the batch
    eye = jnp.eye(nv, dtype=q.dtype)
    idx = np.array(model.limited, dtype=np.int32)
    lower = jnp.asarray(model.lower, q.dtype)[expand] + params.joint_margin_rad
    upper = jnp.asarray(model.upper, q.dtype)[expand] - params.joint_margin_rad
    unit = jnp.broadcast_to(eye[idx][(...,) + (None,) * len(batch)], (idx.size, nv, *batch))
    sigma = [q[idx] - lower, upper - q[idx]]
    G = [unit, -unit]
    thresholds = [jnp.broadcast_to(params.joint_activation_rad, (2 * idx.size, *batch))]
    n_pairs = len(model.pairs.names)
    if n_pairs:
        c, e = arm_clearance.clearance_with_far_ends(model.kin, model.pairs, q)  # one pass for both
        sigma.append(c.distance_m - params.clearance_m)
        G.append(c.jacobian)
        thresholds.append(jnp.broadcast_to(params.clearance_activation_m, (n_pairs, *batch)))
        if e.distance_m.shape[0]:  # the capsules' far ends against faces (far_end_names)
            sigma.append(e.distance_m - params.clearance_m)
            G.append(e.jacobian)
            thresholds.append(jnp.broadcast_to(params.clearance_activation_m, e.distance_m.shape))
    n_obs = params.sphere_radii_m.shape[-1]
    if n_obs and len(model.pairs.geom_names):
        d, jac = _sphere_tasks(model, params, q)
        sigma.append(d)
        G.append(jac)
        thresholds.append(jnp.broadcast_to(params.sphere_activation_m, (d.shape[0], *batch)))
    if model.workspace_box:  # the tool's faces of the box: p - box_min >= 0, box_max - p >= 0
        if tool is None:
            p_tool, _, J_tool = kinematics.site_jacobian(model.kin, q, model.tool_site)
            tool = (p_tool, J_tool[:3])
        p_tool, J_tool = tool
        sigma += [p_tool - params.box_min_m[expand], params.box_max_m[expand] - p_tool]
        G += [J_tool, -J_tool]
        thresholds.append(jnp.broadcast_to(params.box_activation_m, (6, *batch)))
    return SetTasks(jnp.concatenate(sigma), jnp.concatenate(G), jnp.concatenate(thresholds))
