"""``ik-safety``: closed-loop set-based IK runs at hard targets, judged by MuJoCo C on the whole arm.

Each scenario is one closed-loop run on the Jaco2 table scene (kinematic plant, the document's dt_s), replayed
under every solver and law (``svd`` vmapped, ``cholesky`` batch-last, x ``srmtp``/``recursive``), float32.
The target kinds cycle:

- ``over table``: a random point up to 0.25 m above the table top (read from the scene's ``table`` geom);
- ``below table``: under the table top, inside its footprint (the arm must stop at the table);
- ``out of reach``: 1.5-3 m from the shoulder in a random direction;
- ``behind base``: behind the robot, where there is no table, from 0.4 m below to 0.6 m above its top;
- ``jumping``: a new random target (position and orientation) every step;
- ``near limit``: the run starts inside a joint-limit activation band and aims at the pose the arm would
  have with that joint 0.3-1 rad past its limit.

Orientations are uniformly random (``near limit``: that pose's). Every start is inside every set: each
arm geom at least :data:`START_CLEARANCE_M` from each obstacle by MuJoCo, the limited joints outside
their activation band (``near limit``: one inside it). Gains are the document's (by default the
library's) in every fourth scenario, otherwise random in :data:`GAIN_RANGES`. Every eighth scenario runs
:data:`LONG_STEPS` steps, the others :data:`SHORT_STEPS`.

Judged by :mod:`bcijax.sim.arm_check` (MuJoCo C only): per run the worst joint-range margin (jnt_range),
velocity margin (the actuators' ctrlrange) and signed distance of every arm geom to every obstacle
(``mj_geomDistance``); tables by solver x law x target kind with the largest violations and the runs
beyond :data:`TOLERANCE_M` / :data:`TOLERANCE_RAD`.

The ``ik`` document's IK parameters are the base of every run: the study samples the gains of
:data:`GAIN_RANGES` (the document's values in every fourth scenario, the "default" gains) and keeps the
file's other fields (margins, activations, dt, obstacles...). The document's ``config`` (law, solver)
is not used: the study runs every solver and law (:data:`CONFIGS`).
"""

from __future__ import annotations

import functools
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.ik import kinematics, quaternion, srmtp
from bcijax.ik.model import IK_SPEC, IKParams
from bcijax.ik.tasks import task_layout
from bcijax.robots import load_model
from bcijax.sim import arm_check
from bcijax.sim.plant import KINEMATIC
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register

if TYPE_CHECKING:
    from bcijax.documents import Document

SHORT_STEPS = 250  # steps of most runs (5 s)
LONG_STEPS = 2000  # steps of every eighth run (40 s), in segments of SHORT_STEPS
LONG_EVERY = 8
CHUNK = 64  # runs per compiled call
TOLERANCE_M = 1e-3  # penetration beyond this is a violation
TOLERANCE_RAD = 5e-3  # joint-range violation beyond this (rad) or velocity beyond it (rad/s)
START_CLEARANCE_M = 0.06  # every arm geom this far from every obstacle at the start
KINDS = ("over table", "below table", "out of reach", "behind base", "jumping", "near limit")
CONFIGS = (("svd", "srmtp"), ("svd", "recursive"), ("cholesky", "srmtp"), ("cholesky", "recursive"))
#: Random gains: (low, high, scale) per ik_params argument; the share at exactly 0 where 0 is allowed.
GAIN_RANGES = {
    "k_pos": (0.1, 150.0, "log"),
    "k_ori": (0.1, 150.0, "log"),
    "damping_max": (0.0, 0.2, "linear"),
    "damping_eps": (0.005, 0.1, "log"),
    "joint_activation_rad": (0.02, 0.2, "linear"),
}
ZERO_SHARE = {"k_ori": 0.1, "damping_max": 0.2}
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


def _segment(model, params, state, previous, p_t, R_t, jump, key, t0):
    """SHORT_STEPS closed-loop steps of one run from ``(state, previous)``; a jumping run draws a new
    target every step from ``key`` and the step index. Returns the new carry and the (q, qdot) log."""
    lo, hi = (jnp.asarray(b, p_t.dtype) for b in JUMP_BOX_M)

    def body(carry, t):
        state, previous, engaged = carry
        q = KINEMATIC.position(state)
        kp, kr = jax.random.split(jax.random.fold_in(key, t))
        quat = jax.random.normal(kr, (4,), p_t.dtype)
        p = jnp.where(jump, lo + (hi - lo) * jax.random.uniform(kp, (3,), p_t.dtype), p_t)
        R = jnp.where(jump, quaternion.to_matrix(quat / jnp.linalg.norm(quat)), R_t)
        out = srmtp.step(model, params, q, p, R, previous=previous)
        engaged = engaged | out.active
        return (KINEMATIC.step(state, out.qdot, params.dt_s), out, engaged), (q, out.qdot, out.invalid)

    engaged = jnp.zeros(previous.active.shape, bool)
    (state, previous, engaged), (q, qdot, invalid) = jax.lax.scan(
        body, (state, previous, engaged), t0 + jnp.arange(SHORT_STEPS)
    )
    return state, previous, engaged, q, qdot, invalid.any(), previous.pos_error_m


def _segment_batch_last(model, params, q, previous, p_t, R_t, jump, key, t0):
    """:func:`_segment` for a batch on the trailing axis (the fast path's layout): ``q`` (nv, B),
    ``p_t`` (3, B), ``R_t`` (3, 3, B), ``jump`` (B,), ``key`` (B, 2), ``t0`` (B,); params leaves (B,).
    Returns the same as the vmapped :func:`_segment` (runs first)."""
    lo, hi = (jnp.asarray(b, p_t.dtype)[:, None] for b in JUMP_BOX_M)

    def draw(key, t):
        kp, kr = jax.random.split(jax.random.fold_in(key, t))
        quat = jax.random.normal(kr, (4,), p_t.dtype)
        return jax.random.uniform(kp, (3,), p_t.dtype), quaternion.to_matrix(quat / jnp.linalg.norm(quat))

    def body(carry, t):
        q, previous, engaged = carry
        u, Rj = jax.vmap(draw)(key, t0 + t)  # (B, 3), (B, 3, 3)
        p = jnp.where(jump, lo + (hi - lo) * u.T, p_t)
        R = jnp.where(jump, jnp.moveaxis(Rj, 0, -1), R_t)
        out = srmtp.step(model, params, q, p, R, previous=previous)
        engaged = engaged | out.active
        return (KINEMATIC.step(q, out.qdot, params.dt_s), out, engaged), (q, out.qdot, out.invalid)

    engaged = jnp.zeros(previous.active.shape, bool)
    (q, previous, engaged), (qs, qdot, invalid) = jax.lax.scan(
        body, (q, previous, engaged), jnp.arange(SHORT_STEPS)
    )
    qs, qdot = jnp.moveaxis(qs, -1, 0), jnp.moveaxis(qdot, -1, 0)  # (T, nv, B) -> (B, T, nv)
    return q, previous, engaged.T, qs, qdot, invalid.any(0), previous.pos_error_m


@functools.lru_cache(maxsize=8)
def _runner(model):
    if model.solver == "cholesky":  # the fast path runs batch-last (its layout), the SVD vmapped
        return jax.jit(functools.partial(_segment_batch_last, model))
    return jax.jit(jax.vmap(functools.partial(_segment, model)))


def _at_rest(model, params, q0, p, R):
    """The first step's ``previous``: zeros shaped like one step's output (as srmtp.rollout starts)."""
    spec = lambda a: jax.ShapeDtypeStruct(jnp.shape(a), jnp.result_type(a))  # noqa: E731
    shapes = _step_shapes(model, jax.tree.map(spec, (params, q0, p, R)))
    return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)


@functools.lru_cache(maxsize=16)
def _step_shapes(model, args):
    """The shapes of one step's output for the argument shapes ``args`` (traced once per chunk shape and
    configuration, not per chunk)."""
    params, q0, p, R = args
    step = lambda pr, q, pt, Rt: srmtp.step(model, pr, q, pt, Rt)  # noqa: E731
    return jax.eval_shape(step if model.solver == "cholesky" else jax.vmap(step), params, q0, p, R)


def _closed_loop(model, base: IKParams, sc, rows: np.ndarray, steps: int, chunk: int):
    """Run the scenarios ``rows`` (padded to ``chunk``) for ``steps`` with ``base``'s IK parameters and
    the scenarios' gains: (q, qdot) (k, steps, nv), engaged (k, n_set), invalid (k,), final position
    error (k,)."""
    k = len(rows)
    index = np.concatenate([rows, np.full(chunk - k, rows[-1])]) if k < chunk else rows
    f32 = lambda a: jnp.asarray(a[index], jnp.float32)  # noqa: E731
    params = ik_params(base, **{name: sc[name][index] for name in GAIN_RANGES})
    q0, p, R = f32(sc["q0"]), f32(sc["p"]), f32(sc["R"])
    if model.solver == "cholesky":  # batch-last: the fast path's layout (obstacle arrays unbatched)
        q0, p, R = q0.T, p.T, jnp.moveaxis(R, 0, -1)
        params = params._replace(
            sphere_centers_m=params.sphere_centers_m[0],
            sphere_radii_m=params.sphere_radii_m[0],
            box_min_m=params.box_min_m[0],
            box_max_m=params.box_max_m[0],
        )
        state = q0
    else:
        state = jax.vmap(KINEMATIC.init)(q0)
    previous = _at_rest(model, params, q0, p, R)
    run = _runner(model)
    qs, qdots, engaged, invalid = [], [], None, None
    for t0 in range(0, steps, SHORT_STEPS):
        state, previous, e, q, qdot, inv, err = run(
            params,
            state,
            previous,
            p,
            R,
            jnp.asarray(sc["jump"][index]),
            jnp.asarray(sc["key"][index]),
            jnp.full(len(index), t0, jnp.int32),
        )
        qs.append(np.asarray(q)[:k])
        qdots.append(np.asarray(qdot)[:k])
        engaged = np.asarray(e)[:k] if engaged is None else engaged | np.asarray(e)[:k]
        invalid = np.asarray(inv)[:k] if invalid is None else invalid | np.asarray(inv)[:k]
    return np.concatenate(qs, axis=1), np.concatenate(qdots, axis=1), engaged, invalid, np.asarray(err)[:k]


def runs(
    n: int, seed: int, processes: int | None = None, configs=CONFIGS, base: IKParams | None = None
) -> pd.DataFrame:
    """One row per (scenario, solver, law): the scenario and the worst margins by the MuJoCo judge.
    ``processes``: judge processes (default: one per core); ``base``: the IK parameters the scenarios'
    gains go on (default :func:`default_ik`)."""
    base = default_ik() if base is None else base
    mj = load_model("jaco2_table")
    check = arm_check.arm_check(mj)
    sc = scenarios(n, seed, mj, check, base)
    processes = arm_check.default_processes() if processes is None else processes
    pool = (
        ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn"))
        if processes > 1
        else None
    )
    judged, frames = [], []
    try:
        chunk = min(CHUNK, n)
        for solver, law in configs:
            model = ik_setup(mj, solver, law)
            layout = task_layout(model, 0)
            for long in (False, True):
                chosen = np.flatnonzero(sc["long"] == long)
                for start in range(0, len(chosen), chunk):
                    rows = chosen[start : start + chunk]
                    q, qdot, engaged, invalid, err = _closed_loop(
                        model, base, sc, rows, LONG_STEPS if long else SHORT_STEPS, chunk
                    )
                    info = pd.DataFrame(
                        {
                            "scenario": rows,
                            "solver": solver,
                            "law": law,
                            "kind": np.asarray(KINDS)[sc["kind"][rows]],
                            "gains": np.where(rows % 4 == 0, "default", "random"),
                            "steps": q.shape[1],
                            **{name: sc[name][rows] for name in GAIN_RANGES},
                            "joint_task_engaged": engaged[:, layout.joints].any(axis=1),
                            "clearance_task_engaged": engaged[:, layout.cartesian].any(axis=1),
                            "invalid": invalid,
                            "final_pos_error_m": err,
                        }
                    )
                    if pool is None:
                        judged.append((info, arm_check.judge(check, q, qdot)))
                        continue
                    judged.append((info, pool.submit(arm_check.judge, check, q, qdot)))
                    while sum(not f.done() for _, f in judged) > 2 * processes:  # bounded memory
                        time.sleep(0.05)
        for info, m in judged:
            m = m if pool is None else m.result()
            worst = m.distance_m.argmin(axis=1)
            frames.append(
                info.assign(
                    joint_margin_rad=m.joint_rad,
                    joint=m.joint_dof + 1,
                    velocity_margin_rad_s=m.velocity_rad_s,
                    penetration_m=m.penetration_m,
                    worst_pair=np.asarray(check.pair_names)[worst],
                    worst_step=m.distance_step[np.arange(len(worst)), worst],
                    distance_evaluations=m.evaluated,
                    **{f"distance_{name}_m": m.distance_m[:, p] for p, name in enumerate(check.pair_names)},
                )
            )
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return pd.concat(frames).sort_values(["solver", "law", "scenario"]).reset_index(drop=True)


def summary_table(table: pd.DataFrame) -> pd.DataFrame:
    """Per solver x law x target kind (and "all"): the largest violations and the runs beyond tolerance."""
    rows = []
    for (solver, law), group in table.groupby(["solver", "law"], sort=False):
        for kind in (*KINDS, "all"):
            g = group if kind == "all" else group[group.kind == kind]
            if not len(g):
                continue
            rows.append(
                {
                    "solver": solver,
                    "law": law,
                    "kind": kind,
                    "runs": len(g),
                    "max_joint_violation_rad": max(0.0, -g.joint_margin_rad.min()),
                    "max_velocity_violation_rad_s": max(0.0, -g.velocity_margin_rad_s.min()),
                    "max_penetration_m": max(0.0, -g.penetration_m.min()),
                    "runs_joint_beyond_tol": int((g.joint_margin_rad < -TOLERANCE_RAD).sum()),
                    "runs_velocity_beyond_tol": int((g.velocity_margin_rad_s < -TOLERANCE_RAD).sum()),
                    "runs_penetration_beyond_tol": int((g.penetration_m < -TOLERANCE_M).sum()),
                    "worst_pair": g.worst_pair.iloc[int(np.argmin(g.penetration_m.to_numpy()))],
                    "joint_task_engaged": g.joint_task_engaged.mean(),
                    "clearance_task_engaged": g.clearance_task_engaged.mean(),
                }
            )
    return pd.DataFrame(rows)


@register(
    "ik-safety",
    "closed-loop set-based IK at hard targets, both solvers and laws, judged by MuJoCo C on the whole arm",
    default_trials=32,
    kind="ik",
    expected_s=80.0,
)
def run(trials: int, seed: int, out: Path, params: Document) -> str:
    table = runs(trials, seed, base=params.params.ik)
    save_table(table, out, "ik_safety_runs")
    summary = summary_table(table)
    save_table(summary, out, "ik_safety_summary")
    _plot(table, out)
    total = summary[summary.kind == "all"]
    parts = [
        f"{r.solver}/{r.law}: penetration {r.max_penetration_m * 1e3:.1f} mm "
        f"({r.runs_penetration_beyond_tol} runs > 1 mm), joint {r.max_joint_violation_rad * 1e3:.1f} mrad "
        f"({r.runs_joint_beyond_tol} > 5 mrad), velocity {r.max_velocity_violation_rad_s * 1e3:.1f} mrad/s"
        for r in total.itertuples()
    ]
    return f"{trials} scenarios x {len(CONFIGS)} solver/law = {len(table)} runs; " + "; ".join(parts)


def _plot(table: pd.DataFrame, out: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    columns = (
        ("penetration_m", 1e3, "worst signed distance, arm to obstacles [mm]", TOLERANCE_M),
        ("joint_margin_rad", 1e3, "worst joint-range margin [mrad]", TOLERANCE_RAD),
        ("velocity_margin_rad_s", 1e3, "worst velocity margin [mrad/s]", TOLERANCE_RAD),
    )
    for ax, (column, scale, label, tol) in zip(axes, columns, strict=True):
        for (solver, law), group in table.groupby(["solver", "law"], sort=False):
            ax.hist(group[column] * scale, bins=60, histtype="step", label=f"{solver}/{law}")
        ax.axvline(-tol * scale, color="tab:red", ls="--", lw=1)
        ax.set(xlabel=label, ylabel="runs", yscale="log")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out, "ik_safety")
