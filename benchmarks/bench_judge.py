"""The whole-arm judge's cost in ``gillini-table1``: the same trials judged and unjudged, in one run.

    .venv/bin/python benchmarks/bench_judge.py [--trials 100] [--chunk 50]

For each filter, ``--trials`` pick-and-place trials of the ``pick-place`` document (120 s each) run
unjudged (:func:`~bcijax.sim.pick_place_trial.run_trials`, summaries only) and judged by MuJoCo C on the
whole arm (:func:`~bcijax.sim.pick_place_trial.judged_trials`, as ``gillini-table1`` runs them: the joint
logs judged in ``default_processes()`` spawned processes while the next chunk runs), each after its own
compilation. Then the judge alone on one chunk's logs, with and without its screen
(:mod:`bcijax.sim.arm_screen`), in this process. The issue's target: judged at most 1.5x unjudged.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from bcijax import documents
from bcijax.batch import map_chunked
from bcijax.machine import describe
from bcijax.sim import arm_check, pick_place_setup, pick_place_trial
from bcijax.studies.gillini_table1 import judge


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--chunk", type=int, default=50)
    args = parser.parse_args()
    keys = jax.random.split(jax.random.PRNGKey(0), args.trials)
    check = judge()
    print(f"{args.trials} trials x 120 s per filter, chunks of {args.chunk}; {describe()}")
    print(
        "| filter | unjudged | judged | judged / unjudged | judge alone, screen | no screen | screen gain |"
    )
    print("|---|---|---|---|---|---|---|")
    for filt in ("cascade", "argmax"):
        config, params = pick_place_setup.from_document(documents.defaults("pick-place"), filter=filt)
        batch = jax.tree.map(lambda a, n=args.trials: np.broadcast_to(a, (n, *np.shape(a))), params)
        # compile both programs first (one chunk each), then time the whole batch
        pick_place_trial.run_trials(config, params, keys[: args.chunk], chunk_size=args.chunk)
        start = time.perf_counter()
        pick_place_trial.run_trials(config, params, keys, chunk_size=args.chunk)
        plain = time.perf_counter() - start
        part = jax.tree.map(lambda a: a[: args.chunk], batch)
        _, joints = map_chunked(
            pick_place_trial._joints_fn(config), part, keys[: args.chunk], chunk_size=args.chunk
        )
        start = time.perf_counter()
        pick_place_trial.judged_trials(
            config,
            batch,
            keys,
            check,
            chunk_size=args.chunk,
            per_trial=True,
            processes=arm_check.default_processes(),
        )
        judged = time.perf_counter() - start
        q, qdot = np.asarray(joints.q_rad), np.asarray(joints.qdot_rad_s)
        alone = {}
        for screen in (True, False):
            start = time.perf_counter()
            arm_check.judge(check, q, qdot, screen=screen)
            alone[screen] = (time.perf_counter() - start) / len(q)
        print(
            f"| {filt} | {plain:.1f} s | {judged:.1f} s | {judged / plain:.2f}x | "
            f"{alone[True] * 1e3:.1f} ms/trial | {alone[False] * 1e3:.1f} ms/trial | "
            f"{alone[False] / alone[True]:.1f}x |",
            flush=True,
        )


if __name__ == "__main__":
    main()
