"""XLA CPU flags: MJX step rate and the rest of bcijax's CPU kernels, default flags against the flags.

    .venv/bin/python benchmarks/bench_xla_flags.py [--out out/benchmarks/xla_flags]
        [--only mjx filters kinematics ik errp] [--batches 1 256 1024] [--big-batch 4096]

Two settings: **default** (``XLA_FLAGS`` as found in the environment) and **flags** (the same with
:data:`FLAGS` appended: no fusion emitters, no YNNPACK fusions; issue 14, mujoco#2957, jax#33761).
XLA reads ``XLA_FLAGS`` once, when JAX starts its backend, so every measurement runs in a fresh
subprocess of this script (``--worker ...``) with the setting in its environment; the parent collects
the workers' JSON lines and prints two Markdown tables (and writes them as CSV under ``--out``):

- **MJX.** ``mujoco.mjx.step`` on the bare WAM and the bare Jaco2 (``bcijax.robots.load_model``),
  from the park pose (``bcijax.robots.poses``, inside every joint range), ctrl zero: one jitted
  ``lax.scan`` of ``K`` steps over a vmapped batch. Compile time (``lower().compile()``) apart from the
  steady-state rate: the best of up to ``--repeats`` calls after one warm-up call, timed calls stopping
  once ``--budget-s`` is spent; a warm-up call longer than the budget is the only timed call. Rate =
  batch x K / time (environment steps per second). At batch 1 the final ``qpos`` is compared with
  MuJoCo C (``mj_step``, float64) from the same state. One subprocess per (setting, arm) runs
  ``--batches`` in turn (``--mjx-timeout-s``); ``--big-batch`` runs in a subprocess of its own
  (``--big-timeout-s``), and a subprocess that runs past its time is reported as a timeout, with
  what it was doing (compiling or running).
- **The rest.** The core timed kernels of ``bench_filters.py``, ``bench_kinematics.py``,
  ``bench_ik.py`` and ``bench_errp.py`` (their functions, at the sizes below), each benchmark in its
  own subprocess, default and flags run one after the other (so that the VM's drift affects both
  alike); non-JAX rows (the C filters, the MuJoCo C and Pinocchio loops) are controls that the flags
  cannot change: their ratio shows the machine's noise.

``--settings`` adds the two flags one at a time. The measurements and the decision they led to
(``bcijax.batch.mjx_cpu_flags``, opt-in, the fusion-emitter flag alone): ``docs/physics.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

#: The flags measured (issue 14): XLA:CPU's loop emitter instead of the fusion emitters, and no
#: YNNPACK fusions (an empty fusion-type list).
FLAGS = "--xla_cpu_use_fusion_emitters=false --xla_cpu_experimental_ynn_fusion_type="
#: The settings: name -> what is appended to XLA_FLAGS. ``default`` and ``flags`` run unless
#: ``--settings`` says otherwise; the two others take the flags apart.
SETTINGS = {
    "default": "",
    "flags": FLAGS,
    "no-fusion-emitters": "--xla_cpu_use_fusion_emitters=false",
    "no-ynn-fusions": "--xla_cpu_experimental_ynn_fusion_type=",
}
ROBOTS = ("wam", "jaco2")
REST = ("filters", "kinematics", "ik", "errp")

#: scan length K per batch: about 1,000 environment steps per call from batch 256 up (the default
#: flags run a few tens of steps per second there), 200 at batch 1
STEPS_PER_CALL = {1: 200, 256: 4, 1024: 2, 4096: 2}


def _emit(kind: str, **fields) -> None:
    print(f"{kind} {json.dumps(fields)}", flush=True)


# --------------------------------------------------------------------------------------------- workers
def _versions() -> dict:
    import importlib.metadata as meta

    return {p: meta.version(p) for p in ("jax", "jaxlib", "mujoco", "mujoco-mjx")}


def worker_mjx(robot: str, batches: list[int], repeats: int, budget_s: float) -> None:
    import jax
    import jax.numpy as jnp
    import mujoco
    import numpy as np
    from mujoco import mjx

    from bcijax.robots import load_model
    from bcijax.robots.poses import park_pose

    _emit("INFO", versions=_versions(), xla_flags=os.environ.get("XLA_FLAGS", ""))
    model = load_model(robot)
    mx = mjx.put_model(model)
    q0 = park_pose(robot)
    data = mjx.make_data(mx)
    data = data.replace(qpos=jnp.asarray(q0, data.qpos.dtype), ctrl=jnp.zeros_like(data.ctrl))
    for batch in batches:
        steps = STEPS_PER_CALL.get(batch, 2)
        batched = jax.tree.map(lambda a, b=batch: jnp.broadcast_to(a, (b, *a.shape)), data)

        def rollout(d, k=steps):
            def body(carry, _):
                return jax.vmap(lambda x: mjx.step(mx, x))(carry), None

            return jax.lax.scan(body, d, None, length=k)[0]

        _emit("PROGRESS", robot=robot, batch=batch, stage="compiling")
        start = time.perf_counter()
        compiled = jax.jit(rollout).lower(batched).compile()
        compile_s = time.perf_counter() - start
        _emit("PROGRESS", robot=robot, batch=batch, stage=f"compiled in {compile_s:.1f} s, running")
        start = time.perf_counter()
        out = jax.block_until_ready(compiled(batched))
        warm_s = time.perf_counter() - start
        times = []
        if warm_s > budget_s:
            times.append(warm_s)
        else:
            spent = 0.0
            while len(times) < repeats and (not times or spent < budget_s):
                start = time.perf_counter()
                jax.block_until_ready(compiled(batched))
                times.append(time.perf_counter() - start)
                spent += times[-1]
        row = {
            "robot": robot,
            "batch": batch,
            "steps_per_call": steps,
            "compile_s": compile_s,
            "warmup_s": warm_s,
            "best_s": min(times),
            "calls_timed": len(times),
            "warmup_only": warm_s > budget_s,
            "steps_per_s": batch * steps / min(times),
            "finite": bool(np.all(np.isfinite(np.asarray(out.qpos)))),
        }
        if batch == 1:
            ref = mujoco.MjData(model)
            ref.qpos[:] = q0
            for _ in range(steps):
                mujoco.mj_step(model, ref)
            row["max_abs_dq_vs_mujoco_c"] = float(np.max(np.abs(np.asarray(out.qpos[0]) - ref.qpos)))
            row["qpos_final"] = [float(v) for v in np.asarray(out.qpos[0])]
        _emit("RESULT", **row)


def _row(bench: str, case: str, seconds: float, control: bool = False, note: str = "") -> None:
    _emit("RESULT", benchmark=bench, case=case, seconds=seconds, control=control, note=note)


def worker_filters() -> None:
    """bench_filters.py's JAX kernels (and its C loop as a control), 10,000 trials x 1,600 steps."""
    sys.path.insert(0, str(HERE))

    import bench_filters as bf
    import jax
    import jax.numpy as jnp
    import numpy as np

    from bcijax.filters import cascade_params, dynamic_params

    _emit("INFO", versions=_versions(), xla_flags=os.environ.get("XLA_FLAGS", ""))
    lib, _ = bf.build_c()
    n_trials, n_steps = 10_000, 1600
    p2, p4 = bf.inputs(n_trials, n_steps)
    dyn, casc = dynamic_params(), cascade_params()
    x2, x4 = jnp.asarray(p2), jnp.asarray(p4)
    cmd = np.empty((n_steps, n_trials), np.int8)
    size = f"{n_trials:,} trials x {n_steps:,} steps"
    cases = {
        "2-class dynamic": (
            lambda: bf.dynamic_jax(dyn, x2),
            lambda: bf.dynamic_c(lib, dyn, p2, n_steps, n_trials, cmd),
        ),
        "4-class cascade": (
            lambda: bf.cascade_jax(casc, x4),
            lambda: bf.cascade_c(lib, casc, p4, n_steps, n_trials, cmd),
        ),
    }
    for name, (f_jax, f_c) in cases.items():
        start = time.perf_counter()
        jax.block_until_ready(f_jax())
        _row("filters", f"{name}, first call (compile)", time.perf_counter() - start)
        best = bf.interleaved({"jax": f_jax, "c": f_c}, 5)
        _row("filters", f"{name}, {size}, JAX", best["jax"], note="best of 5")
        _row("filters", f"{name}, {size}, C loop", best["c"], control=True, note="best of 5")


def worker_kinematics() -> None:
    """bench_kinematics.bench on both arms, batch 4,096 (float64 as that script; float32 too)."""
    sys.path.insert(0, str(HERE))
    import bench_kinematics as bk  # enables float64, as the script does

    _emit("INFO", versions=_versions(), xla_flags=os.environ.get("XLA_FLAGS", ""))
    batch = 4096
    for robot in ("jaco2", "wam"):
        start = time.perf_counter()
        r = bk.bench(robot, batch)
        _row("kinematics", f"{robot}: whole bench() incl. compiles", time.perf_counter() - start)
        _row("kinematics", f"{robot}: one jitted call, one q", r["jax_single_call_us"] * 1e-6, note="median")
        _row("kinematics", f"{robot}: trivial jitted call", r["trivial_jit_call_us"] * 1e-6, note="median")
        for key, label in (
            ("jax_batched_per_s", "batch last"),
            ("jax_vmap_per_s", "vmap"),
            ("jax_float32_per_s", "batch last, float32"),
        ):
            _row("kinematics", f"{robot}: {batch:,} q, {label}", batch / r[key], note="best of 30")
        for key, label in (("mujoco_loop_per_s", "MuJoCo C"), ("pinocchio_loop_per_s", "Pinocchio")):
            _row("kinematics", f"{robot}: {batch:,} q, {label} loop", batch / r[key], True, "best of 10")


def worker_ik(batch: int) -> None:
    """bench_ik.py: the batched step (any in-limit starts), then the single step (no peers)."""
    sys.path.insert(0, str(HERE))
    import bench_ik as bi

    _emit("INFO", versions=_versions(), xla_flags=os.environ.get("XLA_FLAGS", ""))
    for name, (rate, compile_s) in bi.batched(batch, clear=False).items():
        _row("ik", f"{name}: first call (compile), batch {batch:,}", compile_s)
        _row("ik", f"{name}: batched step, {batch:,} arms", batch / rate, note="best of 10")
    start = time.perf_counter()
    single = bi.single_step(15)  # turns JAX's async CPU dispatch off, so it runs last
    _row("ik", "single steps: setup incl. compiles and 15 x 200 calls", time.perf_counter() - start)
    for name, us in single.items():
        _row("ik", f"{name}: single step, one arm", us * 1e-6, note="median of 15 blocks of 200")


def worker_errp(episodes: int, repeats: int) -> None:
    """bench_errp.py's batched call (run_online), 1 and all CPU devices x 256 lanes; no NumPy loop."""
    from bcijax.batch import use_cpu_cores

    cores = use_cpu_cores()  # before JAX starts its backend, as bench_errp.py
    import jax
    import jax.numpy as jnp
    import numpy as np

    from bcijax.policies import errp
    from bcijax.sim import errp as ee
    from bcijax.users import errp_user

    _emit("INFO", versions=_versions(), xla_flags=os.environ.get("XLA_FLAGS", ""))
    params, user = errp.inference_params(), errp_user.errp_user_params(calibration="calibrated")
    rng = np.random.default_rng(0)
    goals = jnp.asarray((12 + rng.integers(1, 25, episodes)) % 25, jnp.int32)
    starts = jnp.full(episodes, 12, jnp.int32)
    keys = jax.random.split(jax.random.PRNGKey(0), episodes)
    config = ee.EpisodeConfig(n=5, max_actions=300)
    setups = sorted({1, cores})
    for devices in setups:
        start = time.perf_counter()
        ee.run_online(config, params, user, goals, starts, keys, lanes=256, devices=devices)
        _row("errp", f"{devices} device(s) x 256 lanes: first call (compile)", time.perf_counter() - start)
    best = dict.fromkeys(setups, float("inf"))
    for _ in range(repeats):
        for devices in setups:
            start = time.perf_counter()
            ee.run_online(config, params, user, goals, starts, keys, lanes=256, devices=devices)
            best[devices] = min(best[devices], time.perf_counter() - start)
    for devices in setups:
        case = f"{episodes:,} episodes, {devices} device(s) x 256 lanes"
        _row("errp", case, best[devices], note=f"best of {repeats}")


# ---------------------------------------------------------------------------------------------- parent
def environment(setting: str) -> dict:
    env = dict(os.environ)
    if SETTINGS[setting]:
        env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {SETTINGS[setting]}".strip()
    return env


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` so far (Linux /proc; None elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_worker(args: list[str], setting: str, timeout_s: float, stall_s: float = 60.0) -> dict:
    """Runs this script as a worker; returns its RESULT/INFO rows, and how it ended: ok, an exit
    status, a timeout (``timeout_s``), or a hang (no CPU time used for ``stall_s``: XLA's threads all
    waiting, as MJX at batch 4,096 with the flags)."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", *args]
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        env=environment(setting),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # its own process group: a timeout kills the worker and its children
    )
    results, info, progress, tail = [], {}, "started", []

    def read():
        nonlocal info, progress
        for line in proc.stdout:
            kind, _, payload = line.rstrip("\n").partition(" ")
            if kind == "RESULT":
                results.append(json.loads(payload))
            elif kind == "INFO":
                info = json.loads(payload)
            elif kind == "PROGRESS":
                progress = json.loads(payload)["stage"]
            else:
                tail.append(line.rstrip("\n"))
                del tail[:-20]

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    start = time.perf_counter()
    status, cpu, idle_since = None, cpu_seconds(proc.pid), time.perf_counter()
    while status is None:
        try:
            proc.wait(timeout=5)
            status = "ok" if proc.returncode == 0 else f"exit {proc.returncode}"
            continue
        except subprocess.TimeoutExpired:
            pass
        now, used = time.perf_counter(), cpu_seconds(proc.pid)
        if used is None or cpu is None or used > cpu + 0.05:
            cpu, idle_since = used, now
        if now - idle_since > stall_s:
            status = f"hang: no CPU time for {stall_s:.0f} s ({progress})"
        elif now - start > timeout_s:
            status = f"timeout after {timeout_s:.0f} s ({progress})"
        if status is not None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    reader.join(timeout=10)
    wall_s = time.perf_counter() - start
    if status.startswith("exit"):
        print(f"worker {' '.join(args)} [{setting}] failed: {status}\n" + "\n".join(tail), file=sys.stderr)
    return {"results": results, "info": info, "status": status, "wall_s": wall_s}


def git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?"


def model_commit() -> str:
    files = ["bcijax/robots/wam.xml", "bcijax/robots/jaco2.xml"]
    commit = git("log", "-1", "--format=%h", "--", *files)
    dirty = git("status", "--porcelain", "--", *files)
    return commit + (" + uncommitted changes" if dirty else "")


def fmt_s(seconds: float) -> str:
    if seconds != seconds:  # nan
        return "-"
    if seconds >= 1:
        return f"{seconds:.2f} s"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds * 1e6:.1f} us"


def mjx_part(args) -> list[dict]:
    rows = []
    for robot in args.robots:
        for setting in args.settings:
            jobs = [(args.batches, args.mjx_timeout_s)]
            if args.big_batch:
                jobs.append(([args.big_batch], args.big_timeout_s))
            for batches, timeout_s in jobs:
                worker = ["mjx", "--robot", robot, "--batches", *map(str, batches)]
                worker += ["--repeats", str(args.repeats), "--budget-s", str(args.budget_s)]
                run = run_worker(worker, setting, timeout_s, args.stall_s)
                print(f"mjx {robot} {batches} [{setting}]: {run['status']}, {run['wall_s']:.0f} s")
                done = {r["batch"]: r for r in run["results"]}
                for batch in batches:
                    r = done.get(batch, {"robot": robot, "batch": batch})
                    r.update(setting=setting, status="ok" if batch in done else run["status"])
                    r.update(versions=json.dumps(run["info"].get("versions", {})))
                    rows.append(r)
    return rows


def rest_part(args) -> list[dict]:
    rows = []
    for bench in args.only:
        if bench == "mjx":
            continue
        worker = {
            "filters": ["filters"],
            "kinematics": ["kinematics"],
            "ik": ["ik", "--ik-batch", str(args.ik_batch)],
            "errp": ["errp", "--errp-episodes", str(args.errp_episodes)],
        }[bench]
        for setting in args.settings:
            run = run_worker(worker, setting, args.rest_timeout_s, args.stall_s)
            print(f"{bench} [{setting}]: {run['status']}, {run['wall_s']:.0f} s")
            for r in run["results"]:
                rows.append({**r, "setting": setting, "status": run["status"]})
            if not run["results"]:
                rows.append({"benchmark": bench, "case": "-", "setting": setting, "status": run["status"]})
    return rows


def mjx_table(rows: list[dict], settings: list[str]) -> tuple[list[str], list[list[str]]]:
    head = ["robot", "batch", "K"]
    for setting in settings:
        head += [f"{setting}: compile", f"{setting}: steps/s"]
        head += [] if setting == "default" else [f"{setting} / default (rate)"]
    head.append("max abs dq vs MuJoCo C (" + " / ".join(settings) + ")")
    by = {(r["robot"], r["batch"], r["setting"]): r for r in rows}
    body = []
    for robot, batch in dict.fromkeys((r["robot"], r["batch"]) for r in rows):
        cells = [robot, f"{batch:,}", str(STEPS_PER_CALL.get(batch, 2))]
        base = by.get((robot, batch, "default"), {})
        for setting in settings:
            r = by.get((robot, batch, setting), {})
            if "steps_per_s" in r:
                rate = f"{r['steps_per_s']:,.0f}" + (" (1 call)" if r["warmup_only"] else "")
                cells += [f"{r['compile_s']:.1f} s", rate]
            else:
                cells += [r.get("status", "-"), "-"]
            if setting != "default":
                ok = "steps_per_s" in r and "steps_per_s" in base
                cells.append(f"{r['steps_per_s'] / base['steps_per_s']:.1f}x" if ok else "-")
        dq = [by.get((robot, batch, s), {}).get("max_abs_dq_vs_mujoco_c") for s in settings]
        cells.append(" / ".join("-" if v is None else f"{v:.1e}" for v in dq) if any(dq) else "-")
        body.append(cells)
    return head, body


def rest_table(rows: list[dict], settings: list[str]) -> tuple[list[str], list[list[str]]]:
    head = ["benchmark", "case"]
    for setting in settings:
        head += [setting] + ([] if setting == "default" else [f"{setting} / default (time)"])
    head += ["control", "note"]
    by = {(r["benchmark"], r["case"], r["setting"]): r for r in rows}
    body = []
    for bench, case in dict.fromkeys((r["benchmark"], r["case"]) for r in rows):
        got = {s: by.get((bench, case, s), {}) for s in settings}
        base = got.get("default", {}).get("seconds", float("nan"))
        cells, notes, control = [bench, case], [], False
        for setting, r in got.items():
            sec = r.get("seconds", float("nan"))
            cells.append(fmt_s(sec))
            if setting != "default":
                cells.append(f"{sec / base:.2f}" if sec == sec and base == base and base > 0 else "-")
            control |= bool(r.get("control"))
            if r.get("note") and r["note"] not in notes:
                notes.append(r["note"])
            if r.get("status", "ok") != "ok":
                notes.append(f"{setting}: {r.get('status', 'no result')}")
        body.append([*cells, "yes" if control else "", "; ".join(notes)])
    return head, body


def markdown(head: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--worker", choices=("mjx", *REST), help=argparse.SUPPRESS)
    parser.add_argument("--robot", choices=ROBOTS, help=argparse.SUPPRESS)
    parser.add_argument("--only", nargs="+", choices=("mjx", *REST), default=["mjx", *REST])
    parser.add_argument("--settings", nargs="+", choices=SETTINGS, default=["default", "flags"])
    parser.add_argument("--robots", nargs="+", choices=ROBOTS, default=list(ROBOTS), help="MJX")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 256, 1024])
    parser.add_argument("--big-batch", type=int, default=4096, help="0: none")
    parser.add_argument("--repeats", type=int, default=3, help="MJX: most timed calls after the warm-up")
    parser.add_argument("--budget-s", type=float, default=10.0, help="MJX: time for the timed calls")
    parser.add_argument("--mjx-timeout-s", type=float, default=420.0)
    parser.add_argument("--big-timeout-s", type=float, default=300.0)
    parser.add_argument("--stall-s", type=float, default=45.0, help="no CPU time for this long: a hang")
    parser.add_argument("--rest-timeout-s", type=float, default=300.0)
    parser.add_argument("--ik-batch", type=int, default=1024)
    parser.add_argument("--errp-episodes", type=int, default=10_000)
    parser.add_argument("--out", type=Path, help="folder for mjx.csv, rest.csv and raw.json")
    parser.add_argument("--tables-from", type=Path, help="a raw.json of an earlier run: print its tables")
    args = parser.parse_args()

    if args.worker == "mjx":
        return worker_mjx(args.robot, args.batches, args.repeats, args.budget_s)
    if args.worker == "filters":
        return worker_filters()
    if args.worker == "kinematics":
        return worker_kinematics()
    if args.worker == "ik":
        return worker_ik(args.ik_batch)
    if args.worker == "errp":
        return worker_errp(args.errp_episodes, 3)

    if args.tables_from:
        raw = json.loads(args.tables_from.read_text())
        report(raw["meta"], raw["mjx"], raw["rest"], raw["meta"]["settings"], args.out)
        return None
    sys.path.insert(0, str(ROOT))
    from bcijax.machine import describe

    started = time.perf_counter()
    load0 = os.getloadavg()[0]
    rest_rows = rest_part(args)
    mjx_rows = mjx_part(args) if "mjx" in args.only else []
    versions = next((r["versions"] for r in mjx_rows if r.get("versions") not in (None, "{}")), "")
    meta = {
        "machine": f"{describe()}; load {load0:.1f} at start, {os.getloadavg()[0]:.1f} at end; "
        f"{time.perf_counter() - started:.0f} s in all",
        "commit": f"commit {git('rev-parse', '--short', 'HEAD')}; arm models at {model_commit()}; {versions}",
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "settings": args.settings,
        "argv": sys.argv[1:],
    }
    report(meta, mjx_rows, rest_rows, args.settings, args.out)
    return None


def report(meta: dict, mjx_rows: list, rest_rows: list, settings: list[str], out: Path | None) -> None:
    print(f"\n{meta['machine']}\n{meta['commit']}; arguments: {' '.join(meta['argv']) or '(none)'}")
    print(f"default: XLA_FLAGS={meta['xla_flags']!r} as found; the others append to it:")
    for setting in settings:
        if setting != "default":
            print(f"- {setting}: {SETTINGS[setting]!r}")
    tables = {}
    if mjx_rows:
        tables["mjx"] = mjx_table(mjx_rows, settings)
        print("\nMJX: mjx.step, lax.scan of K steps over a vmapped batch, environment steps per second")
        print(markdown(*tables["mjx"]))
    if rest_rows:
        tables["rest"] = rest_table(rest_rows, settings)
        print("\nThe rest of bcijax: seconds per timed kernel (lower is faster); control = no JAX")
        print(markdown(*tables["rest"]))
    if out:
        sys.path.insert(0, str(HERE))
        from bench_physics import write_csv

        out.mkdir(parents=True, exist_ok=True)
        for name, (head, body) in tables.items():
            write_csv(out / f"{name}.csv", head, body)
        raw = {"meta": meta, "mjx": mjx_rows, "rest": rest_rows}
        (out / "raw.json").write_text(json.dumps(raw, indent=2))
        print(f"\nwritten to {out}")


if __name__ == "__main__":
    main()
