"""Pick-and-place trials per compiled call: the cost of one 120 s trial at each chunk size, in one run.

    .venv/bin/python benchmarks/bench_chunk.py [16 24 48 128]        # both cores
    taskset -c 0 .venv/bin/python benchmarks/bench_chunk.py 16 48    # one core, as in the main job

For each chunk size, the cascade's trial (``pick_place_setup.experiment``) is compiled and one chunk run
(``first``), then two chunks are timed: milliseconds per trial. The main job runs two studies at once on
a 2-core machine, so its studies see about one core each. ``bcijax.sweeps.objectives.PICK_PLACE_CHUNK``
and the studies' chunk sizes were chosen from these figures.
"""

from __future__ import annotations

import sys
import time

import jax

from bcijax.machine import describe
from bcijax.sim import pick_place_setup as setup
from bcijax.sim import pick_place_trial as trial


def main(chunks: list[int]) -> None:
    config, params = setup.experiment("cascade")
    print(f"cascade trials of 120 s; {describe()}")
    print("| chunk | compile + first chunk | two chunks | per trial |")
    print("|---|---|---|---|")
    for chunk in chunks:
        keys = jax.random.split(jax.random.PRNGKey(0), 2 * chunk)
        start = time.perf_counter()
        trial.run_trials(config, params, keys[:chunk], chunk_size=chunk)
        first = time.perf_counter() - start
        start = time.perf_counter()
        trial.run_trials(config, params, keys, chunk_size=chunk)
        two = time.perf_counter() - start
        print(f"| {chunk} | {first:.1f} s | {two:.1f} s | {two / (2 * chunk) * 1e3:.0f} ms |", flush=True)


if __name__ == "__main__":
    main([int(c) for c in sys.argv[1:]] or [16, 24, 48, 128])
