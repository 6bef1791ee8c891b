"""The IK's parameters and model: :class:`IKParams` (gains and thresholds, traced, vmappable) and
:class:`IKModel` (the robot's static structure and limits, read from its MuJoCo model), and the
composition of the hierarchy (:data:`LEVELS`).
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bcijax.errors import InvalidParameter, check_range
from bcijax.ik import clearance as arm_clearance
from bcijax.ik import kinematics
from bcijax.params import ParamSpec, Real, Rule, UnknownKey
from bcijax.robots import arm_limits


class IKParams(NamedTuple):
    """Gains and thresholds of the IK; every leaf may carry batch axes (vmap over them)."""

    k_pos: jax.Array  # () 1/s, gain of the position task, > 0
    k_ori: jax.Array  # () 1/s, gain of the orientation task, >= 0
    damping_max: jax.Array  # () lambda_max of the variable damping, >= 0
    damping_eps: jax.Array  # () eps: singular values below it are damped, > 0
    joint_margin_rad: jax.Array  # () rad, safety margin kept inside each joint limit, >= 0
    joint_activation_rad: jax.Array  # () rad, a joint-limit task activates this close to its margin, > 0
    clearance_m: jax.Array  # () m, surface distance every arm geom keeps from every static obstacle, >= 0
    clearance_activation_m: jax.Array  # () m, a clearance task activates this far outside clearance_m, > 0
    sphere_centers_m: jax.Array  # (n_obs, 3) m, spherical obstacles (world frame), kept from every arm geom
    sphere_radii_m: jax.Array  # (n_obs,) m, their radii plus the surface distance to keep, > 0
    sphere_activation_m: jax.Array  # () m, a sphere task activates this far outside its radius, > 0
    box_min_m: jax.Array  # (3,) m, lower corner of the tool's workspace box (world frame)
    box_max_m: jax.Array  # (3,) m, upper corner (the box tasks exist only with IKModel.workspace_box)
    box_activation_m: jax.Array  # () m, a box face's task activates this close to the face, > 0
    dt_s: jax.Array  # () s, control period (one-step look-ahead of the set-based tasks), > 0
    rank_tol: jax.Array  # () singular values below this count as zero in the projectors, > 0
    activation_hysteresis: jax.Array  # () >= 0: an active task stays a candidate up to (1 + h) a_j


#: The rules of :class:`IKParams` (one table for the constructor and the parameter files).
IK_SPEC = ParamSpec(
    IKParams,
    {
        "k_pos": Real(0.0, lo_open=True),
        "k_ori": Real(0.0),
        "damping_max": Real(0.0),
        "damping_eps": Real(0.0, lo_open=True),
        "joint_margin_rad": Real(0.0),
        "joint_activation_rad": Real(0.0, lo_open=True),
        "clearance_m": Real(0.0),
        "clearance_activation_m": Real(0.0, lo_open=True),
        "sphere_centers_m": Real(shape=(None, 3)),
        "sphere_radii_m": Real(0.0, lo_open=True, shape=(None,)),
        "sphere_activation_m": Real(0.0, lo_open=True),
        "box_min_m": Real(shape=(3,)),
        "box_max_m": Real(shape=(3,)),
        "box_activation_m": Real(0.0, lo_open=True),
        "dt_s": Real(0.0, lo_open=True),
        "rank_tol": Real(0.0, lo_open=True),
        "activation_hysteresis": Real(0.0),
    },
    rules=[
        Rule(("box_min_m", "box_max_m"), lambda lo, hi: lo < hi, "box_min_m must be below box_max_m"),
        Rule(
            ("sphere_centers_m", "sphere_radii_m"),
            lambda c, r: np.full(c.shape[:-2], c.shape[-2] == r.shape[-1]),
            "sphere_centers_m (n_obs, 3) and sphere_radii_m (n_obs,) must give one radius per sphere",
        ),
    ],
)


def ik_params(
    k_pos: float = 2.0,
    k_ori: float = 2.0,
    damping_max: float = 0.05,
    damping_eps: float = 0.02,
    joint_margin_rad: float = 0.0,
    joint_activation_rad: float = 0.05,
    clearance_m: float = 0.02,
    clearance_activation_m: float = 0.03,
    sphere_centers_m=None,
    sphere_radii_m=None,
    sphere_activation_m: float = 0.03,
    box_min_m=(-2.0, -2.0, -2.0),
    box_max_m=(2.0, 2.0, 2.0),
    box_activation_m: float = 0.03,
    dt_s: float = 0.02,
    rank_tol: float = 1e-6,
    activation_hysteresis: float = 0.0,
    dtype: jnp.dtype = jnp.float32,
) -> IKParams:
    """Validated :class:`IKParams` (rules: :data:`IK_SPEC`); scalars or arrays that broadcast, the
    obstacles (n_obs, 3) and (n_obs,) (none by default), the box corners 3-vectors."""
    values = dict(
        k_pos=k_pos,
        k_ori=k_ori,
        damping_max=damping_max,
        damping_eps=damping_eps,
        joint_margin_rad=joint_margin_rad,
        joint_activation_rad=joint_activation_rad,
        clearance_m=clearance_m,
        clearance_activation_m=clearance_activation_m,
        sphere_centers_m=np.zeros((0, 3)) if sphere_centers_m is None else sphere_centers_m,
        sphere_radii_m=np.zeros(0) if sphere_radii_m is None else sphere_radii_m,
        sphere_activation_m=sphere_activation_m,
        box_min_m=box_min_m,
        box_max_m=box_max_m,
        box_activation_m=box_activation_m,
        dt_s=dt_s,
        rank_tol=rank_tol,
        activation_hysteresis=activation_hysteresis,
    )
    return IK_SPEC.build(values, dtype)


class StaticPairs:
    """A :class:`~bcijax.ik.clearance.ClearancePairs` (NumPy arrays) made hashable by its content.

    jit's static arguments need ``__hash__`` and ``__eq__``; two descriptions with the same names and
    the same array bytes are equal (a content digest), so an :class:`IKModel` rebuilt from the same
    MJCF and obstacles hits the same jit cache entry.
    """

    __slots__ = ("digest", "pairs")

    def __init__(self, pairs: arm_clearance.ClearancePairs):
        object.__setattr__(self, "pairs", pairs)
        object.__setattr__(self, "digest", _digest(pairs))

    def __setattr__(self, name, value):
        raise AttributeError("StaticPairs is immutable")

    def __hash__(self) -> int:
        return hash(self.digest)

    def __eq__(self, other) -> bool:
        return isinstance(other, StaticPairs) and other.digest == self.digest

    def __repr__(self) -> str:
        return f"StaticPairs({len(self.pairs.names)} pairs, {self.digest[:12]})"


def _digest(value) -> str:
    h = hashlib.sha256()

    def feed(x):
        if isinstance(x, np.ndarray):
            h.update(f"a{x.dtype.str}{x.shape}".encode())
            h.update(np.ascontiguousarray(x).tobytes())
        elif isinstance(x, tuple | list):  # NamedTuples too
            h.update(f"t{len(x)}(".encode())
            for item in x:
                feed(item)
            h.update(b")")
        else:
            h.update(f"{type(x).__name__}:{x!r};".encode())

    feed(value)
    return h.hexdigest()


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class IKModel:
    """What the IK needs from the robot model: static (compile-time) structure and limits."""

    kin: kinematics.Kinematics
    tool_site: int  # the controlled site
    limited: tuple[int, ...]  # indices of the joints with position limits
    lower: tuple[float, ...]  # rad, lower limits of those joints
    upper: tuple[float, ...]  # rad, upper limits of those joints
    vmax: tuple[float, ...]  # rad/s, velocity limit of every joint
    static_pairs: StaticPairs  # the arm geoms and the (arm geom, static obstacle) clearance pairs
    amax: tuple[float, ...] | None = None  # rad/s^2, acceleration limit of every joint (None: no limit)
    levels: tuple[str, ...] = ("pose",)  # equality tasks below the set-based ones, highest first (LEVELS)
    law: str = "srmtp"  # "srmtp" (Moe et al.) or "recursive" (Siciliano-Slotine), see the module docstring
    workspace_box: bool = False  # keep the tool inside params.box_min_m .. box_max_m (6 more set tasks)
    clearance: bool = True  # the clearance pairs are set tasks (False: static_pairs holds no pairs)
    solver: str = "svd"  # "svd" (this module, the reference) or "cholesky" (bcijax.ik.fast, batched)
    mode_search: str = "ordered"  # "ordered" (Moe et al.) or "greedy", see bcijax.ik.modes

    @property
    def pairs(self) -> arm_clearance.ClearancePairs:
        """The clearance description: arm geoms (also used by the spheres) and the pairs that are tasks."""
        return self.static_pairs.pairs


LEVELS = {"pose": slice(0, 6), "position": slice(0, 3), "orientation": slice(3, 6)}  # rows of [J_p; J_o]
MODE_SEARCHES = ("ordered", "greedy")  # IKModel.mode_search: Moe et al.'s ordered search, or the old rule


def check_levels(levels) -> tuple[str, ...]:
    """Validated equality-task hierarchy: names from :data:`LEVELS`, each pose row in at most one level."""
    levels = tuple(levels)
    if not levels or any(name not in LEVELS for name in levels):
        raise InvalidParameter("levels", levels, f"must be a non-empty sequence of {sorted(LEVELS)}")
    rows = [r for name in levels for r in range(6)[LEVELS[name]]]
    if len(rows) != len(set(rows)):
        raise InvalidParameter("levels", levels, "must not repeat a task ('pose' already holds both halves)")
    return levels


_OBSTACLE_KEYS = {
    "boxes": ({"name", "pos", "size"}, {"quat", "rot"}),
    "spheres": ({"name", "pos", "radius"}, set()),
    "planes": ({"name", "point", "normal"}, set()),
}


def _check_keys(path: str, entry, required: set[str], optional: set[str]) -> None:
    if not isinstance(entry, Mapping):
        raise InvalidParameter(path, type(entry).__name__, "must be a mapping (e.g. a parameter file table)")
    for key in entry:
        if key not in required | optional:
            raise UnknownKey(path, str(key), sorted(required | optional))
    missing = sorted(required - set(entry))
    if missing:
        raise InvalidParameter(path, sorted(entry), f"must give {', '.join(missing)} (required keys)")


def _quat_to_rot(name: str, quat) -> np.ndarray:
    q = check_range(name, quat).reshape(-1)
    if q.size != 4 or abs(float(np.linalg.norm(q)) - 1.0) > 1e-6:
        raise InvalidParameter(
            name, q.tolist(), "must be a unit quaternion (w, x, y, z), |q| = 1 within 1e-6"
        )
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q / np.linalg.norm(q))  # normalised: an exact rotation
    return R.reshape(3, 3)


def check_obstacles(obstacles) -> dict[str, list[dict]]:
    """Validated user obstacles for :func:`ik_model`, as :func:`bcijax.ik.clearance.add_obstacles` takes them.

    ``obstacles`` is plain data (a parameter file's table): ``{"boxes": [...], "spheres": [...],
    "planes": [...]}`` (every key optional), world frame, metres:

    - box: ``{"name", "pos": (3,), "size": (3,) half-sizes > 0 (as MJCF's box size)}`` and optionally
      ``"quat": (w, x, y, z)`` (unit) or ``"rot": (3, 3)`` (a rotation; not both);
    - sphere: ``{"name", "pos": (3,), "radius": > 0}``;
    - plane: ``{"name", "point": (3,), "normal": (3,) nonzero}``; the obstacle is the half-space on
      the side opposite the normal.

    Raises :class:`~bcijax.errors.InvalidParameter` (or :class:`~bcijax.params.UnknownKey`) naming the
    entry, the value and the rule.
    """
    if obstacles is None:
        return {"boxes": [], "spheres": [], "planes": []}
    _check_keys("obstacles", obstacles, set(), set(_OBSTACLE_KEYS))
    out = {}
    for kind, (required, optional) in _OBSTACLE_KEYS.items():
        entries = obstacles.get(kind, ())
        if isinstance(entries, Mapping) or isinstance(entries, str) or not isinstance(entries, Sequence):
            raise InvalidParameter(f"obstacles.{kind}", type(entries).__name__, "must be a list of mappings")
        out[kind] = []
        for i, entry in enumerate(entries):
            path = f"obstacles.{kind}[{i}]"
            _check_keys(path, entry, required, optional)
            name = entry["name"]
            if not isinstance(name, str) or not name or "|" in name:
                raise InvalidParameter(f"{path}.name", name, "must be a non-empty string without '|'")
            pos_key = "point" if kind == "planes" else "pos"
            pos = check_range(f"{path}.{pos_key}", entry[pos_key])
            if pos.shape != (3,):
                raise InvalidParameter(f"{path}.{pos_key}", pos.tolist(), "must be a 3-vector (m)")
            if kind == "boxes":
                if "quat" in entry and "rot" in entry:
                    raise InvalidParameter(path, sorted(entry), "must give at most one of quat and rot")
                size = check_range(f"{path}.size", entry["size"], 0.0, lo_open=True)
                if size.shape != (3,):
                    raise InvalidParameter(f"{path}.size", size.tolist(), "must be 3 half-sizes (m)")
                rot = _quat_to_rot(f"{path}.quat", entry["quat"]) if "quat" in entry else entry.get("rot")
                box = {"name": name, "pos": pos, "half_size": size}
                out[kind].append(box if rot is None else box | {"rot": rot})
            elif kind == "spheres":
                radius = check_range(f"{path}.radius", entry["radius"], 0.0, lo_open=True)
                if radius.shape != ():
                    raise InvalidParameter(f"{path}.radius", radius.tolist(), "must be a scalar (m)")
                out[kind].append({"name": name, "pos": pos, "radius": float(radius)})
            else:
                normal = check_range(f"{path}.normal", entry["normal"])
                if normal.shape != (3,):
                    raise InvalidParameter(f"{path}.normal", normal.tolist(), "must be a 3-vector")
                out[kind].append({"name": name, "point": pos, "normal": normal})
    return out


def _check_exclude(exclude, geom_names: set[str], obstacle_names: set[str]) -> tuple:
    """``exclude`` as build_pairs takes it; every name must exist (a typo would silently keep a pair)."""
    if isinstance(exclude, str):
        exclude = (exclude,)
    out = []
    for i, item in enumerate(exclude):
        if isinstance(item, str):
            if item not in obstacle_names:
                raise InvalidParameter(
                    f"exclude[{i}]", item, f"must name an obstacle ({', '.join(sorted(obstacle_names))})"
                )
            out.append(item)
            continue
        item = tuple(item)
        if len(item) != 2 or item[0] not in geom_names or item[1] not in obstacle_names:
            raise InvalidParameter(
                f"exclude[{i}]",
                item,
                f"must be an obstacle name or (arm geom, obstacle): geoms {sorted(geom_names)}, "
                f"obstacles {sorted(obstacle_names)}",
            )
        out.append(item)
    return tuple(out)


def ik_model(
    model,
    tool_site: str,
    levels: tuple[str, ...] = ("pose",),
    law: str = "srmtp",
    workspace_box: bool = False,
    clearance: bool = True,
    obstacles: Mapping | None = None,
    exclude: Sequence = (),
    solver: str = "svd",
    accel_max_rad_s2=None,
    mode_search: str = "ordered",
) -> IKModel:
    """:class:`IKModel` of a MuJoCo model: limits and collision geometry read from it, the tool site by name.

    The hierarchy is composed here: the set-based tasks (joint limits always; the whole-arm clearance
    pairs if ``clearance``; spheres as given by the parameters, against every arm geom; the box faces
    if ``workspace_box``) on top, then the equality tasks ``levels`` in priority order, e.g.
    ``("pose",)``, ``("position", "orientation")``, ``("orientation", "position")`` or
    ``("position",)`` (orientation left free).

    Clearance pairs (:func:`bcijax.ik.clearance.build_pairs`): every moving collision geom of the arm
    against every collidable geom of the scene (the table and the bottle of ``jaco2_table``, the floor
    and the board of ``wam_board``; none for the bare arms) and the user ``obstacles``
    (:func:`check_obstacles`: plain data ``{"boxes": [...], "spheres": [...], "planes": [...]}``).
    ``exclude``: obstacle names, or (arm geom, obstacle) pairs, that are not tasks (a held object, the
    WAM's pointer against the board it points at); every name must exist.

    ``accel_max_rad_s2``: joint acceleration limit, a scalar or one value per joint (rad/s^2, > 0);
    None (default) for none.
    """
    levels = check_levels(levels)
    clearance_on = bool(clearance)
    if law not in ("srmtp", "recursive"):
        raise InvalidParameter("law", law, "must be 'srmtp' or 'recursive'")
    if solver not in ("svd", "cholesky"):
        raise InvalidParameter("solver", solver, "must be 'svd' (reference) or 'cholesky' (fast path)")
    if mode_search not in MODE_SEARCHES:
        raise InvalidParameter("mode_search", mode_search, "must be 'ordered' (Moe et al.) or 'greedy'")
    kin = kinematics.from_model(model)
    limits = arm_limits(model)
    limited = tuple(int(i) for i in np.flatnonzero(limits.limited))
    amax = None
    if accel_max_rad_s2 is not None:
        a = check_range("accel_max_rad_s2", accel_max_rad_s2, 0.0, lo_open=True)
        if a.ndim > 1 or a.size not in (1, kin.nv):
            raise InvalidParameter("accel_max_rad_s2", a.tolist(), f"must be a scalar or {kin.nv} values")
        amax = tuple(float(v) for v in np.broadcast_to(a, (kin.nv,)))
    user = check_obstacles(obstacles)
    names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}" for g in range(model.ngeom)}
    user_names = {o["name"] for kind in user.values() for o in kind}
    exclude = _check_exclude(exclude, names, names | user_names)
    pairs = arm_clearance.build_pairs(model, kin, exclude=exclude, **user)
    if not clearance_on:
        pairs = pairs._replace(
            names=(),
            pair_geom=pairs.pair_geom[:0],
            pair_obstacle=pairs.pair_obstacle[:0],
            kind=pairs.kind[:0],
            obs_pos=pairs.obs_pos[:0],
            obs_rot=pairs.obs_rot[:0],
            obs_size=pairs.obs_size[:0],
        )
    return IKModel(
        kin=kin,
        tool_site=kin.site_id(tool_site),
        limited=limited,
        lower=tuple(float(limits.lower_rad[i]) for i in limited),
        upper=tuple(float(limits.upper_rad[i]) for i in limited),
        vmax=tuple(float(v) for v in limits.velocity_rad_s),
        static_pairs=StaticPairs(pairs),
        amax=amax,
        levels=levels,
        law=law,
        workspace_box=bool(workspace_box),
        clearance=clearance_on,
        solver=solver,
        mode_search=mode_search,
    )
