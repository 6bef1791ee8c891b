"""ErrP online episodes: 10,000 episodes (5x5 grid, up to 300 actions) as one batched call vs a NumPy loop.

    .venv/bin/python benchmarks/bench_errp.py [--episodes 10000] [--numpy-episodes 200] [--lanes 512 ...]

The same protocol (Algorithm 2, greedy strategy, the seed's mean online user 76.9% / 56.5%, default
inference parameters, random goals from the centre) runs as one jitted call per lane count (bcijax's
pool of vmapped lanes, ``run_online``) and as a plain NumPy loop over episodes
(``bcijax.policies.errp_reference.online_episode``), in the same run. Each is timed ``--repeats``
times, interleaved, and the best time is kept (this VM's speed drifts). The NumPy loop runs
``--numpy-episodes`` episodes per repeat and its time is scaled per episode; both report actions per
episode, so the work compared is the same. Compilation is reported separately.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.policies import errp, errp_reference
from bcijax.sim import errp_episode as ee
from bcijax.users import errp_user


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=10_000)
    parser.add_argument("--numpy-episodes", type=int, default=200)
    parser.add_argument("--lanes", type=int, nargs="+", default=[512], help="pool sizes to time")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    n, m = args.episodes, args.numpy_episodes
    params, user = errp.inference_params(), errp_user.errp_user_params()
    rng = np.random.default_rng(0)
    goals = jnp.asarray((12 + rng.integers(1, 25, n)) % 25, jnp.int32)
    starts = jnp.full(n, 12, jnp.int32)
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    config = ee.EpisodeConfig(n=5, max_actions=300)
    Q = np.asarray(errp.q_values(errp.grid_model(5), params))
    pc = errp_reference.p_correct(Q, float(params.tau))

    def ours(lanes):
        return ee.run_online(config, params, user, goals, starts, keys, chunk_size=n, lanes=lanes)

    def numpy_loop():
        return [
            errp_reference.online_episode(rng, Q, pc, int(g), 12, 5, 0.769, 0.565)
            for g in np.asarray(goals[:m])
        ]

    first, results = {}, {}
    for lanes in args.lanes:
        start = time.perf_counter()
        results[lanes] = ours(lanes)
        first[lanes] = time.perf_counter() - start
    best = dict.fromkeys(args.lanes, np.inf)
    numpy_best, ref_actions = np.inf, []
    for _ in range(args.repeats):
        for lanes in args.lanes:
            start = time.perf_counter()
            ours(lanes)
            best[lanes] = min(best[lanes], time.perf_counter() - start)
        start = time.perf_counter()
        ref = numpy_loop()
        numpy_best = min(numpy_best, time.perf_counter() - start)
        ref_actions += [k for _, k, _ in ref]
    numpy_total = numpy_best / m * n

    print(f"{n} episodes, 5x5 grid, up to 300 actions (jax {jax.__version__}, CPU, best of {args.repeats})")
    print("| | wall time | per episode | actions per episode | NumPy loop / this |")
    print("|---|---|---|---|---|")
    for lanes in args.lanes:
        t = best[lanes]
        print(
            f"| bcijax, one call, {lanes} lanes (compile + first call {first[lanes]:.1f} s) | {t:.3f} s | "
            f"{t / n * 1e6:.1f} us | {np.mean(results[lanes].n_actions):.1f} | {numpy_total / t:.0f}x |"
        )
    print(
        f"| NumPy loop over episodes ({m} per repeat, scaled to {n}) | {numpy_total:.1f} s | "
        f"{numpy_best / m * 1e6:.0f} us | {np.mean(ref_actions):.1f} | 1x |"
    )


if __name__ == "__main__":
    main()
