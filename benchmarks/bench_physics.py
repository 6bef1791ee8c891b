"""Physics in the loop (issue 14): physics steps per second of both arms' scenes, MuJoCo C against MJX on
the CPU, and 1,000 pick-and-place trials of 120 s with physics, host-stepped on MuJoCo C, against the
same trials one at a time and against the kinematic in-graph trials, all in one run on this machine.

    .venv/bin/python benchmarks/bench_physics.py [--trials 1000] [--serial 3] [--quick] [--out DIR]
        [--only c mjx pick wam] [--batches 1 256 4096] [--big-timeout-s 180] [--lanes 1 2]
        [--no-kinematic] [--wam-episodes 1000] [--wam-moves M]

**Physics steps per second** (``bcijax.sim.physics.scene`` of ``physics_config(arm, T_c)``, ``T_c`` the
pick-and-place control period, 1/64 s: the Jaco2 at 4 substeps of 3.9 ms, the WAM at 8 of 2 ms). The arm
at a fixed in-limit configuration, held by its drives (the controls of a zero velocity command: the
servos' reference stays there, ctrl = q0): the Jaco2 at the pick-and-place ``q0_rad``, the WAM at
``wam_reach.start_configuration()``; the Jaco2's bottle stands on the table (MuJoCo C lets it sleep:
the scene enables sleeping; MJX steps it anyway). Steps/s = simulations x steps / seconds, the best of
``--repeats`` timed calls after a warm-up, at each batch size of ``--batches``:

- ``C mj_step loop``: ``mujoco.mj_step`` in a Python loop on one ``MjData`` (batch 1 only: one thread
  steps one simulation at this rate at any batch size);
- ``C Batch, 1 thread`` / ``C Batch, all cores``: ``mujoco.batch.Batch(model, n, nthread=1 or 0,
  persistent=True).step(nstep=K)``;
- ``C rollout, all cores``: ``mujoco.rollout.rollout`` from the same state, one ``MjData`` per core, a
  persistent thread pool (it records every step's state: the copy is part of its cost);
- ``MJX CPU``: ``jit`` of a ``lax.scan`` of K ``mjx.step`` over a ``vmap``-ed batch of
  ``physics.scene(config, for_mjx=True)`` (the scene less what MJX lacks: sleeping, the net contact
  force sensor), from its C state (``mjx.put_data``); the compilation (``lower().compile()``) is
  reported apart. Each MJX measurement runs in a subprocess of its own with :data:`MJX_CPU_FLAGS`
  appended to ``XLA_FLAGS`` (XLA reads it once, at start-up; ``benchmarks/bench_xla_flags.py``
  measures them), and at batch 1 also with the environment's flags as found ("default flags"). A
  subprocess that runs past its timeout (``--mjx-timeout-s``; for batches from 4,096
  ``--big-timeout-s``) is killed and reported as a hang, with the stage it was in. At batch 1 the MJX
  state after K steps is compared with MuJoCo C's (float64) from the same state.

**Pick-and-place with physics** (the ``pick-place`` document's defaults, cascade filter, ``--trials``
PRNG keys ``split(PRNGKey(0), n)``):

- ``kinematic, in graph``: ``pick_place_trial.run_trials`` on the kinematic plant in chunks of
  ``--chunk`` (the baseline; the compilation is the first call on one chunk, as in
  ``bench_pick_place.py``);
- ``host-stepped, BatchPhysics``: ``host_stepped.run_pick_place`` on ``host_physics.BatchPhysics`` of all
  trials, on every core, once per ``--lanes`` value in turn (1: the unsplit runner; 2: the pipelined one,
  each lane's control step overlapping the other lane's MuJoCo C step), with a note saying whether their
  results are identical. Its jitted pieces are cached per ``TrialConfig``, and ``n_filter_steps`` is part
  of it, so a short warm-up run would compile other functions: instead one run is timed in parts through a
  timing proxy around the plant, the first ``WARM_TICKS`` filter periods (which compile ``init`` and
  ``step``) apart from the rest, and the rest scaled to the whole trial is the time after compilation. The
  proxy also sums the time spent in the plant (MuJoCo C) against the rest (the jitted control step, the
  transfers, Python), and ``jax.monitoring``'s compile-duration events say how long JAX traced and
  compiled in each part (none is expected after the first periods);
- ``host-stepped, one at a time``: the same with ``n = 1`` (``BatchPhysics(config, 1, nthread=1)``) for
  ``--serial`` trials of the whole length after one untimed-for-the-rate trial (its compilation), per
  trial; the trials reuse the first keys, and their outcomes are compared with the batch's.

``--no-kinematic`` skips the in-graph baseline, ``--serial 0`` the trials one at a time.

**WAM episodes with physics** (``--only wam``): ``--wam-episodes`` ErrP episodes as ``jaquier-wam``
drives the arm (user s3, target (4;5) from (4;2), keys ``split(PRNGKey(0), n)``; every episode
the episode config's maximum of actions long, an episode that converged early holding still), host-stepped by
``host_stepped.run_reach`` on ``BatchPhysics`` of the WAM scene, once per ``--lanes``; the first move
(compilation) timed apart and the rest scaled to the whole episode; ``--wam-moves M`` times the first
M moves only (extrapolated).

Targets (issue 14): the 1,000 trials under 5 minutes after compilation on 2 cores, and at least 10x
faster per trial than one at a time (issue 27: under 300 s, with MuJoCo C's share).

Printed: Markdown tables with the CPU model, the load average before and after; ``--out DIR`` writes
``steps.csv``, ``pick_place.csv``, ``raw.json`` (and ``wam.csv``, ``wam.json``). ``--quick``
is a smoke run of every part at tiny sizes (batches 1 and 4, 8 trials of 16 filter steps, 1 alone),
still several minutes here: most of it is compiling. The default sizes take 25-35 min on the 2-core VM
(about 4 min of it in compilations, up to 6 min in MJX at 4,096 if it hangs).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bcijax.batch import MJX_CPU_FLAGS  # noqa: E402  (the library's opt-in XLA:CPU flags for MJX)
from bcijax.compilation import CompileClock  # noqa: E402

ARMS = ("jaco2", "wam")
OUTCOMES = ("completed", "failed_grasp", "safety_violated", "arm_contact", "object_lost")
#: filter periods timed apart at the start of a host-stepped run (they hold the compilation)
WARM_TICKS = 10


def emit(kind: str, **fields) -> None:
    print(f"{kind} {json.dumps(fields)}", flush=True)


def versions() -> dict:
    import importlib.metadata as meta

    out = {}
    for p in ("jax", "jaxlib", "mujoco", "mujoco-mjx"):
        try:
            out[p] = meta.version(p)
        except meta.PackageNotFoundError:
            out[p] = "-"
    return out


def mjx_steps(batch: int) -> int:
    """MJX steps per timed call: 100 at batch 1, about 1,024 environment steps per call above."""
    return 100 if batch == 1 else max(2, 1024 // batch)


def held_data(config, q0, for_mjx: bool = False):
    """A MuJoCo C ``MjData`` of ``config``'s scene with the arm at ``q0`` at rest, its drives holding it
    (the controls of a zero velocity command from ``drive_init(q0)``: the servos' reference, ctrl = q0),
    after ``mj_forward``."""
    import mujoco
    import numpy as np

    from bcijax.sim import physics

    model, _ = physics.scene(config, for_mjx=for_mjx)
    data = mujoco.MjData(model)
    qpos, qvel = physics.initial_state(config, q0)
    data.qpos[:], data.qvel[:] = qpos, qvel
    q0 = np.asarray(q0, float)
    drive = physics.drive_init(q0)
    _, ctrl = physics.drive_command(np, config, drive, np.zeros_like(q0), config.control_dt_s)
    data.ctrl[:] = ctrl
    mujoco.mj_forward(model, data)
    return data


# ------------------------------------------------------------------------------------------ MJX worker
def worker_mjx(arm: str, batch: int, steps: int, q0: list, dt: float, repeats: int, budget_s: float) -> None:
    """One MJX measurement (this process's XLA_FLAGS): RESULT, or PROGRESS lines up to where it hung."""
    import jax
    import mujoco
    import numpy as np
    from mujoco import mjx

    from bcijax.sim import physics

    emit("INFO", versions=versions(), xla_flags=os.environ.get("XLA_FLAGS", ""), devices=str(jax.devices()))
    config = physics.physics_config(arm, dt)
    model, _ = physics.scene(config, for_mjx=True)  # the scene less what MJX lacks (sleep, netforce)
    data = held_data(config, q0, for_mjx=True)
    mx = mjx.put_model(model)
    dx = mjx.put_data(model, data)
    batched = jax.device_put(
        jax.tree.map(lambda a: np.broadcast_to(np.asarray(a), (batch, *np.shape(a))), dx)
    )

    def rollout(d):
        def body(carry, _):
            return jax.vmap(lambda x: mjx.step(mx, x))(carry), None

        return jax.lax.scan(body, d, None, length=steps)[0]

    emit("PROGRESS", stage="compiling")
    start = time.perf_counter()
    compiled = jax.jit(rollout).lower(batched).compile()
    compile_s = time.perf_counter() - start
    emit("PROGRESS", stage=f"compiled in {compile_s:.0f} s, first call")
    start = time.perf_counter()
    out = jax.block_until_ready(compiled(batched))
    first_s = time.perf_counter() - start
    emit("PROGRESS", stage=f"first call {first_s:.1f} s, timing")
    times: list[float] = []
    while len(times) < repeats and (not times or sum(times) < budget_s) and first_s < budget_s:
        start = time.perf_counter()
        jax.block_until_ready(compiled(batched))
        times.append(time.perf_counter() - start)
    best = min(times) if times else first_s
    row = {
        "compile_s": compile_s,
        "first_call_s": first_s,
        "best_s": best,
        "calls_timed": len(times),
        "steps_per_s": batch * steps / best,
        "finite": bool(np.all(np.isfinite(np.asarray(out.qpos)))),
        "dtype": str(out.qpos.dtype),
    }
    if batch == 1:
        ref = held_data(config, q0, for_mjx=True)
        for _ in range(steps):
            mujoco.mj_step(model, ref)
        row["max_abs_dqpos_vs_c"] = float(np.max(np.abs(np.asarray(out.qpos[0], float) - ref.qpos)))
    emit("RESULT", **row)


def run_worker(argv: list[str], flags: bool, timeout_s: float) -> dict:
    """This script as a worker subprocess (its own process group, killed at ``timeout_s``)."""
    env = dict(os.environ)
    if flags:
        env["XLA_FLAGS"] = " ".join([*env.get("XLA_FLAGS", "").split(), *MJX_CPU_FLAGS])
    proc = subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), "--worker", *argv],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    got: dict = {"result": None, "info": {}, "stage": "starting (imports)", "tail": []}

    def read():
        for line in proc.stdout:
            kind, _, payload = line.rstrip("\n").partition(" ")
            if kind in ("RESULT", "INFO", "PROGRESS"):
                fields = json.loads(payload)
                if kind == "RESULT":
                    got["result"] = fields
                elif kind == "INFO":
                    got["info"] = fields
                else:
                    got["stage"] = fields["stage"]
            else:
                got["tail"] = (got["tail"] + [line.rstrip("\n")])[-15:]

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    start = time.perf_counter()
    try:
        proc.wait(timeout=timeout_s)
        status = "ok" if proc.returncode == 0 else f"failed (exit {proc.returncode})"
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        status = f"hang: killed after {timeout_s:.0f} s ({got['stage']})"
    reader.join(timeout=10)
    got.update(status=status, wall_s=time.perf_counter() - start)
    if status.startswith("failed"):
        print(f"worker {' '.join(argv)} {status}:\n" + "\n".join(got["tail"]), file=sys.stderr)
    return got


# ------------------------------------------------------------------------------------------- MuJoCo C
def best_of(repeats: int, fn) -> float:
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def c_rows(arm: str, config, q0, batches: list[int], total_steps: int, repeats: int) -> list[dict]:
    """MuJoCo C steps/s of ``config``'s scene held at ``q0``: the mj_step loop, Batch on 1 thread and on
    every core, rollout on every core, at each batch size (K = total_steps / batch steps per call); for a
    scene with more than one kinematic tree (the Jaco2's bottle), Batch on every core with sleeping off
    too, as MJX steps it."""
    import mujoco
    import mujoco.batch
    import mujoco.rollout
    import numpy as np

    from bcijax.sim import physics

    model, _ = physics.scene(config)
    awake_model = physics.scene(dataclasses.replace(config, sleep=False))[0] if model.ntree > 1 else None
    rows = []
    cores = len(os.sched_getaffinity(0))
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    for n in batches:
        k = max(1, total_steps // n)
        base = dict(arm=arm, batch=n, steps_per_call=k, compile_s=None, note="")
        if n == 1:
            data = held_data(config, q0)
            for _ in range(max(1, k // 10)):
                mujoco.mj_step(model, data)

            def loop(data=data, k=k):
                for _ in range(k):
                    mujoco.mj_step(model, data)

            seconds = best_of(repeats, loop)
            awake = getattr(data, "ntree_awake", None)
            note = f"{awake} of {model.ntree} kinematic trees awake" if awake is not None else ""
            rows.append({**base, "method": "C mj_step loop, 1 thread", "seconds": seconds, "note": note})
        held = held_data(config, q0)
        batches_c = [("C Batch, 1 thread", model, 1), (f"C Batch, all cores ({cores})", model, 0)]
        if awake_model is not None:
            batches_c.append((f"C Batch, all cores ({cores}), sleeping off", awake_model, 0))
        for label, m, nthread in batches_c:
            batch = mujoco.batch.Batch(m, n, nthread=nthread, persistent=True)
            batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
            batch.bind("qpos")[:] = held.qpos
            batch.bind("qvel")[:] = held.qvel
            batch.bind("ctrl")[:] = held.ctrl
            batch.forward()
            batch.step(nstep=max(1, k // 10))
            seconds = best_of(repeats, lambda batch=batch, k=k: batch.step(nstep=k))
            rows.append({**base, "method": label, "seconds": seconds, "note": f"nthread={batch.nthread}"})
            del batch
        state = np.empty(mujoco.mj_stateSize(model, spec))
        mujoco.mj_getState(model, held, state, spec)
        initial = np.tile(state, (n, 1))
        control = np.tile(held.ctrl, (n, 1, 1))
        datas = [mujoco.MjData(model) for _ in range(cores)]
        try:
            with mujoco.rollout.Rollout(nthread=cores) as pool:

                def roll(pool=pool, initial=initial, control=control, k=k, datas=datas):
                    pool.rollout(model, datas, initial, control, nstep=k)

                roll()
                seconds = best_of(repeats, roll)
            rows.append({**base, "method": f"C rollout, all cores ({cores})", "seconds": seconds})
        except Exception as exc:  # a method this build refuses is a row, not a crash
            rows.append(
                {**base, "method": f"C rollout, all cores ({cores})", "seconds": None, "note": str(exc)}
            )
    for r in rows:
        if r["seconds"]:
            r["steps_per_s"] = r["batch"] * r["steps_per_call"] / r["seconds"]
        r["status"] = "ok" if r["seconds"] else "failed"
    return rows


def mjx_rows(arm: str, q0, dt: float, batches: list[int], args) -> list[dict]:
    rows = []
    jobs = [(b, True) for b in batches] + [(1, False)]  # the default flags at batch 1 only
    for batch, flags in jobs:
        steps = mjx_steps(batch)
        timeout_s = args.big_timeout_s if batch >= 4096 else args.mjx_timeout_s
        argv = ["mjx", "--arm", arm, "--batch", str(batch), "--steps", str(steps)]
        argv += ["--q0", json.dumps([float(v) for v in q0]), "--dt", repr(dt)]
        argv += ["--repeats", str(args.repeats), "--budget-s", str(args.budget_s)]
        run = run_worker(argv, flags, timeout_s)
        setting = "flags" if flags else "default flags"
        print(f"  MJX {arm} batch {batch} [{setting}]: {run['status']}, {run['wall_s']:.0f} s", flush=True)
        r = run["result"] or {}
        row = dict(
            arm=arm,
            batch=batch,
            steps_per_call=steps,
            method=f"MJX CPU, {'XLA flags appended' if flags else 'default XLA flags'}",
            seconds=r.get("best_s"),
            compile_s=r.get("compile_s"),
            steps_per_s=r.get("steps_per_s"),
            status=run["status"],
            note="",
            xla_flags=run["info"].get("xla_flags", ""),
        )
        notes = []
        if "max_abs_dqpos_vs_c" in r:
            notes.append(f"max |dqpos| vs C after K steps {r['max_abs_dqpos_vs_c']:.1e}")
        if r and not r.get("finite", True):
            notes.append("NON-FINITE state")
        if r and r.get("calls_timed") == 0:
            notes.append("first call only")
        if run["status"] != "ok":
            notes.append(run["status"])
        row["note"] = "; ".join(notes)
        rows.append(row)
    return rows


# -------------------------------------------------------------------------------------- pick-and-place


class TimedPlant:
    """A plant's interface around ``plant``, timing the run: marks after ``mark_periods`` control periods
    and at ``events()``, and the seconds spent in the plant's ``grip``/``step``/``position``/
    ``object_pose`` (total and before the mark), its row views' (``part``, the pipelined runner's lanes)
    included: their calls run one at a time on the runner's thread, so the sum is the wall time spent
    in MuJoCo C (and the plant's NumPy), part of it overlapped by XLA computing another lane's step. A
    control period counts when every row has stepped."""

    def __init__(self, plant, mark_periods: int, clock: CompileClock):
        self.plant, self.mark_periods, self.clock = plant, mark_periods, clock
        self.n, self.config = plant.n, plant.config
        self.periods, self.rows_stepped, self.plant_s, self.plant_s_at_mark = 0, 0, 0.0, 0.0
        self.t_reset = self.t_mark = self.t_events = None
        self.compile_at_mark = self.compile_at_events = None

    def _timed(self, fn, *a):
        start = time.perf_counter()
        out = fn(*a)
        self.plant_s += time.perf_counter() - start
        return out

    def reset(self, q0_rad):
        self.plant.reset(q0_rad)
        self.t_reset = time.perf_counter()

    def position(self):
        return self._timed(self.plant.position)

    def object_pose(self):
        return self._timed(self.plant.object_pose)

    def grip(self, closed):
        return self._timed(self.plant.grip, closed)

    def step(self, qdot_rad_s, dt_s):
        self._timed(self.plant.step, qdot_rad_s, dt_s)
        self._stepped(self.n)

    def part(self, rows):
        return TimedRows(self, self.plant.part(rows))

    def _stepped(self, rows: int):
        self.rows_stepped += rows
        if self.rows_stepped >= self.n:
            self.rows_stepped -= self.n
            self.periods += 1
            if self.periods == self.mark_periods:
                self.t_mark, self.plant_s_at_mark = time.perf_counter(), self.plant_s
                self.compile_at_mark = self.clock.seconds

    def events(self):
        self.t_events = time.perf_counter()
        self.compile_at_events = self.clock.seconds
        return self.plant.events()


class TimedRows:
    """A row view of a :class:`TimedPlant`'s plant, timed into it."""

    def __init__(self, timed: TimedPlant, part):
        self.timed, self.part, self.n = timed, part, part.n

    def position(self):
        return self.timed._timed(self.part.position)

    def object_pose(self):
        return self.timed._timed(self.part.object_pose)

    def grip(self, closed):
        return self.timed._timed(self.part.grip, closed)

    def step(self, qdot_rad_s, dt_s):
        self.timed._timed(self.part.step, qdot_rad_s, dt_s)
        self.timed._stepped(self.n)


def outcome_counts(result) -> dict:
    import numpy as np

    out = {name: int(np.sum(np.asarray(getattr(result, name), bool))) for name in OUTCOMES}
    done = np.asarray(result.completed, bool)
    out["mean_time_s"] = float(np.mean(np.asarray(result.time_s)[done])) if done.any() else float("nan")
    return out


def host_stepped(
    config, params, keys, pconfig, nthread: int, warm_ticks: int, clock: CompileClock, lanes: int = 1
) -> dict:
    """One timed ``run_pick_place`` on ``BatchPhysics(pconfig, n, nthread)`` in ``lanes`` pipelined
    lanes (1: unsplit), split at ``warm_ticks``."""
    from bcijax.sim import host_stepped as hs
    from bcijax.sim.host_physics import BatchPhysics

    n = int(keys.shape[0])
    plant = TimedPlant(
        BatchPhysics(pconfig, n, nthread=nthread), warm_ticks * config.control_per_filter, clock
    )
    compiled0 = clock.seconds
    start = time.perf_counter()
    result = hs.run_pick_place(config, params, keys, plant, lanes=lanes)
    end = time.perf_counter()
    rest_ticks = config.n_filter_steps - warm_ticks
    rest_s = plant.t_events - plant.t_mark
    rest_plant_s = plant.plant_s - plant.plant_s_at_mark
    substeps = n * rest_ticks * config.control_per_filter * pconfig.substeps
    step_fn = hs.pick_place_program(config).step
    return dict(
        result=result,
        wall_s=end - start,
        init_s=plant.t_reset - start,  # init (compile + run), BatchPhysics.reset
        warm_s=plant.t_mark - start,  # the first warm_ticks filter periods, compilation included
        rest_s=rest_s,
        rest_ticks=rest_ticks,
        finish_s=end - plant.t_events,  # finish (compile + run)
        after_compile_s=rest_s * config.n_filter_steps / rest_ticks,
        plant_share=rest_plant_s / rest_s,
        physics_steps_per_s=substeps / rest_plant_s,
        step_cache_size=getattr(step_fn, "_cache_size", lambda: -1)(),
        jax_compile_s=clock.seconds - compiled0,  # the whole run's tracing and compiling
        jax_compile_warm_s=plant.compile_at_mark - compiled0,  # ... in the first warm_ticks periods
        jax_compile_rest_s=plant.compile_at_events - plant.compile_at_mark,  # ... after them (0 expected)
    )


def pick_place_rows(args) -> tuple[list[dict], list[str], str]:
    import dataclasses

    import jax
    import numpy as np

    from bcijax import documents
    from bcijax.sim import physics
    from bcijax.sim import pick_place_setup as setup
    from bcijax.sim import pick_place_trial as ppt

    config, params = setup.from_document(documents.defaults("pick-place"), "cascade", False)
    if args.filter_steps:
        config = dataclasses.replace(config, n_filter_steps=args.filter_steps)
    dt = float(params.mi.dt_s) / config.control_per_filter
    pconfig = physics.physics_config("jaco2", dt)
    keys = jax.random.split(jax.random.PRNGKey(0), args.trials)
    warm_ticks = min(WARM_TICKS, config.n_filter_steps - 1)
    seconds_of_trial = config.n_filter_steps * float(params.mi.dt_s)
    rows, notes = [], []
    size = f"{args.trials:,} x {seconds_of_trial:.0f} s"

    clock = CompileClock()
    if args.kinematic:  # the kinematic in-graph baseline: compile on one chunk, then every trial
        chunk = min(args.chunk, args.trials)
        compiled0 = clock.seconds
        start = time.perf_counter()
        ppt.run_trials(config, params, keys[:chunk], chunk_size=chunk)
        first = time.perf_counter() - start
        kin_compile = clock.seconds - compiled0
        start = time.perf_counter()
        kin = ppt.run_trials(config, params, keys, chunk_size=chunk)
        wall = time.perf_counter() - start
        kin_compile_after = clock.seconds - compiled0 - kin_compile
        print(f"  kinematic in graph: {first:.0f} s first chunk, {wall:.0f} s all", flush=True)
        notes.append(
            f"kinematic in graph: JAX compiled {kin_compile:.1f} s in the first call and "
            f"{kin_compile_after:.2f} s in the timed one"
        )
        rows.append(
            dict(
                run=f"kinematic, in graph (run_trials, chunks of {chunk})",
                trials=args.trials,
                compile_s=first,
                compile_what=f"first call on one chunk of {chunk} (JAX compiling {kin_compile:.1f} s)",
                jax_compile_after_s=kin_compile_after,
                after_compile_s=wall,
                per_trial_s=wall / args.trials,
                plant_share=None,
                **outcome_counts(kin),
            )
        )

    # host-stepped on BatchPhysics, all trials, every core: unsplit and pipelined (--lanes), in turn
    cores = len(os.sched_getaffinity(0))
    batched = {}
    for lanes in args.lanes:
        hb = host_stepped(config, params, keys, pconfig, 0, warm_ticks, clock, lanes)
        batched[lanes] = hb
        how = "unsplit" if lanes == 1 else f"{lanes} pipelined lanes"
        print(
            f"  host-stepped batch, {how}: {hb['wall_s']:.0f} s in all, {hb['warm_s']:.0f} s first "
            f"{warm_ticks} ticks, {hb['after_compile_s']:.0f} s after compilation",
            flush=True,
        )
        rows.append(
            dict(
                run=f"host-stepped, BatchPhysics of {args.trials:,} on {cores} cores, {how}",
                trials=args.trials,
                lanes=lanes,
                compile_s=hb["warm_s"] + hb["finish_s"],
                compile_what=f"first {warm_ticks} filter periods ({hb['warm_s']:.1f} s, of which init "
                f"{hb['init_s']:.1f} s) + finish ({hb['finish_s']:.1f} s); JAX compiling "
                f"{hb['jax_compile_s']:.1f} s",
                after_compile_s=hb["after_compile_s"],
                per_trial_s=hb["after_compile_s"] / args.trials,
                plant_share=hb["plant_share"],
                wall_s=hb["wall_s"],
                physics_steps_per_s=hb["physics_steps_per_s"],
                **outcome_counts(hb["result"]),
            )
        )
        notes.append(
            f"host-stepped batch, {how}: one run of {hb['wall_s']:.1f} s; the {hb['rest_ticks']} filter "
            f"periods after the first {warm_ticks} took {hb['rest_s']:.1f} s, scaled to "
            f"{config.n_filter_steps} = {hb['after_compile_s']:.1f} s after compilation; in MuJoCo C "
            f"(grip, step, reads; the runner's thread waits in it) {hb['plant_share']:.0%} of it, "
            f"{hb['plant_share'] * hb['after_compile_s']:.0f} s, at {hb['physics_steps_per_s']:,.0f} "
            f"physics steps/s; the jitted step's cache holds {hb['step_cache_size']} compilation(s) "
            f"after the run; JAX compiled for {hb['jax_compile_warm_s']:.1f} s in the first "
            f"{warm_ticks} periods and {hb['jax_compile_rest_s']:.2f} s after them (jax.monitoring)"
        )
    if len(batched) > 1:  # the same keys, every lane setting: the same trials?
        first, *others = batched
        for lanes in others:
            same = jax.tree.leaves(
                jax.tree.map(
                    lambda a, b: bool(np.array_equal(a, b, equal_nan=True)),
                    batched[first]["result"],
                    batched[lanes]["result"],
                )
            )
            notes.append(
                f"lanes {lanes} against lanes {first}, same keys: {sum(same)} of {len(same)} result "
                f"fields identical (bit for bit)"
            )
    hb = batched[args.lanes[-1]]

    if args.serial:  # one at a time: n = 1, one thread (nothing to share a batch of one with)
        serial = []
        for i in range(args.serial + 1):
            one = host_stepped(config, params, keys[i : i + 1], pconfig, 1, warm_ticks, clock)
            serial.append(one)
            print(f"  host-stepped n=1, trial {i}: {one['wall_s']:.1f} s", flush=True)
        timed = serial[1:]
        per_trial = float(np.mean([s["wall_s"] for s in timed]))
        merged = jax.tree.map(lambda *a: np.concatenate(a), *[s["result"] for s in timed])
        rows.append(
            dict(
                run="host-stepped, one at a time (n = 1, 1 thread)",
                trials=len(timed),
                compile_s=serial[0]["wall_s"],
                compile_what=f"the first trial, whole (its compilation and its run; JAX compiling "
                f"{serial[0]['jax_compile_s']:.1f} s)",
                after_compile_s=per_trial * args.trials,
                per_trial_s=per_trial,
                plant_share=float(np.mean([s["plant_share"] for s in timed])),
                physics_steps_per_s=float(np.mean([s["physics_steps_per_s"] for s in timed])),
                **outcome_counts(merged),
            )
        )
        notes.append(
            f"one at a time: {len(timed)} timed trial(s) of the whole length, {per_trial:.2f} s each "
            f"(extrapolated to {args.trials:,} in the 'after compilation' column; the first trial, with "
            f"its compilation, took {serial[0]['wall_s']:.1f} s)"
        )
        # do the trials agree, batched and alone (same keys)?
        fields = ("completed", "failed_grasp", "safety_violated", "arm_contact", "object_lost", "tasks_done")
        same, diff = 0, 0.0
        for i, s in enumerate(serial):
            alone, batch = s["result"], hb["result"]
            same += all(np.asarray(getattr(alone, f))[0] == np.asarray(getattr(batch, f))[i] for f in fields)
            t_alone, t_batch = float(np.asarray(alone.time_s)[0]), float(np.asarray(batch.time_s)[i])
            if t_alone != t_batch:  # inf == inf: neither completed
                diff = max(diff, abs(t_alone - t_batch))
        notes.append(
            f"the same keys in the batch of {args.trials:,} and alone (n = 1): {same} of {len(serial)} "
            f"trials with the same outcomes and tasks done; completion times differ by up to {diff:.3g} s"
        )
    return rows, notes, size


# ------------------------------------------------------------------------------------------ WAM reaching
def wam_episode_moves(episodes: int, seed: int = 0):
    """The moves of ``episodes`` ErrP episodes as ``jaquier-wam`` drives the arm (the ``wam-reach``
    document's defaults, user s3, target (4;5) from start (4;2), keys ``split(PRNGKey(seed), n)``):
    from the start configuration (pointing at the centre) to the start cell, every action (an episode
    that converged early holds still for the rest: ``wam_reach.episode_moves``), the back-off, the
    pointing at the inferred goal. Returns (params, q0 (7,), p_from, p_to (n, M, 3) m, steps per move)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from bcijax import documents
    from bcijax.papers import jaquier
    from bcijax.sim import errp as ee
    from bcijax.sim import wam_reach
    from bcijax.studies.jaquier_table2 import START_FIXED, cell, episode_config, subject_user

    doc = documents.defaults("wam-reach")
    s = jaquier.SUBJECTS[jaquier.WAM_SUBJECT]
    user = subject_user(doc.params.user, s.online_tpr, s.online_tnr)
    inference, config = doc.params.inference, episode_config(doc, log=True)
    n = config.n
    tabs = ee.tables(config, inference)
    target, start = cell(jaquier.TARGET_FIGS, n), cell(START_FIXED, n)
    episode = jax.jit(jax.vmap(lambda k: ee.episode_fn(config)(inference, user, tabs, target, start, k)))
    result, log = episode(jax.random.split(jax.random.PRNGKey(seed), episodes))
    params = doc.params.reach
    states_rc = jnp.stack(jnp.divmod(log.states, n), axis=-1).astype(jnp.int32)  # (n, T + 1, 2)
    goal_rc = jnp.stack(jnp.divmod(result.inferred, n), axis=-1).astype(jnp.int32)
    moves = jax.vmap(lambda s, k, g: wam_reach.episode_moves(params, s, k, g))
    p_from, p_to = moves(states_rc, result.n_actions, goal_rc)
    centre = wam_reach.cell_target_m(params, jnp.asarray((n // 2, n // 2)))
    first = jax.vmap(lambda rc: wam_reach.cell_target_m(params, rc))(states_rc[:, 0])
    p_from = jnp.concatenate([jnp.broadcast_to(centre, first.shape)[:, None], p_from], axis=1)
    p_to = jnp.concatenate([first[:, None], p_to], axis=1)
    q0 = np.asarray(wam_reach.start_configuration(params), float)
    n_actions = np.asarray(result.n_actions)
    return params, q0, np.asarray(p_from), np.asarray(p_to), wam_reach.action_steps(params), n_actions


def wam_rows(args) -> tuple[list[dict], list[str], str]:
    """``--wam-episodes`` episodes host-stepped on ``BatchPhysics`` of the WAM scene (every core), for
    each ``--lanes``; the first move (its compilation) timed apart, the rest scaled to the episode."""
    import jax
    import numpy as np

    from bcijax.sim import host_stepped as hs
    from bcijax.sim import physics, wam_reach
    from bcijax.sim.host_physics import BatchPhysics

    start = time.perf_counter()
    params, q0, p_from, p_to, steps, n_actions = wam_episode_moves(args.wam_episodes)
    setup_s = time.perf_counter() - start
    all_moves = p_from.shape[1]
    moves = min(all_moves, args.wam_moves) if args.wam_moves else all_moves
    p_from, p_to = p_from[:, :moves], p_to[:, :moves]
    n = args.wam_episodes
    pconfig = physics.physics_config("wam", float(params.dt_s))
    model = wam_reach.reach_model()
    clock = CompileClock()
    rows, notes, finals = [], [], {}
    cores = len(os.sched_getaffinity(0))
    seconds = all_moves * steps * float(params.dt_s)
    size = f"{n:,} episodes x {all_moves} moves of {steps} steps ({seconds:.1f} s)"
    notes.append(
        f"WAM episodes: {setup_s:.1f} s to simulate the ErrP episodes and build the moves (actions "
        f"{int(n_actions.min())}-{int(n_actions.max())}, mean {n_actions.mean():.1f}); "
        + (f"timed on the first {moves} moves of {all_moves}" if moves < all_moves else "the whole episodes")
    )
    for lanes in args.lanes:
        plant = TimedPlant(BatchPhysics(pconfig, n), steps, clock)
        compiled0 = clock.seconds
        t0 = time.perf_counter()
        q, log = hs.run_reach(model, params, q0, p_from, p_to, steps, plant, lanes=lanes)
        end = time.perf_counter()
        rest_s, rest_moves = end - plant.t_mark, moves - 1
        rest_plant_s = plant.plant_s - plant.plant_s_at_mark
        after = rest_s * (all_moves - 1) / rest_moves
        finals[lanes] = (q, log)
        how = "unsplit" if lanes == 1 else f"{lanes} pipelined lanes"
        substeps = n * rest_moves * steps * pconfig.substeps
        err = np.linalg.norm(log.p_pointer_m[:, :, -1] - p_to, axis=-1)
        print(
            f"  WAM host-stepped, {how}: {end - t0:.0f} s in all, {after:.0f} s after compilation", flush=True
        )
        rows.append(
            dict(
                run=f"WAM host-stepped, BatchPhysics of {n:,} on {cores} cores, {how}",
                episodes=n,
                lanes=lanes,
                compile_s=plant.t_mark - t0,
                compile_what=f"the first move ({steps} control steps; JAX compiling "
                f"{plant.compile_at_mark - compiled0:.1f} s)",
                after_compile_s=after,
                per_episode_s=after / n,
                plant_share=rest_plant_s / rest_s,
                physics_steps_per_s=substeps / rest_plant_s,
                wall_s=end - t0,
                worst_end_error_mm=float(err.max() * 1e3),
            )
        )
        notes.append(
            f"WAM, {how}: {moves - 1} moves after the first in {rest_s:.1f} s, scaled to {all_moves - 1}: "
            f"{after:.1f} s after compilation; in MuJoCo C {rest_plant_s / rest_s:.0%} "
            f"({substeps / rest_plant_s:,.0f} physics steps/s); JAX compiled "
            f"{clock.seconds - plant.compile_at_mark:.2f} s after the first move"
        )
    if len(finals) > 1:
        first, *others = finals
        for lanes in others:
            same = all(
                np.array_equal(a, b)
                for a, b in zip(jax.tree.leaves(finals[first]), jax.tree.leaves(finals[lanes]), strict=True)
            )
            notes.append(f"WAM lanes {lanes} against lanes {first}: final joints and logs identical: {same}")
    return rows, notes, size


# ----------------------------------------------------------------------------------------------- output
def fmt_s(s) -> str:
    if s is None or s != s:
        return "-"
    if s >= 100:
        return f"{s:.0f} s"
    if s >= 1:
        return f"{s:.1f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.1f} ms"
    return f"{s * 1e6:.0f} us"


def fmt_rate(r) -> str:
    return "-" if r is None else f"{r:,.0f}"


def markdown(head: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in body])


def ratio(a, b) -> str:
    return f"{a / b:.3g}x" if a and b else "-"


def steps_table(rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    """One row per (arm, batch, method); ratios against the arm's mj_step loop and against the fastest
    MuJoCo C method at the same batch size."""
    head = ["arm", "batch", "method", "K", "compile", "steps/s", "vs C mj_step loop", "vs best C here"]
    head.append("notes")
    loop = {r["arm"]: r.get("steps_per_s") for r in rows if r["method"].startswith("C mj_step")}
    best_c: dict = {}
    for r in rows:
        if r["method"].startswith("C ") and r.get("steps_per_s"):
            key = (r["arm"], r["batch"])
            best_c[key] = max(best_c.get(key, 0.0), r["steps_per_s"])
    body = []
    for r in rows:
        rate = r.get("steps_per_s")
        body.append(
            [
                r["arm"],
                f"{r['batch']:,}",
                r["method"],
                str(r["steps_per_call"]),
                fmt_s(r.get("compile_s")),
                fmt_rate(rate) if rate else (r.get("status") or "-"),
                ratio(rate, loop.get(r["arm"])),
                ratio(rate, best_c.get((r["arm"], r["batch"]))),
                r.get("note", ""),
            ]
        )
    return head, body


def pick_table(rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    head = ["run", "compilation", "trials after compilation", "per trial", "in the plant", *OUTCOMES]
    head += ["mean completion"]
    body = []
    for r in rows:
        share = "-" if r.get("plant_share") is None else f"{r['plant_share']:.0%}"
        after = fmt_s(r["after_compile_s"])
        if r["run"].startswith("host-stepped, one"):
            after += " (extrapolated)"
        counts = [f"{r[o]} / {r['trials']}" for o in OUTCOMES]
        body.append(
            [
                r["run"],
                f"{fmt_s(r['compile_s'])}: {r['compile_what']}",
                after,
                fmt_s(r["per_trial_s"]),
                share,
                *counts,
                fmt_s(r["mean_time_s"]),
            ]
        )
    return head, body


def write_csv(path: Path, head: list[str], body: list[list[str]]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(head)
        w.writerows(body)


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "bcijax"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        return out.stdout.strip() + (" + uncommitted changes under bcijax/" if dirty else "")
    except OSError:
        return "?"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--worker", choices=("mjx",), help=argparse.SUPPRESS)
    parser.add_argument("--arm", choices=ARMS, help=argparse.SUPPRESS)
    parser.add_argument("--batch", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--q0", help=argparse.SUPPRESS)
    parser.add_argument("--dt", type=float, help=argparse.SUPPRESS)
    parser.add_argument("--quick", action="store_true", help="tiny sizes: a smoke run of every part")
    parser.add_argument(
        "--only", nargs="+", choices=("c", "mjx", "pick", "wam"), default=["c", "mjx", "pick", "wam"]
    )
    parser.add_argument("--trials", type=int, default=1000, help="pick-and-place trials")
    parser.add_argument("--serial", type=int, default=3, help="timed trials one at a time (n = 1; 0: none)")
    parser.add_argument(
        "--lanes", type=int, nargs="+", default=[1, 2], help="host-stepped runs: pipelined lanes (1: unsplit)"
    )
    parser.add_argument(
        "--no-kinematic", dest="kinematic", action="store_false", help="skip the in-graph run"
    )
    parser.add_argument("--wam-episodes", type=int, default=1000, help="WAM ErrP episodes with physics")
    parser.add_argument("--wam-moves", type=int, help="time the first M moves of each episode (default: all)")
    parser.add_argument("--chunk", type=int, default=500, help="kinematic in-graph chunk size")
    parser.add_argument("--filter-steps", type=int, help="trial length in filter steps (default: 1,920)")
    parser.add_argument("--arms", nargs="+", choices=ARMS, default=list(ARMS))
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 256, 4096])
    parser.add_argument("--c-steps", type=int, default=100_000, help="MuJoCo C steps per timed call")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls per measurement (best)")
    parser.add_argument("--budget-s", type=float, default=10.0, help="MJX: time for the timed calls")
    parser.add_argument("--mjx-timeout-s", type=float, default=600.0)
    parser.add_argument("--big-timeout-s", type=float, default=180.0, help="MJX at batches >= 4,096")
    parser.add_argument("--out", type=Path, help="folder for steps.csv, pick_place.csv, raw.json")
    args = parser.parse_args()

    if args.worker == "mjx":
        return worker_mjx(
            args.arm, args.batch, args.steps, json.loads(args.q0), args.dt, args.repeats, args.budget_s
        )
    if args.quick:
        args.trials, args.serial, args.chunk = min(args.trials, 8), min(args.serial, 1), min(args.chunk, 8)
        args.wam_episodes, args.wam_moves = min(args.wam_episodes, 4), min(args.wam_moves or 3, 3)
        args.filter_steps = args.filter_steps or 16
        args.batches = [1, 4]
        args.c_steps, args.repeats, args.budget_s = min(args.c_steps, 2000), 1, 2.0

    from bcijax.machine import cpu_model, describe

    started = time.perf_counter()
    load0 = os.getloadavg()
    print(
        f"bench_physics on {describe()}; load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}",
        flush=True,
    )

    import jax  # noqa: F401 - after the worker branch: the parent runs with the environment's XLA_FLAGS
    import numpy as np

    # every module of the run imported now, at one version: other engineers may edit them meanwhile,
    # and a module imported half an hour later would not match the ones imported before it
    from bcijax import documents
    from bcijax.sim import host_physics, host_stepped, physics, pick_place_trial, wam_reach  # noqa: F401
    from bcijax.sim import pick_place_setup as setup

    config, params = setup.from_document(documents.defaults("pick-place"), "cascade", False)
    dt = float(params.mi.dt_s) / config.control_per_filter
    q0 = {
        "jaco2": np.asarray(params.q0_rad, float),
        "wam": np.asarray(wam_reach.start_configuration(), float),
    }
    commit = git_commit()
    step_rows: list[dict] = []
    if "c" in args.only:
        for arm in args.arms:
            print(f"MuJoCo C, {arm}", flush=True)
            step_rows += c_rows(
                arm, physics.physics_config(arm, dt), q0[arm], args.batches, args.c_steps, args.repeats
            )
    if "mjx" in args.only:
        for arm in args.arms:
            print(f"MJX on CPU, {arm} (subprocesses)", flush=True)
            step_rows += mjx_rows(arm, q0[arm], dt, args.batches, args)
    step_rows.sort(key=lambda r: (ARMS.index(r["arm"]), r["batch"]))
    tables = {}
    load_steps = os.getloadavg()

    def save(pick=(), notes=(), loads=()):
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            for name, (head, body) in tables.items():
                write_csv(args.out / f"{name}.csv", head, body)
            raw = {"steps": step_rows, "pick_place": list(pick), "notes": list(notes), "load": list(loads)}
            (args.out / "raw.json").write_text(json.dumps(raw, indent=2, default=str))

    print(f"\n## bench_physics: {cpu_model()}, {len(os.sched_getaffinity(0))} cores")
    print(f"{describe()}; {json.dumps(versions())}; commit {commit} (at the start)")
    print(
        f"parent XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}; "
        f"MJX rows 'XLA flags appended': +{' '.join(MJX_CPU_FLAGS)!r}"
    )
    if step_rows:  # printed (and saved) before the pick-and-place part: a failure there keeps them
        print(
            f"load average {load0[0]:.2f} / {load0[1]:.2f} / {load0[2]:.2f} (1 / 5 / 15 min) before, "
            f"{load_steps[0]:.2f} / {load_steps[1]:.2f} / {load_steps[2]:.2f} after the step rates"
        )
        for arm in ARMS:
            pc = physics.physics_config(arm, dt)
            print(
                f"\n{arm}: timestep {pc.timestep_s * 1e3:.3f} ms "
                f"({pc.substeps} substeps of {dt * 1e3:.3f} ms), "
                f"q0 = {np.round(q0[arm], 4).tolist()}"
            )
        tables["steps"] = steps_table(step_rows)
        print("\n### Physics steps per second (simulations x steps / s; K steps per timed call)\n")
        print(markdown(*tables["steps"]), flush=True)
        save(loads=[load0, load_steps])
    if "pick" in args.only:
        print("\npick-and-place", flush=True)
        load_pick = os.getloadavg()
        pick, notes, size = pick_place_rows(args)
        load1 = os.getloadavg()
        tables["pick_place"] = pick_table(pick)
        print(f"\n### Pick-and-place with physics: {size} trials, cascade filter\n")
        print(
            f"load average {load_pick[0]:.2f} / {load_pick[1]:.2f} / {load_pick[2]:.2f} (1 / 5 / 15 min) "
            f"before, {load1[0]:.2f} / {load1[1]:.2f} / {load1[2]:.2f} after\n"
        )
        print(markdown(*tables["pick_place"]))
        print()
        for note in notes:
            print(f"- {note}")
        batch = [r for r in pick if r.get("run", "").startswith("host-stepped, BatchPhysics")][-1]
        alone = next((r for r in pick if r.get("run", "").startswith("host-stepped, one")), None)
        t, trials = batch["after_compile_s"], batch["trials"]
        t_1000 = t * 1000 / trials  # the batch's time is linear in its size (both parts are per trial)
        print(
            f"- target 1: {trials:,} trials after compilation in {t:.0f} s"
            + ("" if trials == 1000 else f", {t_1000:.0f} s for 1,000 extrapolated linearly (not measured)")
            + f" (under 300 s: {'met' if t_1000 < 300 else 'missed'}; on {len(os.sched_getaffinity(0))} "
            f"cores, {batch['lanes']} lane(s); MuJoCo C {batch['plant_share']:.0%} of it)"
        )
        if alone:
            ratio = alone["per_trial_s"] / batch["per_trial_s"]
            verdict = "met" if ratio >= 10 else "missed"
            print(f"- target 2: batched {ratio:.1f}x faster per trial than one at a time (>= 10x: {verdict})")
        if args.quick or args.filter_steps or args.trials != 1000:
            print("- (reduced sizes: the targets are for 1,000 trials of 120 s)")
        save(pick, notes, [load0, load_steps, load_pick, load1])
    if "wam" in args.only:
        print("\nWAM episodes with physics", flush=True)
        load_wam = os.getloadavg()
        wam, wam_notes, wam_size = wam_rows(args)
        load2 = os.getloadavg()
        print(f"\n### WAM ErrP episodes with physics: {wam_size}\n")
        print(
            f"load average {load_wam[0]:.2f} / {load_wam[1]:.2f} / {load_wam[2]:.2f} before, "
            f"{load2[0]:.2f} / {load2[1]:.2f} / {load2[2]:.2f} after\n"
        )
        head = ["run", "compilation", "after compilation", "per episode", "in MuJoCo C", "steps/s"]
        head.append("worst end-of-move error")
        body = [
            [
                r["run"],
                f"{fmt_s(r['compile_s'])}: {r['compile_what']}",
                fmt_s(r["after_compile_s"]) + (" (extrapolated)" if args.wam_moves else ""),
                fmt_s(r["per_episode_s"]),
                f"{r['plant_share']:.0%}",
                fmt_rate(r["physics_steps_per_s"]),
                f"{r['worst_end_error_mm']:.3f} mm",
            ]
            for r in wam
        ]
        tables["wam"] = (head, body)
        print(markdown(head, body))
        print()
        for note in wam_notes:
            print(f"- {note}")
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            write_csv(args.out / "wam.csv", head, body)
            (args.out / "wam.json").write_text(
                json.dumps({"rows": wam, "notes": wam_notes}, indent=2, default=str)
            )
    print(
        f"\n{time.perf_counter() - started:.0f} s in all" + (f"; written to {args.out}" if args.out else "")
    )


if __name__ == "__main__":
    main()
