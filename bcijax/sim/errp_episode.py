"""ErrP protocols on the grid as pure scans (seed 001, Algorithms 1 and 2), and batches of episodes.

- :func:`online_episode` (Algorithm 2): from a start state, the device acts (``strategy``), the
  synthetic user's decoder labels each action, the posterior over goals is updated (eq. 3) until it
  converges; a ``lax.scan`` of ``max_actions`` steps with a done flag (after convergence nothing
  changes). Result: converged, number of actions, inferred goal, success.
- :func:`offline_run` (Algorithm 1): ``n_actions`` actions, each erroneous with probability
  ``error_rate`` w.r.t. the current target; when the device performs goal-reached on the target a new
  start and target are drawn. It yields the labelled decoder outputs a decoder is trained on.

Tables (Q-values and ``P_i(correct | s, a)``) depend only on the inference parameters: compute them
once with :func:`tables` and share them across a batch.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.special import ndtri

from bcijax.batch import map_chunked
from bcijax.errors import InvalidParameter
from bcijax.policies import errp
from bcijax.users import errp_user

#: Actions per block of the early-exit loop (summaries stop a block after the batch has converged).
BLOCK = 20


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class EpisodeConfig:
    """Static structure of an episode."""

    n: int = 5  # grid size
    max_actions: int = 300
    strategy: str = "greedy"  # errp.STRATEGIES
    labelling: str = "softmax"  # errp.LABELLINGS, the device's model of the user's labels
    log: bool = False  # also return the per-action log

    def __post_init__(self):
        if self.strategy not in errp.STRATEGIES:
            raise InvalidParameter("strategy", self.strategy, f"must be one of {errp.STRATEGIES}")
        if self.labelling not in errp.LABELLINGS:
            raise InvalidParameter("labelling", self.labelling, f"must be one of {errp.LABELLINGS}")
        if not isinstance(self.max_actions, int) or self.max_actions < 1 or self.max_actions % BLOCK:
            raise InvalidParameter("max_actions", self.max_actions, f"must be a positive multiple of {BLOCK}")


class Tables(NamedTuple):
    Q: jax.Array  # (G, S, A) optimal Q-values per goal (-inf: unavailable)
    p_corr: jax.Array  # (G, S, A) the device's P_i(correct | s, a)
    optimal: jax.Array  # (G, S, A) bool, the action is optimal for goal i (the user's true label)


@functools.partial(jax.jit, static_argnums=0)
def tables(config: EpisodeConfig, params: errp.InferenceParams) -> Tables:
    grid = errp.grid_model(config.n)
    Q = errp.q_values(grid, params)
    return Tables(
        Q, errp.p_correct(Q, params.tau, config.labelling), errp.p_correct(Q, params.tau, "optimal") > 0
    )


class EpisodeResult(NamedTuple):
    converged: jax.Array  # () bool
    n_actions: jax.Array  # () int32, actions performed until convergence (max_actions if never)
    inferred: jax.Array  # () int32, the most probable goal at the end
    success: jax.Array  # () bool, converged on the true goal
    p_max: jax.Array  # () final maximum posterior


class EpisodeLog(NamedTuple):
    states: jax.Array  # (T + 1,) int32, state before each action and after the last
    actions: jax.Array  # (T,) int32
    decoder_p: jax.Array  # (T,) p(c | x) of each action
    correct: jax.Array  # (T,) bool, true label of each action
    posterior: jax.Array  # (T + 1, G) goal probabilities, before the first action and after each
    active: jax.Array  # (T,) bool, the action was performed (before convergence)


def _hash32(x: jax.Array) -> jax.Array:
    """A 32-bit integer mixing function (Wellons' "lowbias32": xor-shift-multiply, bias about 0.17)."""
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def block_draws(key: jax.Array, block: jax.Array, dtype) -> jax.Array:
    """(BLOCK, 8) random numbers of actions ``block * BLOCK ...``: per action 6 uniforms for the device,
    a uniform (misjudgement) and a normal (decoder score noise) for the user.

    One threefry draw per block seeds a counter-based hash for the block's 160 numbers: threefry for
    every number cost more than the whole inference step on this CPU (0.16 s of 0.45 s for 10,000
    episodes). The normal is ``Phi^-1`` of a uniform.
    """
    seed = jax.random.bits(jax.random.fold_in(key, block), (), jnp.uint32)
    counter = jnp.arange(BLOCK * 8, dtype=jnp.uint32).reshape(BLOCK, 8)
    bits = _hash32(seed ^ _hash32(counter * jnp.uint32(0x9E3779B9) + jnp.uint32(1)))
    u = ((bits >> 8).astype(dtype) + 0.5) * (1.0 / (1 << 24))  # in (0, 1)
    return u.at[:, 7].set(ndtri(u[:, 7]))


def goal_priority(key: jax.Array, n_goals: int, dtype) -> jax.Array:
    """Per-episode tie-breaks between equally probable goals (``errp.select_action``'s ``priority``)."""
    return jax.random.uniform(jax.random.fold_in(key, 1_000_003), (n_goals,), dtype)


def online_episode(
    config: EpisodeConfig,
    params: errp.InferenceParams,
    user: errp_user.ErrPUserParams,
    tabs: Tables,
    goal: jax.Array,
    start: jax.Array,
    key: jax.Array,
) -> tuple[EpisodeResult, EpisodeLog | None]:
    """Algorithm 2 for one true ``goal`` and ``start`` state (ints)."""
    grid = errp.grid_model(config.n)
    G = config.n * config.n
    nxt = jnp.asarray(grid.next_state)
    log_post0 = jnp.full(G, -jnp.log(G), params.tau.dtype)

    n_act = len(errp.ACTIONS)
    p_corr_sa = tabs.p_corr.reshape(G, -1).T  # (S * A, G): one contiguous row per (state, action)
    optimal_goal = tabs.optimal[goal].reshape(-1)  # (S * A,) the true labels for this episode's goal

    def body(carry, u):
        state, log_post, done, count = carry
        a = errp.select_action(
            config.strategy, params, grid, tabs.Q, tabs.p_corr, log_post, state, u[:6], priority
        )
        correct = optimal_goal[state * n_act + a]
        decoder_p, _ = errp_user.decode(user, mu, correct, u[6], u[7])
        new_post = errp.log_update(params, log_post, p_corr_sa[state * n_act + a], decoder_p)
        active = ~done
        log_post = jnp.where(active, new_post, log_post)
        new_state = jnp.where(active, nxt[state, a], state)
        count = count + active.astype(jnp.int32)
        done = done | errp.converged(params, log_post)
        out = (new_state, jnp.exp(log_post), a, decoder_p, correct, active) if config.log else None
        return (new_state, log_post, done, count), out

    mu = errp_user.separations(user)
    priority = goal_priority(key, G, log_post0.dtype)

    init = (jnp.asarray(start, jnp.int32), log_post0, jnp.asarray(False), jnp.asarray(0, jnp.int32))
    if config.log:  # the same draws as the blocks below
        n_blocks = config.max_actions // BLOCK
        every = jax.vmap(lambda i: block_draws(key, i, log_post0.dtype))(jnp.arange(n_blocks))
        (_, log_post, done, count), out = jax.lax.scan(body, init, every.reshape(config.max_actions, 8))
    else:  # blocks of BLOCK actions until converged: a batch stops when its last episode converges

        def run_block(c):
            i, carry = c
            return i + 1, jax.lax.scan(body, carry, block_draws(key, i, log_post0.dtype))[0]

        def more(c):
            i, carry = c
            return (i < config.max_actions // BLOCK) & ~carry[2]

        _, (_, log_post, done, count) = jax.lax.while_loop(more, run_block, (0, init))
    inferred = jnp.argmax(log_post).astype(jnp.int32)
    result = EpisodeResult(done, count, inferred, done & (inferred == goal), jnp.exp(jnp.max(log_post)))
    if not config.log:
        return result, None
    states, post, actions, decoder_p, correct, active = out
    log = EpisodeLog(
        states=jnp.concatenate([jnp.asarray(start, jnp.int32)[None], states]),
        actions=actions,
        decoder_p=decoder_p,
        correct=correct,
        posterior=jnp.concatenate([jnp.exp(log_post0)[None], post]),
        active=active,
    )
    return result, log


class OfflineLog(NamedTuple):
    states: jax.Array  # (T,) int32, state before each action
    actions: jax.Array  # (T,) int32
    targets: jax.Array  # (T,) int32, the target of each action
    correct: jax.Array  # (T,) bool, true label
    decoder_p: jax.Array  # (T,) p(c | x)


def offline_run(
    config: EpisodeConfig,
    user: errp_user.ErrPUserParams,
    tabs: Tables,
    error_rate: jax.Array,
    key: jax.Array,
    n_actions: int = 100,
) -> OfflineLog:
    """Algorithm 1: ``n_actions`` actions, each erroneous w.r.t. the target with probability
    ``error_rate`` (where every available action is optimal, e.g. next to a wall, it is correct)."""
    grid = errp.grid_model(config.n)
    G = config.n * config.n
    nxt = jnp.asarray(grid.next_state)
    available = jnp.asarray(grid.available)

    def draw_pair(k):
        k1, k2 = jax.random.split(k)
        start = jax.random.randint(k1, (), 0, G)
        target = (start + jax.random.randint(k2, (), 1, G)) % G  # any other cell
        return start, target

    def body(carry, k):
        state, target = carry
        k_err, k_pick, k_user, k_new = jax.random.split(k, 4)
        optimal = tabs.optimal[target, state] & available[state]
        wrong = ~tabs.optimal[target, state] & available[state]
        want = jnp.where(jax.random.uniform(k_err) < error_rate, wrong, optimal)
        want = jnp.where(jnp.any(want), want, optimal)
        a = jnp.argmax(jnp.where(want, jax.random.uniform(k_pick, (len(errp.ACTIONS),)), -1.0)).astype(
            jnp.int32
        )
        correct = tabs.optimal[target, state, a]
        decoder_p, _ = errp_user.decoder_output(user, correct, k_user)
        reached = (a == errp.Action.GOAL) & (state == target)
        new_start, new_target = draw_pair(k_new)
        next_state = jnp.where(reached, new_start, nxt[state, a])
        next_target = jnp.where(reached, new_target, target)
        return (next_state, next_target), OfflineLog(state, a, target, correct, decoder_p)

    k0, k_run = jax.random.split(key)
    _, log = jax.lax.scan(body, draw_pair(k0), jax.random.split(k_run, n_actions))
    return log


@functools.lru_cache(maxsize=32)
def _summary_fn(config: EpisodeConfig):
    def run(params, user, tabs, goal, start, key):
        return online_episode(config, params, user, tabs, goal, start, key)[0]

    return run


@functools.lru_cache(maxsize=32)
def episode_fn(config: EpisodeConfig):
    """``jit(online_episode)`` for one config, cached."""
    return jax.jit(functools.partial(online_episode, config))


def run_online(
    config: EpisodeConfig,
    params: errp.InferenceParams,
    user: errp_user.ErrPUserParams,
    goals: jax.Array,
    starts: jax.Array,
    keys: jax.Array,
    chunk_size: int = 10_000,
    sub_batch: int = 250,
) -> EpisodeResult:
    """Summaries of one episode per (goal, start, key), as NumPy arrays.

    One jitted call per chunk of ``chunk_size`` episodes (:func:`bcijax.batch.map_chunked`), inside it
    ``lax.map`` over sub-batches of ``sub_batch``: each sub-batch's early-exit loop stops when its own
    slowest episode converges (250 per sub-batch ran 10,000 episodes in 0.24 s against 0.34 s as one
    vmapped batch, ``docs/errp.md``).
    """
    if config.log:
        raise InvalidParameter(
            "config.log", True, "run_online returns summaries only: use episode_fn for a log"
        )
    tabs = tables(config, params)
    return map_chunked(
        _summary_fn(config),
        goals,
        starts,
        keys,
        shared=(params, user, tabs),
        chunk_size=chunk_size,
        sub_batch=sub_batch,
    )
