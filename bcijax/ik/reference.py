"""An independent NumPy implementation of :func:`bcijax.ik.srmtp.step`, step for step.

Kinematics come from MuJoCo C (``mj_kinematics``, ``mj_comPos``, ``mj_jacSite``, ``mj_jacBody``), linear
algebra from NumPy; nothing is shared with the JAX code except the algorithm's definition (see
:mod:`bcijax.ik.srmtp` and :mod:`bcijax.ik.modes`). The tests compare the two, and the benchmarks use
this as the plain baseline.

The set-based tasks come from :func:`bcijax.ik.reference_tasks.set_tasks` (MuJoCo C distances) and
the command from :func:`bcijax.ik.reference_saturation.command` where that module exists (each
written separately from its JAX counterpart; otherwise whole-vector scaling). The mode selection
(:func:`select_mode`) walks the candidates' subsets with ``itertools.combinations`` and tests each
one, written separately from :func:`bcijax.ik.modes.select_mode` (a precomputed mode table and a
per-arm ``while_loop``).
"""

from __future__ import annotations

import importlib.util
import itertools

import mujoco
import numpy as np

from bcijax.ik import reference_tasks
from bcijax.ik.priority import IKModel, IKParams


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q if q[0] >= 0 else -q


def orientation_error(R_desired: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``eta eps_d - eta_d eps - eps_d x eps`` (Siciliano et al., eq. 3.91), same hemisphere."""
    q, qd = _quat(R), _quat(R_desired)
    if q @ qd < 0:
        qd = -qd
    return q[0] * qd[1:] - qd[0] * q[1:] - np.cross(qd[1:], q[1:])


def damped_pinv(M: np.ndarray, damping_max: float, eps: float, tol: float) -> np.ndarray:
    U, s, Vt = np.linalg.svd(M, full_matrices=False)
    inv = np.zeros_like(s)
    for i, si in enumerate(s):
        if si > tol:
            lam2 = damping_max**2 * (1 - (si / eps) ** 2) if si < eps else 0.0
            inv[i] = si / (si * si + lam2)
    return Vt.T @ np.diag(inv) @ U.T


def null_projector(M: np.ndarray, tol: float) -> np.ndarray:
    _, s, Vt = np.linalg.svd(M, full_matrices=True)
    rank = int(np.sum(s > tol))
    return np.eye(M.shape[1]) - Vt[:rank].T @ Vt[:rank]


def _optional(name: str):
    """The module ``bcijax.ik.<name>`` if it exists (the separately written reference parts), else None."""
    if importlib.util.find_spec(f"bcijax.ik.{name}") is None:
        return None
    return importlib.import_module(f"bcijax.ik.{name}")


def select_mode(
    sigma: np.ndarray,
    G: np.ndarray,
    threshold: np.ndarray,
    solve,
    command,
    dt: float,
    n_limited: int,
    previous_active=None,
    hysteresis: float = 0.0,
    search: str = "ordered",
    max_candidates: int = 5,
) -> np.ndarray:
    """The selected mode (n_set,) bool, as :mod:`bcijax.ik.modes` defines it, for one arm.

    ``solve(active)``: the parts of one mode's solution; ``command(parts)``: the velocity sent; rows
    ``0 .. n_limited - 1`` are the joints' lower limits and the next ``n_limited`` their upper limits.
    Ordered search (of a joint with both limits candidates, only the limit the all-free velocity
    moves it towards): the subsets of the first ``max_candidates`` candidates, smallest first and, within
    a size, in ``itertools.combinations`` order; the first one in which no free candidate (whose
    joint's other limit is not frozen) has ``G v < 0`` or ``sigma + G v dt < 0`` is taken. Then the
    greedy passes.
    """
    n = len(sigma)
    cand = sigma <= threshold
    if previous_active is not None:
        cand = cand | (np.asarray(previous_active, bool) & (sigma <= (1.0 + hysteresis) * threshold))

    def partner(j):
        if j < n_limited:
            return j + n_limited
        return j - n_limited if j < 2 * n_limited else None

    def violated(active):
        v = command(solve(active))
        rate = G @ v
        tol = 100.0 * np.finfo(np.float64).eps * (1.0 + float(np.max(np.abs(v))))  # modes.RATE_TOL
        bad = []
        for j in range(n):
            moving_out = cand[j] and rate[j] < -tol
            crossing = sigma[j] + (rate[j] + tol) * dt < 0
            if not active[j] and (moving_out or crossing):
                bad.append(j)
        return bad, rate

    active = np.zeros(n, bool)
    if search == "ordered":
        _, rate0 = violated(active)
        dropped = set()  # both limits of joint j candidates: keep the one the all-free v moves towards
        for j in range(n_limited):
            if cand[j] and cand[n_limited + j]:
                dropped.add(j if rate0[j] > 0 else n_limited + j)
        enumerated = [j for j in range(n) if cand[j] and j not in dropped][:max_candidates]
        chosen = None
        for size in range(len(enumerated) + 1):
            for subset in itertools.combinations(enumerated, size):
                if any(partner(j) in subset for j in subset):
                    continue  # both limits of a joint
                trial = np.zeros(n, bool)
                trial[list(subset)] = True
                bad, _ = violated(trial)
                exempt = [j for j in bad if partner(j) is not None and trial[partner(j)]]
                if not [j for j in bad if j in enumerated and j not in exempt]:
                    chosen = trial
                    break
            if chosen is not None:
                break
        active = chosen
    elif search != "greedy":
        raise ValueError(f"search must be 'ordered' or 'greedy', got {search!r}")
    for _ in range(n):  # greedy passes: activate every violated task, one limit per joint
        bad, rate = violated(active)
        new = np.zeros(n, bool)
        new[bad] = True
        for j in range(n_limited):  # the one the joint moves towards (lower if still), none beside the other
            lo, hi = bool(new[j]), bool(new[n_limited + j])
            moving_up = rate[j] > 0
            new[j] = lo and not active[n_limited + j] and not (hi and moving_up)
            new[n_limited + j] = hi and not active[j] and not (lo and not moving_up)
        if not new.any():
            break
        active = active | new
    return active


def step(
    mj: mujoco.MjModel,
    model: IKModel,
    params: IKParams,
    q: np.ndarray,
    p_target: np.ndarray,
    R_target: np.ndarray,
    previous_active=None,
    previous_qdot=None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(qdot, active)`` for one configuration, as :func:`bcijax.ik.srmtp.step` defines them.

    ``previous_active`` (n_set,) bool, ``previous_qdot`` (nv,) rad/s: the last step's mode and command
    (None at the first step), as ``previous`` of :func:`bcijax.ik.srmtp.step`.
    """
    p = {k: float(v) if np.ndim(v) == 0 else np.asarray(v) for k, v in params._asdict().items()}
    data = mujoco.MjData(mj)
    data.qpos[:] = q
    mujoco.mj_kinematics(mj, data)
    mujoco.mj_comPos(mj, data)
    nv = mj.nv
    jacp, jacr = np.zeros((3, nv)), np.zeros((3, nv))
    mujoco.mj_jacSite(mj, data, jacp, jacr, model.tool_site)
    J = np.vstack([jacp, jacr])
    pos = data.site_xpos[model.tool_site].copy()
    R = data.site_xmat[model.tool_site].reshape(3, 3).copy()
    sigma, G, thresholds = (
        np.asarray(x, np.float64) for x in reference_tasks.set_tasks(mj, model, params, q)
    )

    xdot_p = p["k_pos"] * (p_target - pos)
    xdot_o = p["k_ori"] * orientation_error(R_target, R)
    rows = {"pose": slice(0, 6), "position": slice(0, 3), "orientation": slice(3, 6)}
    xdot = np.concatenate([xdot_p, xdot_o])
    levels = [(J[rows[name]], xdot[rows[name]]) for name in model.levels]

    def solve(active):
        """The parts (n_levels + 1, nv): the set-based level's velocity, then what each level adds."""
        A = G * active[:, None]
        xdot_A = np.where(active, max(p["k_pos"], 1.0 / p["dt_s"]) * np.maximum(-sigma, 0.0), 0.0)
        qdot = damped_pinv(A, p["damping_max"], p["damping_eps"], p["rank_tol"]) @ xdot_A
        parts = [qdot]
        stacked = A
        for Jk, xk in levels:
            N = null_projector(stacked, p["rank_tol"])
            if model.law == "srmtp":
                part = N @ damped_pinv(Jk, p["damping_max"], p["damping_eps"], p["rank_tol"]) @ xk
            else:
                Jn = damped_pinv(Jk @ N, p["damping_max"], p["damping_eps"], p["rank_tol"])
                part = Jn @ (xk - Jk @ qdot)
            qdot = qdot + part
            parts.append(part)
            stacked = np.vstack([stacked, Jk])
        return np.array(parts)

    ref_saturation = _optional("reference_saturation")
    vmax = np.asarray(model.vmax)

    def command(parts):
        if ref_saturation is not None:
            return ref_saturation.command(model, params, parts, previous_qdot, q)
        v = parts.sum(axis=0)  # whole-vector scaling
        return v / max(1.0, float(np.max(np.abs(v) / vmax)))

    active = select_mode(
        sigma,
        G,
        thresholds,
        solve,
        command,
        p["dt_s"],
        len(model.limited),
        previous_active,
        p["activation_hysteresis"],
        getattr(model, "mode_search", "ordered"),
    )
    return command(solve(active)), active
