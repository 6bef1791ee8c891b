"""Filter-steps per second: JAX (``run_trials``) against a single-threaded C loop and NumPy, same run.

    ./run.sh bench            # or: .venv/bin/python benchmarks/bench_filters.py [--trials ...] [--repeats N]

For each batch size, the same float32 classifier outputs go through the 2-class dynamic filter and the
4-class cascade (seed parameters) in three implementations of one algorithm: JAX
(:func:`bcijax.filters.run_trials`, jit, time first, trials last), C (``benchmarks/c/filters.c``,
compiled here with ``cc -O3``, one thread, called through ctypes on the same arrays) and NumPy
(``benchmarks/numpy_filters.py``, vectorised over trials). The implementations are timed interleaved
(JAX, C, NumPy, JAX, C, ...), ``--repeats`` rounds after one warm-up, and each reports its best round,
so that load from other processes affects all of them alike. The commands of C and NumPy are compared
with JAX's (agreement: float32 sines differ in the last bit, which can flip a decision at a threshold).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from numpy_filters import cascade_numpy, dynamic_numpy

from bcijax.filters import (
    cascade_filter,
    cascade_params,
    dynamic_filter,
    dynamic_params,
    run_trials,
)
from bcijax.machine import describe

C_SOURCE = Path(__file__).parent / "c" / "filters.c"
DYN_FIELDS = "omega psi chi phi alpha1 alpha2 step_scale y0 command_threshold free_force_max".split()


class CDynParams(ctypes.Structure):
    _fields_ = [(n, ctypes.c_float) for n in DYN_FIELDS] + [
        ("clamp", ctypes.c_int32),
        ("reset_on_command", ctypes.c_int32),
        ("prob_tol", ctypes.c_float),
    ]


def c_params(p) -> CDynParams:
    return CDynParams(
        *[float(getattr(p, n)) for n in DYN_FIELDS], int(p.clamp), int(p.reset_on_command), float(p.prob_tol)
    )


def build_c() -> tuple[ctypes.CDLL, str]:
    """Compile ``benchmarks/c/filters.c`` with ``cc -O3`` into a temporary shared library."""
    out = Path(tempfile.mkdtemp()) / "libfilters.so"
    cmd = ["cc", "-O3", "-shared", "-fPIC", "-o", str(out), str(C_SOURCE), "-lm"]
    subprocess.run(cmd, check=True)
    version = subprocess.run(["cc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    return ctypes.CDLL(str(out)), f"{' '.join(cmd[:3])} ({version})"


@jax.jit
def dynamic_jax(params, xs):
    """(T, B) probabilities -> commands (T, B)."""
    return run_trials(dynamic_filter, params, xs)[1].command


def dynamic_c(lib, params, p2, n_steps: int, n_trials: int, out) -> None:
    """The 2-class filter in the C loop of ``c/filters.c``: ``p2`` in, commands into ``out``."""
    lib.dynamic_run(
        ctypes.byref(c_params(params)),
        p2.ctypes.data_as(ctypes.c_void_p),
        ctypes.c_int64(n_steps),
        ctypes.c_int64(n_trials),
        out.ctypes.data_as(ctypes.c_void_p),
    )


def cascade_c(lib, params, p4, n_steps: int, n_trials: int, out) -> None:
    """The 4-class cascade in the C loop of ``c/filters.c``: ``p4`` in, commands into ``out``."""
    lib.cascade_run(
        ctypes.byref(c_params(params.direction)),
        ctypes.byref(c_params(params.sense)),
        ctypes.c_int32(int(params.reset_sense_on_switch)),
        ctypes.c_float(float(params.prob_tol)),
        p4.ctypes.data_as(ctypes.c_void_p),
        ctypes.c_int64(n_steps),
        ctypes.c_int64(n_trials),
        out.ctypes.data_as(ctypes.c_void_p),
    )


@jax.jit
def cascade_jax(params, xs):
    """(T, 4, B) probability vectors -> commands (T, B)."""
    return run_trials(cascade_filter, params, xs)[1].command


def inputs(n_trials: int, n_steps: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Correlated synthetic probabilities: (T, B) for 2 classes and (T, 4, B) for 4 (float32)."""
    rng = np.random.default_rng(seed)
    logits = rng.standard_normal((n_steps, 4, n_trials), dtype=np.float32)
    logits[1:] += 0.9 * logits[:-1]  # cheap temporal correlation
    p4 = np.exp(logits - logits.max(axis=1, keepdims=True))
    p4 /= p4.sum(axis=1, keepdims=True)
    p2 = (1 / (1 + np.exp(-logits[:, 0]))).astype(np.float32)
    return p2, p4.astype(np.float32)


def interleaved(fns: dict, repeats: int) -> dict:
    """Best time of each callable over ``repeats`` interleaved rounds (after one warm-up each)."""
    for fn in fns.values():
        jax.block_until_ready(fn())
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            jax.block_until_ready(fn())
            best[name] = min(best[name], time.perf_counter() - start)
    return best


def bench(lib, n_trials: int, n_steps: int, repeats: int, numpy_repeats: int) -> list[dict]:
    p2, p4 = inputs(n_trials, n_steps)
    rows = []
    dyn, casc = dynamic_params(), cascade_params()
    cmd_c = np.empty((n_steps, n_trials), np.int8)
    x2_j, x4_j = jnp.asarray(p2), jnp.asarray(p4)
    cases = {
        "2-class dynamic": (
            lambda: dynamic_jax(dyn, x2_j),
            lambda: dynamic_c(lib, dyn, p2, n_steps, n_trials, cmd_c),
            lambda: dynamic_numpy(dyn, p2),
        ),
        "4-class cascade": (
            lambda: cascade_jax(casc, x4_j),
            lambda: cascade_c(lib, casc, p4, n_steps, n_trials, cmd_c),
            lambda: cascade_numpy(casc, p4),
        ),
    }
    steps = n_trials * n_steps
    for name, (f_jax, f_c, f_np) in cases.items():
        compile_s = time.perf_counter()
        jax.block_until_ready(f_jax())
        compile_s = time.perf_counter() - compile_s
        best = interleaved({"jax": f_jax, "c": f_c}, repeats)
        t_np = interleaved({"numpy": f_np}, numpy_repeats)["numpy"]
        ref = np.asarray(f_jax())
        f_c()
        agree_c = float(np.mean(cmd_c == ref))
        agree_np = float(np.mean(f_np() == ref))
        rows.append(
            {
                "filter": name,
                "trials": n_trials,
                "steps": n_steps,
                "jax_msteps_per_s": steps / best["jax"] / 1e6,
                "c_msteps_per_s": steps / best["c"] / 1e6,
                "numpy_msteps_per_s": steps / t_np / 1e6,
                "jax_over_c": best["c"] / best["jax"],
                "jax_over_numpy": t_np / best["jax"],
                "agreement_c": agree_c,
                "agreement_numpy": agree_np,
                "jax_first_call_s": compile_s,
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--steps", type=int, default=1600)
    parser.add_argument("--repeats", type=int, default=5, help="interleaved rounds of JAX and C")
    parser.add_argument("--numpy-repeats", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("out/benchmarks/filters.json"))
    args = parser.parse_args()

    lib, compiler = build_c()
    rows = [r for n in args.trials for r in bench(lib, n, args.steps, args.repeats, args.numpy_repeats)]
    print(
        f"\nfilter-steps per second (M), best of {args.repeats} interleaved rounds; {describe()}, "
        f"load {os.getloadavg()[0]:.1f}; {jax.devices()[0].platform}; C: {compiler}, one thread"
    )
    print("| filter | trials x steps | JAX | C | NumPy | JAX / C | JAX / NumPy | same as C | first call |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['filter']} | {r['trials']:,} x {r['steps']:,} | {r['jax_msteps_per_s']:.0f} | "
            f"{r['c_msteps_per_s']:.1f} | {r['numpy_msteps_per_s']:.1f} | {r['jax_over_c']:.1f}x | "
            f"{r['jax_over_numpy']:.1f}x | {100 * r['agreement_c']:.4f}% | {r['jax_first_call_s']:.2f} s |"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=2))
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
