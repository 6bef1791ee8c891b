"""The host-stepped runner: a jitted control step for the whole batch, then a plant outside JAX, repeat.

::

    controllers = init(params, keys, q0)                       (jitted, vmapped)
    every filter period:
        controllers, sample = sample(params, controllers, q, key)     (jitted: user and classifier)
        every control period t of it:
            controllers, qdot, grip = step(params, controllers, q, object, sample.probs, ...,
                                           begin=(t % P == 0))      (jitted)
            plant.grip(grip); plant.step(qdot, dt)              (MuJoCo C on every core, or a driver)
            q, object = plant.position(), plant.object_pose()
    result = finish(params, controllers, plant.events(), object)   (jitted, vmapped)

This is the real-time loop's shape (one compiled step, then a driver), so the same loop runs a batch
of simulated trials on :class:`bcijax.sim.host_physics.BatchPhysics` and, with ``n = 1``, an arm behind
a driver with that interface (``reset``, ``position``, ``object_pose``, ``grip``, ``step``, ``events``).
The robot loop (``hardware/apps/jaco2_pick_place.py``) calls the same ``step`` with the classifier
stream's sample in place of ``sample``.

For the pick-and-place trial (:mod:`bcijax.sim.pick_place_trial`) ``P = control_per_filter`` control
periods make one filter period: the first also ends the previous one (the filter's restart on a mode
switch) and begins it (the filter on the period's sample), around the same
:func:`~bcijax.sim.pick_place_trial.control` step that the in-graph trial scans. One function, compiled
once per configuration and batch shape, serves every phase (an unbatched ``lax.cond``).

Both runners take ``lanes``: the trials split into lanes of contiguous rows, each lane's control step
dispatched (asynchronously) before the other lane's plant step, so that XLA and MuJoCo C overlap
(:mod:`bcijax.sim.pipelined`; the plant's ``part(rows)`` views). Each lane runs the unsplit loop above
on its rows, so the results are the same bit for bit (``tests/test_host_pipeline.py``). The default is
one lane: on the 2-core machine measured, two were no faster (``docs/physics.md``).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.sim import pick_place_trial as ppt
from bcijax.sim import pipelined
from bcijax.sim.pipelined import check_latency


class PickPlaceProgram(NamedTuple):
    """The jitted, vmapped pieces of a pick-and-place trial for one configuration (leading axis: trials).

    - ``init(params, key) -> (ctrl, tick_keys)``: the controllers and every filter period's PRNG key;
    - ``sample(params, ctrl, q, key) -> (ctrl, sample)``: the synthetic user and the classifier at the
      start of a filter period (:func:`~bcijax.sim.pick_place_trial.tick_sample`); the robot loop
      (``hardware/``) takes its sample from the classifier stream instead;
    - ``step(params, ctrl, q, object, probs, wanted, begin, f_out) -> (ctrl, qdot, grip, f_out)``: one
      control period; with ``begin`` (unbatched: the same for every trial) it first ends the previous
      filter period and begins the next on the classifier's ``probs``
      (:func:`~bcijax.sim.pick_place_trial.tick_end`, then
      :func:`~bcijax.sim.pick_place_trial.tick_filter`), then runs
      :func:`~bcijax.sim.pick_place_trial.control`. One compilation serves every phase, and the
      simulations and the robot loop call this same function;
    - ``finish(params, ctrl, events, final_object) -> TrialResult``;
    - ``log_row(ctrl, sample, f_out) -> TrialLog`` row of the filter period that just ended.
    """

    init: Callable
    sample: Callable
    step: Callable
    finish: Callable
    log_row: Callable


@functools.lru_cache(maxsize=8)
def pick_place_program(config: ppt.TrialConfig) -> PickPlaceProgram:
    """The :class:`PickPlaceProgram` of ``config`` (cached: one set of jitted functions per config).

    ``tick_end`` changes only the filter's state and ``tick_sample`` never reads it, so sampling before
    ``tick_end`` is the in-graph order (tick_end, sample, filter)."""

    def init(params, key):
        ctrl, k_run = ppt.controller_init(config, params, key, params.q0_rad)
        return ctrl, jax.random.split(k_run, config.n_filter_steps)

    def sample(params, ctrl, q, key):
        return ppt.tick_sample(config, params, ctrl, q.astype(ctrl.minima.dtype), key)

    def step(params, ctrl, q, obj, probs, wanted, begin, f_out):
        q = q.astype(ctrl.minima.dtype)

        def new_period(c, _):
            return ppt.tick_filter(config, params, ppt.tick_end(config, params, c), probs, wanted)

        ctrl, f_out = jax.lax.cond(begin, new_period, lambda c, f: (c, f), ctrl, f_out)
        ctrl, qdot, grip = ppt.control(config, params, ctrl, q, obj)
        return ctrl, qdot, grip, f_out

    def finish(params, ctrl, events, final_object):
        ctrl = ppt.tick_end(config, params, ctrl)
        return ppt.finish(config, params, ctrl, events, final_object)

    def log_row(ctrl, sample, f_out):  # the in-graph TrialLog row of the filter period that just ended
        return ppt._log_row(ctrl, ppt.TickAux(*sample, f_out), ctrl.minima.dtype)

    vstep = jax.vmap(step, in_axes=(0, 0, 0, 0, 0, 0, None, 0))
    return PickPlaceProgram(
        jax.jit(jax.vmap(init)),
        jax.jit(jax.vmap(sample)),
        jax.jit(vstep),
        jax.jit(jax.vmap(finish)),
        jax.jit(jax.vmap(log_row)),
    )


def filter_output_like(config: ppt.TrialConfig, params, ctrl, probs):
    """Zeros shaped like the filter's output for a batch (the ``f_out`` :class:`PickPlaceProgram`'s
    ``step`` carries between filter periods)."""
    shape = jax.eval_shape(
        jax.vmap(lambda p, c, x: ppt.tick_filter(config, p, c, x, jnp.int32(-1))[1]), params, ctrl, probs
    )
    return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shape)


def check_period(config: ppt.TrialConfig, params: ppt.TrialParams, plant) -> float:
    """The control period every trial shares with the plant (s); raises :class:`InvalidParameter` when
    the trials' periods ``mi.dt_s / control_per_filter`` differ from each other or from the plant's."""
    periods = np.asarray(params.mi.dt_s, np.float64).ravel() / config.control_per_filter
    dt = float(periods[0])
    if not np.allclose(periods, dt, rtol=1e-6, atol=0):
        raise InvalidParameter(
            "mi.dt_s", np.unique(periods).tolist(), "host-stepped trials must share one period"
        )
    plant_dt = getattr(getattr(plant, "config", None), "control_dt_s", dt)
    if abs(plant_dt - dt) > 1e-6 * dt:
        raise InvalidParameter(
            "mi.dt_s",
            dt * config.control_per_filter,
            f"the control period must be the plant's ({plant_dt} s)",
        )
    return dt


class _PickPlaceLane:
    """The trials ``rows`` of a host-stepped pick-and-place run on ``plant`` (a view of those rows),
    one :mod:`~bcijax.sim.pipelined` lane: ``dispatch(t)`` issues control period ``t`` (the period's
    sample first when it begins a filter period, its log row after its last step), ``complete(t)``
    applies the command in effect to the plant and reads it back (the latency queue, the joint log)."""

    def __init__(self, config: ppt.TrialConfig, run: _PickPlaceRun, rows: slice, plant, ctrl, tick_keys):
        self.run, self.rows, self.plant = run, rows, plant
        whole = rows == slice(0, run.n)
        self.params = run.params if whole else jax.tree.map(lambda a: a[rows], run.params)
        self.ctrl, self.tick_keys = ctrl, tick_keys[rows]
        m = len(range(*rows.indices(run.n)))
        self.f_out = filter_output_like(config, self.params, ctrl, jnp.zeros((m, ppt.N_CLASSES), run.dtype))
        self.log_rows, self.row = [], None
        # the commands in effect: the last `latency` steps' (qdot, grip), oldest first; at rest before them
        self.pending = [(np.zeros((m, run.nv), run.dtype), np.zeros(m, bool))] * run.latency
        self.observe()

    def observe(self):
        pose = self.plant.object_pose()
        self.q = self.plant.position().astype(self.run.dtype)
        self.obj = None if pose is None else pose[0].astype(self.run.dtype)

    def dispatch(self, t: int) -> None:
        run, program = self.run, self.run.program
        i, phase = divmod(t, run.per_tick)
        if phase == 0:
            self.ctrl, self.sample = program.sample(self.params, self.ctrl, self.q, self.tick_keys[:, i])
        sample = self.sample
        self.ctrl, self.qdot, self.grip, self.f_out = program.step(
            self.params, self.ctrl, self.q, self.obj, sample.probs, sample.wanted, phase == 0, self.f_out
        )
        if run.log and phase == run.per_tick - 1:
            self.row = program.log_row(self.ctrl, sample, self.f_out)

    def complete(self, t: int) -> None:
        run = self.run
        self.pending.append((np.asarray(self.qdot), np.asarray(self.grip)))
        qdot, grip = self.pending.pop(0)
        if run.log_q is not None:
            run.log_q[self.rows, t], run.log_qdot[self.rows, t] = self.q, qdot
        self.plant.grip(grip)
        self.plant.step(qdot.astype(np.float64), run.dt)
        self.observe()
        if self.row is not None:
            self.log_rows.append(jax.tree.map(np.asarray, self.row))
            self.row = None


class _PickPlaceRun(NamedTuple):
    """What every lane of one :func:`run_pick_place` shares."""

    program: PickPlaceProgram
    params: ppt.TrialParams  # (n, ...) each leaf
    n: int
    nv: int
    dtype: np.dtype
    dt: float  # s, the control period
    per_tick: int  # control periods per filter period
    latency: int
    log: bool  # the 16 Hz TrialLog rows
    log_q: np.ndarray | None  # (n, T_c, nv) the joint log, filled by the lanes
    log_qdot: np.ndarray | None


def run_pick_place(
    config: ppt.TrialConfig,
    params: ppt.TrialParams,
    keys: jax.Array,
    plant,
    per_trial: bool = False,
    progress: str | None = None,
    joints: bool = False,
    latency_periods: int = 0,
    lanes: int = pipelined.DEFAULT_LANES,
):
    """Pick-and-place trials, one per PRNG key (``keys`` (n, 2)), host-stepped on ``plant`` (a
    :class:`~bcijax.sim.host_physics.BatchPhysics` or :class:`~bcijax.sim.host_physics.KinematicPhysics`
    of ``n`` simulations). ``config.plant`` is ignored (the plant is outside the graph). Returns the
    :class:`~bcijax.sim.pick_place_trial.TrialResult` of every trial (NumPy, leading axis n), the same
    result as :func:`~bcijax.sim.pick_place_trial.run_trials` on the same plant in the graph; with
    ``joints``, also their :class:`~bcijax.sim.pick_place_trial.JointLog` (n, T_c, nv): the measured
    joints at the start of every control step and the commanded velocities, as ``trial_joints`` logs;
    with ``config.log``, instead their :class:`~bcijax.sim.pick_place_trial.TrialLog` (n, T, ...), the
    in-graph trial's 16 Hz log.

    ``latency_periods``: the control periods between a step's input and its command taking effect
    (:func:`check_latency`): the robot loop's 1, where the step runs off the driver's critical path
    (``hardware/app_worker.py``); 0 (default) applies each command in the period it was computed.

    ``lanes``: the trials split into that many lanes of contiguous rows whose control steps overlap the
    other lanes' plant steps (:mod:`bcijax.sim.pipelined`; the control step compiles for the lanes'
    batch size); 1 runs the batch as one. The results do not depend on it. A plant without ``part``
    (a driver) and ``n = 1`` run one lane.
    """
    latency = check_latency(latency_periods)
    n = int(np.shape(keys)[0])
    if getattr(plant, "n", n) != n:
        raise InvalidParameter("plant", plant.n, f"must have one simulation per key ({n})")
    rows = pipelined.lane_rows(n, lanes)
    if not per_trial:
        params = jax.tree.map(lambda a: jnp.broadcast_to(a, (n, *jnp.shape(a))), params)
    ppt.check_trial_params(config, params)
    dt = check_period(config, params, plant)
    # the step does not depend on config.log (the log rows are a separate function): one compilation
    program = pick_place_program(dataclasses.replace(config, log=False))
    ctrl, tick_keys = program.init(params, jnp.asarray(keys))
    tick_keys = np.asarray(tick_keys)
    dtype = np.dtype(ctrl.minima.dtype)
    plant.reset(np.asarray(params.q0_rad, np.float64))
    parts = pipelined.plant_parts(plant, rows)
    if parts is None:
        rows, parts = [slice(0, n)], [plant]
    nv = plant.position().shape[1]
    n_c = config.n_filter_steps * config.control_per_filter
    log_q = np.empty((n, n_c, nv), dtype) if joints else None
    log_qdot = np.empty_like(log_q) if joints else None
    run = _PickPlaceRun(
        program, params, n, nv, dtype, dt, config.control_per_filter, latency, config.log, log_q, log_qdot
    )
    whole = len(rows) == 1
    lanes_ = []
    for r, part in zip(rows, parts, strict=True):
        c = ctrl if whole else jax.tree.map(lambda a, r=r: a[r], ctrl)
        lanes_.append(_PickPlaceLane(config, run, r, part, c, tick_keys))
    pipelined.run(lanes_, n_c, config.control_per_filter, progress)
    pose = plant.object_pose()
    events = jax.tree.map(jnp.asarray, plant.events())
    ctrls = [lane.ctrl for lane in lanes_]
    ctrl = ctrls[0] if whole else jax.tree.map(lambda *a: jnp.concatenate(a), *ctrls)
    result = program.finish(
        params, ctrl, events, None if pose is None else tuple(jnp.asarray(a, dtype) for a in pose)
    )
    result = jax.tree.map(np.asarray, result)
    if config.log:  # (n, T, ...) like the in-graph trial's log, per trial
        per_lane = [jax.tree.map(lambda *r: np.stack(r, axis=1), *x.log_rows) for x in lanes_]
        return result, jax.tree.map(lambda *a: np.concatenate(a), *per_lane)
    return (result, ppt.JointLog(log_q, log_qdot)) if joints else result


def judged_pick_place(
    config: ppt.TrialConfig,
    params: ppt.TrialParams,
    keys: jax.Array,
    check,
    make_plant: Callable[[int], object],
    chunk_size: int = 250,
    per_trial: bool = False,
    progress: str | None = None,
):
    """:func:`~bcijax.sim.pick_place_trial.judged_trials` host-stepped: :func:`run_pick_place` on
    ``make_plant(m)`` (a plant of ``m`` simulations) ``chunk_size`` trials at a time, every trial's
    joints judged by :func:`bcijax.sim.arm_check.judge` on ``check`` (MuJoCo C, whole arm) and dropped.
    Returns the summaries and the margins (leading axis n, NumPy)."""
    from bcijax.sim import arm_check

    n = int(np.shape(keys)[0])
    if not per_trial:
        params = jax.tree.map(lambda a: jnp.broadcast_to(a, (n, *jnp.shape(a))), params)
    results, margins, plants = [], [], {}
    for start in range(0, n, chunk_size):
        index = np.arange(start, min(start + chunk_size, n))
        part = jax.tree.map(lambda a, i=index: a[i], params)
        if len(index) not in plants:
            plants[len(index)] = make_plant(len(index))
        result, log = run_pick_place(
            config, part, keys[index], plants[len(index)], per_trial=True, progress=progress, joints=True
        )
        results.append(result)
        margins.append(arm_check.judge(check, log.q_rad, log.qdot_rad_s))
    cat = lambda *parts: np.concatenate(parts, axis=0)  # noqa: E731
    return jax.tree.map(cat, *results), arm_check.Margins(*(cat(*f) for f in zip(*margins, strict=True)))


# the WAM reach's host-stepped runner, importable from here as before the split
from bcijax.sim.host_reach import reach_program, run_reach  # noqa: E402, F401
