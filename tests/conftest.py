"""Shared test set-up: float64 enabled so reference comparisons are exact to rounding.

Float32 behaviour is tested explicitly (parameters built with ``dtype=jnp.float32``), and every
kernel under test is jitted once per module (``lax.scan`` inside ``run``/``simulate`` is jitted).
"""

import gc
import json
import os
import time
from pathlib import Path

# JAX's persistent compilation cache, shared by the test workers (and the processes tests start):
# a program that two test modules compile alike (a study's trial, the pick-and-place step) is compiled
# once per run, and a local re-run skips unchanged programs. Only programs that took 0.5 s or more
# are stored. The key is the program and everything that changes its code (JAX, XLA flags, devices).
_XLA_CACHE = Path(__file__).resolve().parent.parent / ".pytest_cache" / "xla"
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_XLA_CACHE))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

# XLA:CPU compiles 2-3x faster at LLVM optimisation level 0 with the loop emitter instead of the fusion
# emitters, and the suite's time is mostly compilation. The programs compute the same operations (the
# results agree to rounding: measured 2.8e-15 relative on an IK step, the pick-and-place trial's times
# equal); they run up to 3x slower, which the suite's small batches do not feel. Flags that XLA_FLAGS
# already names are left as they are.
_TEST_XLA_FLAGS = ("--xla_backend_optimization_level=0", "--xla_cpu_use_fusion_emitters=false")
_named = {flag.split("=", 1)[0] for flag in os.environ.get("XLA_FLAGS", "").split()}
os.environ["XLA_FLAGS"] = " ".join(
    [
        *os.environ.get("XLA_FLAGS", "").split(),
        *(f for f in _TEST_XLA_FLAGS if f.split("=", 1)[0] not in _named),
    ]
)

import jax  # noqa: E402  (after the cache's environment, which processes started by tests inherit)
import pytest  # noqa: E402

from bcijax.compilation import process_clock  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update(
    "jax_persistent_cache_min_compile_time_secs",
    float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
)
jax.config.update("jax_enable_x64", True)
# two CPU devices, so that pooled batches (bcijax.batch.map_pooled) also run split across devices
jax.config.update("jax_num_cpu_devices", 2)


#: what one test module may cost on the 2-core machine (wall time of its tests, s): the run's end lists the
#: modules over it, so that an issue sees what its tests add (the whole suite's budget is 10 minutes)
MODULE_BUDGET_S = 60.0
#: each worker's per-module times, read back by the controller at the end of the run
_BUDGET_DIR = _XLA_CACHE.parent / "bcijax-budget"
_CLOCK = process_clock()


def _is_controller(config) -> bool:
    return not hasattr(config, "workerinput")


def pytest_sessionstart(session):
    if _is_controller(session.config):
        _BUDGET_DIR.mkdir(parents=True, exist_ok=True)
        for old in _BUDGET_DIR.glob("*.jsonl"):
            old.unlink()


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The per-module budget table: wall time, compilation time, programs compiled and cache hits."""
    rows = []
    for path in _BUDGET_DIR.glob("*.jsonl"):
        rows += [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    if not rows:
        return
    rows.sort(key=lambda r: -r["wall_s"])
    write = terminalreporter.write_line
    terminalreporter.section(f"bcijax: test time per module (budget {MODULE_BUDGET_S:.0f} s a module)")
    write(f"{'module':38s} {'wall s':>7s} {'compile s':>9s} {'compiled':>8s} {'cache hits':>10s}")
    for r in rows:
        flag = "  OVER BUDGET" if r["wall_s"] > MODULE_BUDGET_S else ""
        write(
            f"{r['module']:38s} {r['wall_s']:7.1f} {r['compile_s']:9.1f} {r['compiled']:8d} "
            f"{r['cache_hits']:10d}{flag}"
        )
    wall, comp = sum(r["wall_s"] for r in rows), sum(r["compile_s"] for r in rows)
    write(
        f"{len(rows)} modules: {wall:.0f} s of test time, {comp:.0f} s compiling "
        f"({sum(r['compiled'] for r in rows)} programs compiled, {sum(r['cache_hits'] for r in rows)} "
        f"loaded from the cache); {sum(r['wall_s'] > MODULE_BUDGET_S for r in rows)} over budget"
    )


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs(request):
    """Time the module (:func:`pytest_terminal_summary` prints it) and free every compiled program when it
    ends.

    Each executable XLA:CPU keeps maps about 19 memory regions, and Linux allows a process 65,530
    (``vm.max_map_count``): a worker that runs half the suite's modules without freeing reached that
    limit, and XLA aborted inside a compilation ("Fatal Python error: Aborted"). A module reuses its
    own compiled functions; the next module compiles what it needs again.
    """
    before, start = _CLOCK.read(), time.perf_counter()
    yield
    spent = _CLOCK.read() - before
    record = {
        "module": Path(str(request.fspath)).name,
        "wall_s": time.perf_counter() - start,
        "compile_s": spent.seconds,
        "compiled": spent.compilations,
        "cache_hits": spent.cache_hits,
    }
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    with open(_BUDGET_DIR / f"{worker}.jsonl", "a") as f:
        f.write(json.dumps(record) + "\n")
    jax.clear_caches()
    gc.collect()
