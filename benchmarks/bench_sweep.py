"""The sweep machinery against the bare batched call on the same work, the cost of a resume, and Dask
against the local executor, all in one process on this machine.

Work: the ``errp-episode`` objective (5 x 5 grid, greedy strategy, the seed's mean online user), 10
points (tau) x 1,000 trials = 10,000 episodes, in chunks of 1,000.

- bare: ``jit(vmap(trial))`` called chunk after chunk on one device with the same items: per chunk,
  gather the items' params and keys (``fold_in(PRNGKey(seed), t)``), call, fetch to NumPy; nothing
  else.
- sweep, 1 device: ``bcijax.sweeps.run_sweep`` with the local executor on one device, into a new folder:
  planning and validating every point, the same compiled calls, one Parquet file per chunk (atomic
  commit), the two tables and the figure.
- sweep, 1 device, without the figure: the same, less the figure (matplotlib, about 0.5 s).
- sweep, all devices: the same with one thread per CPU device (``use_cpu_cores``).
- resume: the same command again on the finished folder (nothing to compute), and on a folder with half
  its chunks deleted.
- Dask: a local cluster of one single-threaded worker process per core; cold (cluster start, each worker
  compiles) and warm (a second sweep on the same cluster).

Every timed run is warm (compiled once before) unless it says cold, the best of 3 where repeated. Run:
``python benchmarks/bench_sweep.py`` (about 3 minutes on 2 cores).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from bcijax import batch

DEVICES = batch.use_cpu_cores()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from bcijax import machine  # noqa: E402
from bcijax.sweeps import objectives, runner  # noqa: E402
from bcijax.sweeps import spec as specs  # noqa: E402

POINTS = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
TRIALS = 1000
CHUNK = 1000
REPEATS = 3  # timings are the best of this many


def make_spec() -> specs.Spec:
    raw = {
        "objective": "errp-episode",
        "trials": TRIALS,
        "seed": 0,
        "chunk": CHUNK,
        "design": {"kind": "list"},
        "vary": {"inference.tau": {"values": list(POINTS)}},
    }
    return specs.parse(raw, "<bench_sweep>")


def bare(spec: specs.Spec, repeats: int) -> tuple[float, np.ndarray]:
    """Seconds (best of ``repeats``, warm) for the bare batched calls, and their results for a check:
    per chunk, gather the items' params and keys, call, fetch to NumPy."""
    p = runner.plan(spec)
    fn = jax.jit(jax.vmap(objectives.get(spec.objective).build(spec.base)))
    items = np.arange(len(p.points) * spec.trials)

    def run() -> list:
        out = []
        for c in range(p.n_chunks):
            point, trial = np.divmod(items[c * CHUNK : (c + 1) * CHUNK], spec.trials)
            params = jax.tree.map(lambda a, point=point: a[point], p.params)
            out.append(jax.device_get(fn(params, runner.item_keys(spec.seed, trial))))
        return out

    with jax.enable_x64(False):
        run()  # compile
        best = np.inf
        for _ in range(repeats):
            start = time.perf_counter()
            out = run()
            best = min(best, time.perf_counter() - start)
    return best, np.concatenate([o["n_actions"] for o in out])


def timed_sweep(spec, out: Path, executor=None, figure=True, repeats=1) -> tuple[float, runner.SweepResult]:
    """Seconds (best of ``repeats``, each into a new folder ``out``-k) and the last result."""
    best = np.inf
    for k in range(repeats):
        start = time.perf_counter()
        result = runner.run_sweep(spec, Path(f"{out}-{k}"), executor, progress=False, figure=figure)
        best = min(best, time.perf_counter() - start)
    return best, result


def main() -> None:
    spec = make_spec()
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    print(f"bench_sweep on {machine.describe()}; {DEVICES} CPU devices")
    print(f"work: {len(POINTS)} points x {TRIALS} trials of errp-episode (5 x 5 grid), chunks of {CHUNK}")
    t_bare, n_actions = bare(spec, REPEATS)
    one = runner.LocalExecutor(jax.local_devices()[:1])
    cold, _ = timed_sweep(spec, tmp / "cold", one)
    t_one, result = timed_sweep(spec, tmp / "one", one, repeats=REPEATS)
    t_nofig, _ = timed_sweep(spec, tmp / "nofig", one, figure=False, repeats=REPEATS)
    assert np.array_equal(result.trials.n_actions.to_numpy(), n_actions), "sweep and bare call differ"
    timed_sweep(spec, tmp / "all_cold")  # compiles for the other devices
    t_all, _ = timed_sweep(spec, tmp / "all", repeats=REPEATS)
    t_resume_done, _ = timed_sweep(spec, tmp / "one", one)  # folder one-0: finished
    chunks = sorted((tmp / "one-0" / "chunks").glob("*.parquet"))
    for path in chunks[::2]:
        path.unlink()
    t_resume_half, _ = timed_sweep(spec, tmp / "one", one)
    rows = [
        ("bare jit(vmap) calls, 1 device", t_bare, t_bare),
        ("sweep, 1 device (cold: with compile)", cold, t_bare),
        ("sweep, 1 device", t_one, t_bare),
        ("sweep, 1 device, without the figure", t_nofig, t_bare),
        (f"sweep, {DEVICES} devices", t_all, t_bare),
        ("resume a finished sweep (1 device)", t_resume_done, t_bare),
        ("resume with half the chunks lost (1 device)", t_resume_half, t_bare),
    ]
    from bcijax.sweeps.dask_executor import DaskExecutor

    start = time.perf_counter()
    executor = DaskExecutor(workers=DEVICES)
    t_cluster = time.perf_counter() - start
    try:
        t_dask_cold, _ = timed_sweep(spec, tmp / "dask_cold", executor)
        t_dask, dask_result = timed_sweep(spec, tmp / "dask", executor)
    finally:
        executor.close()
    assert dask_result.trials.equals(result.trials), "Dask and local differ"
    rows += [
        (f"Dask local cluster start ({DEVICES} workers)", t_cluster, t_bare),
        (f"sweep on Dask, {DEVICES} workers (cold: workers compile)", t_dask_cold, t_bare),
        (f"sweep on Dask, {DEVICES} workers", t_dask, t_bare),
    ]
    print(f"{'run':58s} {'seconds':>8s} {'/ bare':>7s} {'trials/s':>9s}")
    n = len(POINTS) * TRIALS
    for name, seconds, base in rows:
        print(f"{name:58s} {seconds:8.2f} {seconds / base:7.2f} {n / seconds:9.0f}")
    for what, t in (("with the figure", t_one), ("without the figure", t_nofig)):
        overhead = t / t_bare - 1
        verdict = "met" if overhead <= 0.10 else "missed"
        print(f"sweep overhead on the same device, {what}: {overhead:+.1%} (target <= 10% at {n}: {verdict})")
    print(f"Dask / local ({DEVICES} devices), warm: {t_dask / t_all:.2f}")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
