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

from bcijax.batch import map_pooled
from bcijax.errors import InvalidParameter
from bcijax.policies import errp
from bcijax.users import errp_user

#: Actions per random-number block: one threefry draw seeds a counter-based hash for a block's numbers.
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
        if (
            isinstance(self.max_actions, bool)
            or not isinstance(self.max_actions, int)
            or self.max_actions < 1
        ):
            raise InvalidParameter("max_actions", self.max_actions, "must be a positive integer")

    @property
    def n_blocks(self) -> int:
        return -(-self.max_actions // BLOCK)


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


def block_seeds(key: jax.Array, n_blocks: int) -> jax.Array:
    """(n_blocks,) uint32: one threefry draw per block of :data:`BLOCK` actions of an episode."""
    return jax.vmap(lambda i: jax.random.bits(jax.random.fold_in(key, i), (), jnp.uint32))(
        jnp.arange(n_blocks)
    )


def action_draws(seeds: jax.Array, t: jax.Array, dtype) -> tuple[jax.Array, jax.Array]:
    """The random numbers of action ``t`` (...) of episodes with block seeds ``seeds`` (n_blocks, ...):
    (7, ...) uniforms (6 for the device, then the user's misjudgement draw) and (...) normals (the
    decoder score noise); trailing axes are batch axes.

    The block's seed goes through a counter-based hash of the action's place in the block: threefry for
    every number cost more than the whole inference step on this CPU (0.16 s of 0.45 s for 10,000
    episodes). The normal is ``Phi^-1`` of an eighth uniform, returned apart: written into the same
    array, XLA evaluated ``Phi^-1`` for all eight entries.
    """
    t = jnp.asarray(t)
    block = jnp.minimum(t // BLOCK, seeds.shape[0] - 1)  # a pool steps finished lanes once more
    seed = jnp.take_along_axis(seeds, block[None], axis=0)[0]
    place = jnp.arange(8, dtype=jnp.uint32).reshape((8,) + (1,) * t.ndim)
    counter = (t % BLOCK).astype(jnp.uint32) * jnp.uint32(8) + place
    bits = _hash32(seed ^ _hash32(counter * jnp.uint32(0x9E3779B9) + jnp.uint32(1)))
    u = ((bits >> 8).astype(dtype) + 0.5) * (1.0 / (1 << 24))  # in (0, 1)
    return u[:7], ndtri(u[7])


def goal_priority(key: jax.Array, n_goals: int, dtype) -> jax.Array:
    """Per-episode tie-breaks between equally probable goals (``errp.select_action``'s ``priority``)."""
    return jax.random.uniform(jax.random.fold_in(key, 1_000_003), (n_goals,), dtype)


class EpisodeInputs(NamedTuple):
    """What one online episode draws from its key, before its first action (trailing batch axes)."""

    seeds: jax.Array  # (n_blocks, ...) uint32, :func:`block_seeds`
    priority: jax.Array  # (G, ...) :func:`goal_priority`


def episode_inputs(config: EpisodeConfig, key: jax.Array, dtype) -> EpisodeInputs:
    return EpisodeInputs(block_seeds(key, config.n_blocks), goal_priority(key, config.n * config.n, dtype))


class Step(NamedTuple):
    """One action of Algorithm 2 and what follows from it (trailing batch axes ``...``)."""

    action: jax.Array  # (...) int32
    decoder_p: jax.Array  # (...) p(c | x)
    correct: jax.Array  # (...) bool, the true label
    state: jax.Array  # (...) int32, the state after the action
    log_post: jax.Array  # (G, ...) the posterior after the update
    converged: jax.Array  # (...) bool, the criterion holds on that posterior


def act(
    config: EpisodeConfig,
    params: errp.InferenceParams,
    user: errp_user.ErrPUserParams,
    tabs: Tables,
    goal: jax.Array,
    state: jax.Array,
    log_post: jax.Array,
    inputs: EpisodeInputs,
    t: jax.Array,
) -> Step:
    """Action ``t`` of an episode towards the true ``goal``: select, label, decode, update (eq. 3).

    ``goal``, ``state`` and ``t`` are (...), ``log_post`` (G, ...), ``inputs`` with trailing ``...``:
    one episode, or a batch laid out batch-last (:func:`run_online`'s lanes).
    """
    grid = errp.grid_model(config.n)
    G, n_act = config.n * config.n, len(errp.ACTIONS)
    u, noise = action_draws(inputs.seeds, t, log_post.dtype)
    a = errp.select_action(
        config.strategy, params, grid, tabs.Q, tabs.p_corr, log_post, state, u[:6], inputs.priority
    )
    sa = state * n_act + a
    correct = tabs.optimal.reshape(-1)[goal * (G * n_act) + sa]
    decoder_p, _ = errp_user.decode(user, errp_user.separations(user), correct, u[6], noise)
    log_post = errp.log_update(params, log_post, tabs.p_corr.reshape(G, -1)[:, sa], decoder_p)
    new_state = jnp.asarray(grid.next_state).reshape(-1)[sa]
    return Step(a, decoder_p, correct, new_state, log_post, errp.converged(params, log_post))


def _uniform_posterior(config: EpisodeConfig, dtype, batch: tuple[int, ...] = ()) -> jax.Array:
    G = config.n * config.n
    return jnp.full((G, *batch), -jnp.log(G), dtype)


def _result(params: errp.InferenceParams, goal, log_post, count) -> EpisodeResult:
    inferred = errp.first_argmax(log_post)
    done = errp.converged(params, log_post)  # the posterior stops changing once it holds
    p_max = jnp.exp(jnp.max(log_post, axis=0))
    return EpisodeResult(done, count, inferred, done & (inferred == goal), p_max)


def online_episode(
    config: EpisodeConfig,
    params: errp.InferenceParams,
    user: errp_user.ErrPUserParams,
    tabs: Tables,
    goal: jax.Array,
    start: jax.Array,
    key: jax.Array,
) -> tuple[EpisodeResult, EpisodeLog | None]:
    """Algorithm 2 for one true ``goal`` and ``start`` state (ints): a ``lax.scan`` of ``max_actions``
    actions with a done flag (after convergence nothing changes). Batches: :func:`run_online`."""
    log_post0 = _uniform_posterior(config, params.tau.dtype)
    inputs = episode_inputs(config, key, log_post0.dtype)

    def body(carry, t):
        state, log_post, done, count = carry
        step = act(config, params, user, tabs, goal, state, log_post, inputs, t)
        active = ~done
        log_post = jnp.where(active, step.log_post, log_post)
        new_state = jnp.where(active, step.state, state)
        count = count + active.astype(jnp.int32)
        done = done | step.converged
        out = (new_state, jnp.exp(log_post), step.action, step.decoder_p, step.correct, active)
        return (new_state, log_post, done, count), out if config.log else None

    init = (jnp.asarray(start, jnp.int32), log_post0, jnp.asarray(False), jnp.asarray(0, jnp.int32))
    (_, log_post, _, count), out = jax.lax.scan(body, init, jnp.arange(config.max_actions))
    result = _result(params, goal, log_post, count)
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


class LaneState(NamedTuple):
    """The carry of the episodes in a pool (:func:`run_online`), lanes last."""

    state: jax.Array  # (lanes,) int32, the current grid state
    log_post: jax.Array  # (G, lanes) log posterior over goals
    count: jax.Array  # (lanes,) int32, actions performed


@functools.lru_cache(maxsize=32)
def _pool_fns(config: EpisodeConfig):
    """The episode as :func:`bcijax.batch.map_pooled`'s init, step and finish on lanes laid out last
    (cached: one compilation)."""

    def init(params, user, tabs, goal, start, inputs):
        lanes = jnp.shape(goal)
        log_post = _uniform_posterior(config, params.tau.dtype, lanes)
        return LaneState(start.astype(jnp.int32), log_post, jnp.zeros(lanes, jnp.int32))

    def step(params, user, tabs, goal, start, inputs, lane):
        s = act(config, params, user, tabs, goal, lane.state, lane.log_post, inputs, lane.count)
        return LaneState(s.state, s.log_post, lane.count + 1), s.converged

    def finish(params, user, tabs, goal, start, inputs, lane):
        return _result(params, goal, lane.log_post, lane.count)

    return init, step, finish


@functools.lru_cache(maxsize=32)
def episode_fn(config: EpisodeConfig):
    """``jit(online_episode)`` for one config, cached."""
    return jax.jit(functools.partial(online_episode, config))


@functools.partial(jax.jit, static_argnums=(0, 2))
def _inputs(config: EpisodeConfig, keys: jax.Array, dtype) -> EpisodeInputs:
    return jax.vmap(lambda k: episode_inputs(config, k, dtype))(keys)


def run_online(
    config: EpisodeConfig,
    params: errp.InferenceParams,
    user: errp_user.ErrPUserParams,
    goals: jax.Array,
    starts: jax.Array,
    keys: jax.Array,
    chunk_size: int = 10_000,
    lanes: int = 256,
    refill_every: int = 4,
    devices: int | None = None,
) -> EpisodeResult:
    """Summaries of one episode per (goal, start, key), as NumPy arrays: ``vmap(online_episode)`` up to
    float rounding, computed on pools of episodes (:func:`bcijax.batch.map_pooled`).

    Each device (``devices``, default all; :func:`bcijax.batch.use_cpu_cores`) runs a pool of
    ``lanes`` episodes laid out batch-last; every ``refill_every`` actions, lanes whose episode has
    converged write their result and take the next episode. One jitted call per chunk of
    ``chunk_size`` episodes. The defaults ran 10,000 episodes fastest on this 2-core CPU
    (``docs/errp.md``).
    """
    if config.log:
        raise InvalidParameter(
            "config.log", True, "run_online returns summaries only: use episode_fn for a log"
        )
    G = config.n * config.n
    goals, starts = jnp.asarray(goals), jnp.asarray(starts)
    for name, value in (("goals", goals), ("starts", starts)):
        if value.ndim != 1 or not jnp.issubdtype(value.dtype, jnp.integer):
            raise InvalidParameter(name, value.shape, "must be a 1-D integer array of grid cells")
        if value.size and (int(jnp.min(value)) < 0 or int(jnp.max(value)) >= G):
            raise InvalidParameter(name, value, f"cells must lie in [0, {G})")
    tabs = tables(config, params)
    inputs = _inputs(config, keys, params.tau.dtype)
    return map_pooled(
        *_pool_fns(config),
        goals,
        starts,
        inputs,
        shared=(params, user, tabs),
        max_steps=config.max_actions,
        lanes=lanes,
        refill_every=refill_every,
        chunk_size=chunk_size,
        devices=devices,
        lanes_last=True,
    )
