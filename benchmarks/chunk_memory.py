"""Peak memory and time of one process computing one sweep chunk (docs/sweeps.md, "what a chunk costs").

    python benchmarks/chunk_memory.py OBJECTIVE CHUNK LEAF VALUE
    python benchmarks/chunk_memory.py errp-episode 1000 inference.tau 1.0

Prints the process's peak RSS before and after computing the chunk (``resource.getrusage``: the
maximum resident set size so far, so the difference is what the first chunk added: compilation and
the chunk's data) and the first (compiling) and second (warm) call times. Run each case in a fresh
process; not part of ``./run.sh bench``.
"""

from __future__ import annotations

import json
import resource
import sys
import time

from bcijax.sweeps import runner
from bcijax.sweeps import spec as specs


def main(objective: str, chunk: int, leaf: str, value: float) -> dict:
    raw = {
        "objective": objective,
        "trials": chunk,
        "seed": 0,
        "chunk": chunk,
        "design": {"kind": "list"},
        "vary": {leaf: {"values": [value]}},
    }
    task = runner.plan(specs.parse(raw, "<chunk_memory>")).task(0)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    start = time.perf_counter()
    runner.compute_chunk(task)
    first = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    start = time.perf_counter()
    runner.compute_chunk(task)
    warm = time.perf_counter() - start
    return {
        "objective": objective,
        "chunk": chunk,
        "rss_before_MB": round(before / 1024),
        "rss_peak_MB": round(after / 1024),
        "first_s": round(first, 1),
        "warm_s": round(warm, 2),
    }


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], int(sys.argv[2]), sys.argv[3], float(sys.argv[4]))))
