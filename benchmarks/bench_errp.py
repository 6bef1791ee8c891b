"""ErrP online episodes: 10,000 episodes (5x5 grid, up to 300 actions) as one batched call vs a NumPy loop.

    .venv/bin/python benchmarks/bench_errp.py [--episodes 10000] [--numpy-episodes 200]

The same protocol (Algorithm 2, greedy strategy, the seed's mean online user 76.9% / 56.5%, default
inference parameters, random goals from the centre) runs as one jitted, vmapped call (bcijax) and as a
plain NumPy loop over episodes (``bcijax.policies.errp_reference.online_episode``), in the same run.
The NumPy loop runs ``--numpy-episodes`` episodes and its time is scaled per episode; both report
actions per episode, so the work compared is the same. Compilation is reported separately.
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
    args = parser.parse_args()
    n = args.episodes
    params, user = errp.inference_params(), errp_user.errp_user_params()
    rng = np.random.default_rng(0)
    goals = jnp.asarray((12 + rng.integers(1, 25, n)) % 25, jnp.int32)
    starts = jnp.full(n, 12, jnp.int32)
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    config = ee.EpisodeConfig(n=5, max_actions=300)

    start = time.perf_counter()
    ee.run_online(config, params, user, goals, starts, keys, chunk_size=n)
    first = time.perf_counter() - start
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        result = ee.run_online(config, params, user, goals, starts, keys, chunk_size=n)
        best = min(best, time.perf_counter() - start)

    Q = np.asarray(errp.q_values(errp.grid_model(5), params))
    pc = errp_reference.p_correct(Q, float(params.tau))
    m = args.numpy_episodes
    start = time.perf_counter()
    ref = [
        errp_reference.online_episode(rng, Q, pc, int(g), 12, 5, 0.769, 0.565) for g in np.asarray(goals[:m])
    ]
    numpy_per_episode = (time.perf_counter() - start) / m

    ours_actions = float(np.mean(result.n_actions))
    ref_actions = float(np.mean([k for _, k, _ in ref]))
    print(f"{n} episodes, 5x5 grid, up to 300 actions (jax {jax.__version__}, CPU)")
    print("| | wall time | per episode | actions per episode | ratio |")
    print("|---|---|---|---|---|")
    print(
        f"| bcijax, one batched call (compile + first call {first:.1f} s) | {best:.3f} s | "
        f"{best / n * 1e6:.0f} us | {ours_actions:.1f} | 1 |"
    )
    print(
        f"| NumPy loop over episodes ({m} run, scaled to {n}) | {numpy_per_episode * n:.1f} s | "
        f"{numpy_per_episode * 1e6:.0f} us | {ref_actions:.1f} | {numpy_per_episode * n / best:.0f}x slower |"
    )


if __name__ == "__main__":
    main()
