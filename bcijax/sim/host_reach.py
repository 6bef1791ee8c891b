"""The host-stepped WAM reach: the jitted reaching step (:func:`bcijax.sim.wam_reach.reach_step`) for
every episode, then a plant outside JAX (MuJoCo C, a driver), repeat, as :mod:`bcijax.sim.host_stepped`
runs the pick-and-place trials (the same latency and lane options)."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.sim import pipelined


@functools.lru_cache(maxsize=8)
def reach_program(model, steps: int):
    """The jitted WAM reaching step (:func:`bcijax.sim.wam_reach.reach_step`), vmapped over episodes."""
    from bcijax.sim import wam_reach

    def step(params, q, p_from, p_to, k, t0):
        return wam_reach.reach_step(model, params, q.astype(params.dt_s.dtype), p_from, p_to, k, t0)

    return jax.jit(jax.vmap(step, in_axes=(None, 0, 0, 0, None, None)))


@dataclasses.dataclass
class _ReachRun:
    """What every lane of one :func:`run_reach` shares; the lanes fill ``columns``."""

    step: Callable  # reach_program(model, steps)
    params: object  # ReachParams, shared
    n: int
    moves: int
    steps: int  # control steps per move
    dt: float  # s
    dtype: np.dtype
    latency: int
    columns: list | None = None  # the log's leaves, (n, M * steps, ...) each
    treedef: object = None


class _ReachLane:
    """The episodes ``rows`` of a host-stepped :func:`run_reach` on ``plant`` (a view of those rows), one
    :mod:`~bcijax.sim.pipelined` lane; ``columns`` are the whole run's log leaves, (n, M * steps, ...)."""

    def __init__(self, run: _ReachRun, rows: slice, plant, p_from_m, p_to_m):
        self.run, self.rows, self.plant = run, rows, plant
        self.p_from_m, self.p_to_m = p_from_m[rows], p_to_m[rows]
        m = len(range(*rows.indices(run.n)))
        self.pending = [np.zeros((m, 7))] * run.latency  # the commands in effect, oldest first

    def dispatch(self, t: int) -> None:
        run = self.run
        move, k = divmod(t, run.steps)
        dtype = run.dtype
        if k == 0:
            self.a = jnp.asarray(self.p_from_m[:, move], dtype)
            self.b = jnp.asarray(self.p_to_m[:, move], dtype)
            self.t0 = jnp.asarray(move * run.steps * run.dt, dtype)
        q = self.plant.position().astype(dtype)
        self.qdot, self.log = run.step(run.params, q, self.a, self.b, jnp.asarray(k, dtype), self.t0)

    def complete(self, t: int) -> None:
        run = self.run
        self.pending.append(np.asarray(self.qdot, np.float64))
        self.plant.step(self.pending.pop(0), run.dt)
        leaves, run.treedef = jax.tree.flatten(self.log)
        leaves = [np.asarray(x) for x in leaves]
        if run.columns is None:
            shape = (run.n, run.moves * run.steps)
            run.columns = [np.empty((*shape, *x.shape[1:]), x.dtype) for x in leaves]
        for column, x in zip(run.columns, leaves, strict=True):
            column[self.rows, t] = x


def run_reach(
    model,
    params,
    q0_rad,
    p_from_m,
    p_to_m,
    steps: int,
    plant,
    progress: str | None = None,
    latency_periods: int = 0,
    lanes: int = pipelined.DEFAULT_LANES,
):
    """WAM moves host-stepped on ``plant`` (a :class:`~bcijax.sim.host_physics.BatchPhysics` of the
    ``wam`` scene with ``n`` simulations): ``n`` episodes of ``M`` profiled moves ``p_from -> p_to``
    ((n, M, 3) m each, e.g. :func:`bcijax.sim.wam_reach.episode_moves`), ``steps`` control steps each,
    from joint angles ``q0_rad`` (n, 7), with the reaching parameters ``params`` shared. The same
    control step as :func:`bcijax.sim.wam_reach.arm_episode` in the graph. Returns the final joint
    angles (n, 7) and the :class:`~bcijax.sim.wam_reach.ReachLog` shaped (n, M, steps, ...) (NumPy).
    ``latency_periods``: as in :func:`run_pick_place` (the robot loop's 1), across the moves; ``lanes``:
    as there (the episodes in pipelined lanes; the results do not depend on it).
    """
    latency = pipelined.check_latency(latency_periods)
    p_from_m, p_to_m = np.asarray(p_from_m), np.asarray(p_to_m)
    n, moves = p_from_m.shape[:2]
    if p_to_m.shape != p_from_m.shape or p_from_m.shape[2:] != (3,):
        raise InvalidParameter("p_from_m", p_from_m.shape, "p_from_m and p_to_m must both be (n, M, 3) m")
    if getattr(plant, "n", n) != n:
        raise InvalidParameter("plant", plant.n, f"must have one simulation per episode ({n})")
    rows = pipelined.lane_rows(n, lanes)
    dt = float(params.dt_s)
    plant_dt = getattr(getattr(plant, "config", None), "control_dt_s", dt)
    if abs(plant_dt - dt) > 1e-6 * dt:
        raise InvalidParameter("dt_s", dt, f"must be the plant's control period ({plant_dt} s)")
    plant.reset(np.broadcast_to(np.asarray(q0_rad, np.float64), (n, 7)))
    parts = pipelined.plant_parts(plant, rows)
    if parts is None:
        rows, parts = [slice(0, n)], [plant]
    run = _ReachRun(
        reach_program(model, steps), params, n, moves, steps, dt, np.dtype(params.dt_s.dtype), latency
    )
    lanes_ = [_ReachLane(run, r, part, p_from_m, p_to_m) for r, part in zip(rows, parts, strict=True)]
    pipelined.run(lanes_, moves * steps, steps, progress, unit="move")
    logs = [column.reshape(n, moves, steps, *column.shape[2:]) for column in run.columns]
    return plant.position(), jax.tree.unflatten(run.treedef, logs)
