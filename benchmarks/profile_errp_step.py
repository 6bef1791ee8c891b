"""Cost of one ErrP episode action per lane, by part: ``docs/errp.md``'s step breakdown.

    .venv/bin/python benchmarks/profile_errp_step.py [--lanes 512] [--steps 400]

Each part runs in a ``lax.scan`` of ``--steps`` actions over ``--lanes`` vmapped lanes (the layout of
``run_online``'s pool), with the mean user and default inference parameters; the best of 5 runs is
reported in ns per lane and action. Every variant feeds its result into the next action, so XLA cannot
hoist or drop it. ``argmax`` rows swap ``errp.first_argmax`` for ``jnp.argmax`` (same results).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.policies import errp
from bcijax.sim import errp_episode as ee
from bcijax.users import errp_user


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--lanes", type=int, default=512)
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args()
    B, T = args.lanes, args.steps
    params, user = errp.inference_params(), errp_user.errp_user_params()
    config = ee.EpisodeConfig(n=5, max_actions=300)
    grid = errp.grid_model(5)
    tabs = ee.tables(config, params)
    keys = jax.random.split(jax.random.PRNGKey(0), B)
    inputs = jax.vmap(lambda k: ee.episode_inputs(config, k, jnp.float32))(keys)
    goals = jnp.arange(B, dtype=jnp.int32) % 25
    nxt = jnp.asarray(grid.next_state).reshape(-1)

    def draws(lp, st, g, t, inp):
        u = ee.action_draws(inp.seeds, t, jnp.float32)
        return lp + u[7], st

    def select(lp, st, g, t, inp):
        u = ee.action_draws(inp.seeds, t, jnp.float32)
        a = errp.select_action("greedy", params, grid, tabs.Q, tabs.p_corr, lp, st, u[:6], inp.priority)
        return lp + u[0], nxt[st * 5 + a]

    def update(lp, st, g, t, inp):
        u = ee.action_draws(inp.seeds, t, jnp.float32)
        sa = st * 5 + (st + t) % 5  # an action without the selection
        return errp.log_update(params, lp, tabs.p_corr_rows[sa], u[0]), nxt[sa]

    def full(lp, st, g, t, inp):
        s = ee.act(config, params, user, tabs, g, st, lp, inp, t)
        return jnp.where(s.converged, lp, s.log_post), s.state

    def per_lane_step(part):
        @jax.jit
        def run(lp, st):
            def body(c, t):
                return jax.vmap(part, in_axes=(0, 0, 0, None, 0))(*c, goals, t % 300, inputs), None

            return jax.lax.scan(body, (lp, st), jnp.arange(T))[0]

        lp0, st0 = jnp.full((B, 25), -np.log(25.0), jnp.float32), jnp.full(B, 12, jnp.int32)
        jax.block_until_ready(run(lp0, st0))
        best = np.inf
        for _ in range(5):
            start = time.perf_counter()
            jax.block_until_ready(run(lp0, st0))
            best = min(best, time.perf_counter() - start)
        return best / (T * B) * 1e9

    rows = [("random numbers", draws), ("random numbers, greedy selection", select)]
    rows.append(("random numbers, eq. 3 update", update))
    rows.append(("whole action (`act`)", full))
    print(f"ns per lane and action, {B} lanes, {T} actions (jax {jax.__version__}, CPU)")
    print("| part | first_argmax | jnp.argmax |")
    print("|---|---|---|")
    for name, part in rows:
        ours = per_lane_step(part)
        original = errp.first_argmax
        errp.first_argmax = lambda x: jnp.argmax(x, axis=-1).astype(jnp.int32)
        try:
            plain = per_lane_step(part)
        finally:
            errp.first_argmax = original
        print(f"| {name} | {ours:.0f} | {plain:.0f} |")


if __name__ == "__main__":
    main()
