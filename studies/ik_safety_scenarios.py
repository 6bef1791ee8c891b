"""``ik-safety``'s scenarios: hard targets on the Jaco2 table scene, starts inside every set, random gains,
clearances and activation distances.

The target kinds, the start rules and the gain ranges are described in :mod:`bcijax.studies.ik_safety`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.ik import kinematics, quaternion, srmtp
from bcijax.ik.model import IK_SPEC, IKParams
from bcijax.sim import arm_check

SHORT_STEPS = 250  # steps of most runs (5 s)
LONG_STEPS = 2000  # steps of every eighth run (40 s), in segments of SHORT_STEPS
LONG_EVERY = 8
START_CLEARANCE_M = 0.06  # every arm geom this far from every obstacle at the start
KINDS = ("over table", "below table", "out of reach", "behind base", "jumping", "near limit")
#: Random gains: (low, high, scale) per ik_params argument; the share at exactly 0 where 0 is allowed.
GAIN_RANGES = {
    "k_pos": (0.1, 150.0, "log"),
    "k_ori": (0.1, 150.0, "log"),
    "damping_max": (0.0, 0.2, "linear"),
    "damping_eps": (0.005, 0.1, "log"),
    "joint_activation_rad": (0.02, 0.2, "linear"),
    # the clearance kept from every obstacle and its activation distance (issue 27: every valid value,
    # 0 and sub-centimetre included; log-uniform, so 59% of the activations are below 1 cm)
    "clearance_m": (0.001, 0.02, "log"),
    "clearance_activation_m": (0.001, 0.05, "log"),
}
ZERO_SHARE = {"k_ori": 0.1, "damping_max": 0.2, "clearance_m": 0.25}
JUMP_BOX_M = ((-1.0, -0.8, -0.4), (0.7, 0.8, 1.0))  # where the jumping targets fall (world frame)
SHOULDER_M = (0.0, 0.0, 0.2755)


def ik_setup(mj, solver: str, law: str):
    """The IK under study: the grasp site, the scene's obstacles, the library's defaults otherwise."""
    return srmtp.ik_model(mj, "grasp", law=law, solver=solver)


def default_ik() -> IKParams:
    """The ``ik`` kind's default IK parameters (``srmtp.ik_params()``)."""
    from bcijax import documents

    return documents.defaults("ik").params.ik


def base_gains(base: IKParams) -> dict[str, float]:
    """The gains of :data:`GAIN_RANGES` in ``base``, as the parameter file writes them (the shortest
    decimal of each float32: 0.05, not 0.0500000007)."""
    return {name: float(str(np.asarray(getattr(base, name))[()])) for name in GAIN_RANGES}


def ik_params(base: IKParams, **gains):
    """Parameters of one batch of runs: ``base`` with ``gains`` (arrays with one value per run), validated."""
    dtype = base.k_pos.dtype
    return IK_SPEC.build({**base._asdict(), **gains}, dtype)


def table_box(mj) -> tuple[np.ndarray, np.ndarray]:
    """World-frame lower and upper corners of the scene's (axis-aligned) ``table`` box geom."""
    import mujoco

    g = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, "table")
    return mj.geom_pos[g] - mj.geom_size[g], mj.geom_pos[g] + mj.geom_size[g]


def _random_rotations(rng, n):
    quat = rng.normal(size=(n, 4))
    return np.asarray(
        jax.vmap(quaternion.to_matrix)(jnp.asarray(quat / np.linalg.norm(quat, axis=1)[:, None]))
    )


def scenarios(n: int, seed: int, mj, check, base: IKParams | None = None) -> dict[str, np.ndarray]:
    """``n`` scenarios (NumPy arrays, leading axis n): start, target, gains, kind and horizon
    (``base``: the IK parameters whose gains every fourth scenario keeps; default :func:`default_ik`)."""
    defaults = base_gains(default_ik() if base is None else base)
    rng = np.random.default_rng(seed)
    index = np.arange(n)
    kind = index % len(KINDS)
    near = kind == KINDS.index("near limit")
    gains = {}
    for name, (lo, hi, scale) in GAIN_RANGES.items():
        u = rng.uniform(size=n)
        value = np.exp(np.log(lo) + u * np.log(hi / lo)) if scale == "log" else lo + u * (hi - lo)
        value = np.where(rng.uniform(size=n) < ZERO_SHARE.get(name, 0.0), 0.0, value)
        gains[name] = np.where(index % 4 == 0, defaults[name], value)
    band = gains["joint_activation_rad"]

    jnt = mj.jnt_range
    limited = np.flatnonzero(mj.jnt_limited)
    lo = np.where(mj.jnt_limited, jnt[:, 0], 0.0)
    hi = np.where(mj.jnt_limited, jnt[:, 1], 2 * np.pi)
    q0 = np.zeros((n, mj.nv))
    joint = rng.choice(limited, n)
    side = rng.integers(0, 2, n)
    todo = np.ones(n, bool)
    while todo.any():  # rejection sampling: every start inside every set
        idx = np.flatnonzero(todo)
        margin = (band[idx] + 0.01)[:, None]
        cand = rng.uniform(lo + margin, hi - margin)
        cand[:, ~mj.jnt_limited] = rng.uniform(0, 2 * np.pi, (len(idx), int((~mj.jnt_limited).sum())))
        into = rng.uniform(0.1, 0.9, len(idx)) * band[idx]  # inside the activation band
        j = joint[idx]
        edge = np.where(side[idx] == 0, jnt[j, 0] + into, jnt[j, 1] - into)
        cand[near[idx], j[near[idx]]] = edge[near[idx]]
        ok = (
            arm_check.distances(check, cand, distmax_m=START_CLEARANCE_M + 0.01).min(axis=1)
            >= START_CLEARANCE_M
        )
        q0[idx[ok]] = cand[ok]
        todo[idx[ok]] = False

    (x0, y0, _), (x1, y1, z1) = table_box(mj)
    p = np.zeros((n, 3))
    over = np.column_stack([rng.uniform(x0 + 0.02, x1 - 0.02, n), rng.uniform(y0 + 0.02, y1 - 0.02, n)])
    p[kind == 0] = np.column_stack([over, z1 + rng.uniform(0.0, 0.25, n)])[kind == 0]
    p[kind == 1] = np.column_stack([over, z1 - rng.uniform(0.02, 0.4, n)])[kind == 1]
    direction = rng.normal(size=(n, 3))
    far = (
        np.asarray(SHOULDER_M)
        + rng.uniform(1.5, 3.0, (n, 1)) * direction / np.linalg.norm(direction, axis=1)[:, None]
    )
    p[kind == 2] = far[kind == 2]
    behind = np.column_stack(
        [rng.uniform(x1 + 0.05, 0.7, n), rng.uniform(-0.5, 0.5, n), z1 + rng.uniform(-0.4, 0.6, n)]
    )
    p[kind == 3] = behind[kind == 3]
    R = _random_rotations(rng, n).copy()
    # near limit: the pose with the chosen joint moved 0.3-1 rad past its limit
    beyond = q0.copy()
    push = rng.uniform(0.3, 1.0, n)
    beyond[index, joint] = np.where(side == 0, jnt[joint, 0] - push, jnt[joint, 1] + push)
    kin = kinematics.from_model(mj)
    site = kin.site_id("grasp")
    p_lim, R_lim = jax.vmap(lambda q: kinematics.site_pose(kin, q, site))(jnp.asarray(beyond, jnp.float32))
    p[near], R[near] = np.asarray(p_lim)[near], np.asarray(R_lim)[near]
    return {
        "q0": q0,
        "p": p,
        "R": R,
        "jump": kind == KINDS.index("jumping"),
        "key": np.asarray(jax.random.split(jax.random.PRNGKey(seed), n)),
        "kind": kind,
        "long": index % LONG_EVERY == LONG_EVERY - 1,
        **gains,
    }
