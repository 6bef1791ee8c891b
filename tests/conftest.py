"""Shared test set-up: float64 enabled so reference comparisons are exact to rounding.

Float32 behaviour is tested explicitly (parameters built with ``dtype=jnp.float32``), and every
kernel under test is jitted once per module (``lax.scan`` inside ``run``/``simulate`` is jitted).
"""

import gc
import os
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

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update(
    "jax_persistent_cache_min_compile_time_secs",
    float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
)
jax.config.update("jax_enable_x64", True)
# two CPU devices, so that pooled batches (bcijax.batch.map_pooled) also run split across devices
jax.config.update("jax_num_cpu_devices", 2)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Free every compiled program when a test module ends.

    Each executable XLA:CPU keeps maps about 19 memory regions, and Linux allows a process 65,530
    (``vm.max_map_count``): a worker that runs half the suite's modules without freeing reached that
    limit, and XLA aborted inside a compilation ("Fatal Python error: Aborted"). A module reuses its
    own compiled functions; the next module compiles what it needs again.
    """
    yield
    jax.clear_caches()
    gc.collect()
