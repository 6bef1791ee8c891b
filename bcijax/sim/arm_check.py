"""Whole-arm safety judge by MuJoCo C: joint ranges, velocity limits and penetration of logged runs.

Independent of the code under test (nothing from :mod:`bcijax.ik`): every limit and every distance comes
from the MuJoCo model and MuJoCo C.

- Joint range: ``min(q - lo, hi - q)`` for every limited joint, ``m.jnt_range`` (rad).
- Velocity: ``min(hi - g qdot, g qdot - lo) / g`` for every velocity-servo actuator on a joint,
  ``m.actuator_ctrlrange`` and gear ``g`` (rad/s).
- Penetration: ``mj_geomDistance`` after ``mj_kinematics`` for every (arm geom, obstacle geom) pair, the
  signed surface distance (negative: penetration depth), clipped at ``distmax_m``.

Arm geoms are the collidable geoms of the arm's subtree (the root body of the first joint) that move
with some joint; obstacle geoms are the collidable geoms outside that subtree (``obstacles`` selects
them by name, e.g. without an object the gripper holds). Negative margins are violations.

**Exact pre-filter.** A step is skipped for a pair only when a bound proves its distance above
``exact_below_m``. Two bounds are used. The screen (:mod:`bcijax.sim.arm_screen`): at every step, in
NumPy over the whole run, the distance between a box containing the arm geom and a box containing the
obstacle, in the obstacle's frame; a step whose screen bound exceeds ``exact_below_m`` is not evaluated,
and the bound (clipped at ``distmax_m``) stands for its distance. Then the path bound. Between two
logged states ``q(s), q(t)`` a point ``x`` of geom ``g`` moves at most
``sum_j |q_j(t) - q_j(s)| rho_jg``: joint ``j`` (hinge) turns ``x`` on a circle about its axis of radius
at most ``|x - anchor_j| <= rho_jg``, the length of the kinematic chain from the anchor to ``g``'s body
plus ``|geom_pos| + geom_rbound`` (triangle inequality, configuration-free); a slide joint moves it by
``|dq_j|`` (``rho_jg = 1``). The obstacle is fixed and distance is 1-Lipschitz in that displacement, so
``d(t) >= d(s) - (L_g(t) - L_g(s))`` with the path length ``L_g(t) = sum_{u<t} |q(u+1) - q(u)| rho_g``.
After evaluating ``d(s)`` the pair is next evaluated at the first ``t`` where that bound reaches
``exact_below_m`` and the screen does not rule it out. The reported worst distance of a pair is
therefore exact wherever it is at most ``exact_below_m`` and otherwise a value above it (a distance
evaluated at some step, or a screen bound).

MuJoCo's penetration depth is the minimum translation that separates the pair; for a capsule whose
axis has passed the mid-plane of a thin box it reads less than the depth below the surface (docs/ik.md).
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import ProcessPoolExecutor
from typing import NamedTuple

import mujoco
import numpy as np

from bcijax.errors import InvalidParameter, check_range
from bcijax.sim import arm_screen


@dataclasses.dataclass(frozen=True)
class ArmCheck:
    """What the judge reads from the MuJoCo model (static; built by :func:`arm_check`)."""

    model: mujoco.MjModel
    arm_geoms: tuple[int, ...]  # moving collidable geoms of the arm
    obstacle_geoms: tuple[int, ...]  # collidable geoms outside the arm's subtree
    pairs: np.ndarray  # (P, 2) int, (arm geom, obstacle geom)
    pair_names: tuple[str, ...]  # "arm geom|obstacle" per pair
    limited_dofs: np.ndarray  # (n_lim,) int, dofs of the limited joints
    lower_rad: np.ndarray  # (n_lim,) rad, m.jnt_range[:, 0]
    upper_rad: np.ndarray  # (n_lim,) rad, m.jnt_range[:, 1]
    velocity_dofs: np.ndarray  # (n_act,) int, the dof of each velocity-servo actuator
    velocity_lo_rad_s: np.ndarray  # (n_act,) rad/s, ctrlrange[:, 0] / gear
    velocity_hi_rad_s: np.ndarray  # (n_act,) rad/s, ctrlrange[:, 1] / gear
    reach_m: np.ndarray  # (nv, n_arm) m, rho: bound on how far dof j moves a point of arm geom g per unit


class Margins(NamedTuple):
    """Worst margins of each run (negative: violated). ``R`` runs, ``P`` pairs."""

    joint_rad: np.ndarray  # (R,) rad, min over steps and limited joints of the range margin (inf: none)
    joint_dof: np.ndarray  # (R,) int, the dof where it occurred
    joint_step: np.ndarray  # (R,) int, the step where it occurred
    velocity_rad_s: np.ndarray  # (R,) rad/s, min over steps and actuators of the velocity margin
    velocity_dof: np.ndarray  # (R,) int
    velocity_step: np.ndarray  # (R,) int
    distance_m: np.ndarray  # (R, P) m, min over steps of the signed distance (clipped at distmax_m)
    distance_step: np.ndarray  # (R, P) int, the step where it occurred
    evaluated: np.ndarray  # (R,) int, (step, pair) distance evaluations made (out of T P)

    @property
    def penetration_m(self) -> np.ndarray:
        """(R,) m, the worst signed distance over every pair (negative: penetration depth)."""
        return self.distance_m.min(axis=1)


def _name(m: mujoco.MjModel, kind, i: int) -> str:
    return mujoco.mj_id2name(m, kind, i) or f"{kind.name[6:].lower()}{i}"


def _is_velocity_servo(m: mujoco.MjModel, a: int) -> bool:
    kv = m.actuator_gainprm[a, 0]
    return (
        int(m.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)
        and int(m.actuator_gaintype[a]) == int(mujoco.mjtGain.mjGAIN_FIXED)
        and int(m.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_AFFINE)
        and m.actuator_biasprm[a, 0] == 0
        and m.actuator_biasprm[a, 1] == 0
        and m.actuator_biasprm[a, 2] == -kv
        and kv > 0
    )


def arm_check(model: mujoco.MjModel, obstacles: tuple[str, ...] | None = None) -> ArmCheck:
    """The :class:`ArmCheck` of ``model``: arm geoms, obstacle geoms (all, or those named in
    ``obstacles``), joint ranges, velocity limits and the reach bounds of the pre-filter.

    Raises :class:`InvalidParameter` for a model with other than hinge and slide joints, without
    collidable arm or obstacle geoms, or for an unknown obstacle name.
    """
    m = model
    allowed = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    if m.njnt == 0 or any(int(t) not in allowed for t in m.jnt_type):
        raise InvalidParameter("model", [int(t) for t in m.jnt_type], "needs hinge or slide joints only")
    root = int(m.body_rootid[m.jnt_bodyid[0]])
    moving = np.zeros(m.nbody, bool)  # the body moves with some joint
    for b in range(1, m.nbody):
        moving[b] = m.body_jntnum[b] > 0 or moving[m.body_parentid[b]]
    collidable = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
    arm = [g for g in range(m.ngeom) if collidable[g] and moving[m.geom_bodyid[g]]]
    arm = [g for g in arm if m.body_rootid[m.geom_bodyid[g]] == root]
    others = [g for g in range(m.ngeom) if collidable[g] and m.body_rootid[m.geom_bodyid[g]] != root]
    if obstacles is not None:
        names = {_name(m, mujoco.mjtObj.mjOBJ_GEOM, g): g for g in others}
        unknown = [o for o in obstacles if o not in names]
        if unknown:
            raise InvalidParameter(
                "obstacles", unknown, f"must name obstacle geoms of the model: {sorted(names)}"
            )
        others = [names[o] for o in obstacles]
    if not arm or not others:
        raise InvalidParameter("model", (len(arm), len(others)), "needs collidable arm and obstacle geoms")
    pairs = np.array([(g, o) for g in arm for o in others], dtype=np.int64)
    gname = [_name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)]

    limited = [j for j in range(m.njnt) if m.jnt_limited[j]]
    vel = [a for a in range(m.nu) if m.actuator_ctrllimited[a] and _is_velocity_servo(m, a)]
    gear = np.array([m.actuator_gear[a, 0] for a in vel])
    if np.any(gear <= 0):
        raise InvalidParameter("model", gear.tolist(), "velocity actuators need a positive gear")

    reach = np.zeros((m.nv, len(arm)))
    for k, g in enumerate(arm):
        b = int(m.geom_bodyid[g])
        tail = np.linalg.norm(m.geom_pos[g]) + m.geom_rbound[g]  # body origin -> any point of the geom
        chain = 0.0  # body origin of b' -> body origin of b, accumulated upwards
        while b != 0:
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                dof = m.jnt_dofadr[j]
                if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_SLIDE):
                    reach[dof, k] = 1.0
                else:
                    reach[dof, k] = np.linalg.norm(m.jnt_pos[j]) + chain + tail
            chain += np.linalg.norm(m.body_pos[b])
            b = int(m.body_parentid[b])
    return ArmCheck(
        model=m,
        arm_geoms=tuple(arm),
        obstacle_geoms=tuple(others),
        pairs=pairs,
        pair_names=tuple(f"{gname[g]}|{gname[o]}" for g, o in pairs),
        limited_dofs=np.array([m.jnt_dofadr[j] for j in limited], dtype=np.int64),
        lower_rad=np.array([m.jnt_range[j, 0] for j in limited]),
        upper_rad=np.array([m.jnt_range[j, 1] for j in limited]),
        velocity_dofs=np.array([m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in vel], dtype=np.int64),
        velocity_lo_rad_s=np.array([m.actuator_ctrlrange[a, 0] for a in vel]) / gear if vel else np.zeros(0),
        velocity_hi_rad_s=np.array([m.actuator_ctrlrange[a, 1] for a in vel]) / gear if vel else np.zeros(0),
        reach_m=reach,
    )


def distances(check: ArmCheck, q: np.ndarray, distmax_m: float = 0.05) -> np.ndarray:
    """Signed distance of every pair at each configuration ``q`` (n, nv) rad: (n, P) m, clipped at
    ``distmax_m`` (``mj_kinematics`` then ``mj_geomDistance``, no pre-filter)."""
    m = check.model
    d = mujoco.MjData(m)
    q = np.atleast_2d(np.asarray(q, np.float64))
    out = np.empty((len(q), len(check.pairs)))
    for i, qi in enumerate(q):
        d.qpos[:] = qi
        mujoco.mj_kinematics(m, d)
        for p, (g, o) in enumerate(check.pairs):
            out[i, p] = mujoco.mj_geomDistance(m, d, g, o, distmax_m, None)
    return out


def _pair_margins(check: ArmCheck, q: np.ndarray, distmax_m: float, exact_below_m: float, screen: bool):
    """Worst distance per pair for one run ``q`` (T, nv), with the exact pre-filter (module docstring;
    ``screen``: with the screen, else with the path bound alone)."""
    m = check.model
    d = mujoco.MjData(m)
    T = len(q)
    P = len(check.pairs)
    arm_index = {g: k for k, g in enumerate(check.arm_geoms)}
    geom_of_pair = np.array([arm_index[g] for g, _ in check.pairs])
    step = np.abs(np.diff(q, axis=0)) @ check.reach_m  # (T-1, n_arm) m, bound on each geom's motion
    path = np.zeros((step.shape[1], T))  # (n_arm, T) m, bound on each geom's path length up to each step
    np.cumsum(step.T, axis=1, out=path[:, 1:])
    # the screen: steps whose bound exceeds exact_below_m are not evaluated; the bound stands for them
    if screen:
        bound = np.minimum(arm_screen.lower_bounds(m, q, check.pairs), distmax_m)  # (T, P) m
    else:
        bound = np.full((T, P), -np.inf)
    near = bound <= exact_below_m
    candidates = [np.flatnonzero(near[:, p]) for p in range(P)]
    far = np.where(near, np.inf, bound)
    worst_step = np.argmin(far, axis=0)
    worst = far[worst_step, np.arange(P)]

    def first_candidate(p: int, t: int) -> int:
        """The first step from ``t`` on that the screen leaves to evaluate for pair ``p`` (T: none)."""
        i = int(np.searchsorted(candidates[p], t))
        return int(candidates[p][i]) if i < len(candidates[p]) else T

    next_t = np.array([first_candidate(p, 0) for p in range(P)], np.int64)
    evaluated = 0
    while True:
        t = int(next_t.min())
        if t >= T:
            break
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(m, d)
        for p in np.flatnonzero(next_t == t):
            g, o = check.pairs[p]
            dist = mujoco.mj_geomDistance(m, d, int(g), int(o), distmax_m, None)
            evaluated += 1
            if dist < worst[p]:
                worst[p], worst_step[p] = dist, t
            column = path[geom_of_pair[p]]
            # first t' > t whose bound dist - (L(t') - L(t)) can reach exact_below_m
            nxt = int(np.searchsorted(column, column[t] + (dist - exact_below_m), side="left"))
            next_t[p] = first_candidate(p, max(t + 1, nxt))
    return worst, worst_step, evaluated


def _chunk_margins(check: ArmCheck, q: np.ndarray, distmax_m: float, exact_below_m: float, screen: bool):
    out = [_pair_margins(check, qi, distmax_m, exact_below_m, screen) for qi in q]
    return (
        np.array([o[0] for o in out]).reshape(len(q), -1),
        np.array([o[1] for o in out], dtype=np.int64).reshape(len(q), -1),
        np.array([o[2] for o in out], dtype=np.int64),
    )


def _worst(margin: np.ndarray):
    """min over (T, k) per run of margin (R, T, k): value, index of k, index of T."""
    R, T, k = margin.shape
    if k == 0:
        return np.full(R, np.inf), np.full(R, -1), np.full(R, -1)
    flat = margin.reshape(R, T * k)
    i = np.argmin(flat, axis=1)
    return flat[np.arange(R), i], i % k, i // k


def judge(
    check: ArmCheck,
    q: np.ndarray,
    qdot: np.ndarray,
    *,
    distmax_m: float = 0.05,
    exact_below_m: float = 0.005,
    processes: int = 1,
    screen: bool = True,
) -> Margins:
    """Worst margins of every run: ``q`` (R, T, nv) rad, the logged joint angles, and ``qdot`` (R, T, nv)
    rad/s, the commanded velocities (time axis 1). ``processes > 1`` splits the runs over that many
    spawned processes (MuJoCo C per process). See the module docstring for the margins and the
    pre-filter; ``exact_below_m`` must lie below ``distmax_m``. ``screen=False`` leaves out the screen
    (the path bound alone, as before the screen: for benchmarks and tests; the margins within
    ``exact_below_m`` are the same).
    """
    q = np.asarray(q, np.float64)
    qdot = np.asarray(qdot, np.float64)
    nv = check.model.nv
    if q.ndim != 3 or q.shape[-1] != nv or qdot.shape != q.shape:
        raise InvalidParameter("q", (q.shape, qdot.shape), f"q and qdot must both be (R, T, {nv})")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qdot))):
        raise InvalidParameter("q", "non-finite", "q and qdot must be finite")
    check_range("distmax_m", distmax_m, 0.0, lo_open=True)
    check_range("exact_below_m", exact_below_m, 0.0, distmax_m, hi_open=True)
    joint = _worst(
        np.minimum(q[..., check.limited_dofs] - check.lower_rad, check.upper_rad - q[..., check.limited_dofs])
    )
    v = qdot[..., check.velocity_dofs]
    velocity = _worst(np.minimum(check.velocity_hi_rad_s - v, v - check.velocity_lo_rad_s))
    R = len(q)
    processes = max(1, min(int(processes), R))
    if processes == 1:
        dist, dist_step, evaluated = _chunk_margins(check, q, distmax_m, exact_below_m, screen)
    else:
        parts = np.array_split(np.arange(R), processes)
        import multiprocessing

        with ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [
                pool.submit(_chunk_margins, check, q[i], distmax_m, exact_below_m, screen) for i in parts
            ]
            results = [f.result() for f in futures]
        dist, dist_step, evaluated = (np.concatenate([r[k] for r in results]) for k in range(3))
    # the dofs of the worst joint / velocity margin, as model dofs
    joint_dof = (
        np.where(joint[1] >= 0, check.limited_dofs[np.maximum(joint[1], 0)], -1)
        if len(check.limited_dofs)
        else joint[1]
    )
    vel_dof = (
        np.where(velocity[1] >= 0, check.velocity_dofs[np.maximum(velocity[1], 0)], -1)
        if len(check.velocity_dofs)
        else velocity[1]
    )
    return Margins(
        joint_rad=joint[0],
        joint_dof=joint_dof,
        joint_step=joint[2],
        velocity_rad_s=velocity[0],
        velocity_dof=vel_dof,
        velocity_step=velocity[2],
        distance_m=dist,
        distance_step=dist_step,
        evaluated=evaluated,
    )


def default_processes() -> int:
    """The cores this process may use (``os.sched_getaffinity``), for ``judge(processes=...)``."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
