"""Algorithm 2 of seed 001 (online run) on the grid, one episode as a ``lax.scan``.

From a start state the device acts (``strategy``), the synthetic user's decoder labels each action,
and the posterior over goals is updated (eq. 3) until it converges or ``max_actions`` actions were
taken. After convergence nothing changes. One action is :func:`act`: select, label, decode, update.

Bad input: outside ``jit``, a goal or start that is not a cell refuses with
:class:`~bcijax.errors.InvalidParameter` (:func:`check_cells`); inside ``jit`` the episode takes no
action and its result has ``invalid`` set. A decoder output that is not a probability leaves the
posterior unchanged and is counted (``invalid_decoder_outputs``).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.policies import errp
from bcijax.sim.errp.random import BLOCK, EpisodeInputs, action_draws, draw_inputs
from bcijax.users import errp_user


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class EpisodeConfig:
    """Static structure of an episode."""

    n: int = 5  # grid size
    max_actions: int = 300
    strategy: str = "greedy"  # errp.STRATEGIES
    labelling: str = "max_normalised"  # errp.LABELLINGS, the device's model of the user's labels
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
        """Random-number blocks of :data:`~bcijax.sim.errp.random.BLOCK` actions per episode."""
        return -(-self.max_actions // BLOCK)

    @property
    def n_goals(self) -> int:
        return self.n * self.n


def check_cells(n_goals: int, **cells) -> None:
    """Refuse, with :class:`~bcijax.errors.InvalidParameter` naming the value and the rule, any concrete
    ``cells`` (name=int or integer array) that is not an integer in ``[0, n_goals)``; traced values
    pass (they are flagged inside the episode instead)."""
    for name, value in cells.items():
        if isinstance(value, jax.core.Tracer):
            continue
        arr = np.asarray(value)
        rule = f"must be an integer in [0, {n_goals})"
        if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.integer):
            bad = arr.ravel()[0].item() if arr.size else arr.tolist()
            raise InvalidParameter(name, bad, rule)
        out = (arr < 0) | (arr >= n_goals)
        if np.any(out):
            index = tuple(int(i) for i in np.argwhere(out)[0])
            where = f" (at index {index})" if arr.ndim else ""
            raise InvalidParameter(name, arr[index].item(), rule + where)


def cells_valid(n_goals: int, goal: jax.Array, start: jax.Array) -> jax.Array:
    """bool (...): ``goal`` and ``start`` are cells, ``0 <= . < n_goals`` (the in-graph flag)."""
    return (goal >= 0) & (goal < n_goals) & (start >= 0) & (start < n_goals)


class Tables(NamedTuple):
    Q: jax.Array  # (G, S, A) optimal Q-values per goal (-inf: unavailable)
    p_corr: jax.Array  # (G, S, A) the device's P_i(correct | s, a)
    optimal: jax.Array  # (G, S, A) bool, the action is optimal for goal i (the user's true label)


@functools.partial(jax.jit, static_argnums=0)
def tables(config: EpisodeConfig, params: errp.InferenceParams) -> Tables:
    """The episode's lookup tables: Q-values (value iteration), ``P_i(correct | s, a)`` of
    ``config.labelling`` and the optimal-action labels."""
    grid = errp.grid_model(config.n)
    Q = errp.q_values(grid, params)
    return Tables(
        Q, errp.p_correct(Q, params.tau, config.labelling), errp.p_correct(Q, params.tau, "optimal") > 0
    )


class EpisodeResult(NamedTuple):
    converged: jax.Array  # () bool
    n_actions: jax.Array  # () int32, actions performed until convergence (max_actions if never)
    inferred: jax.Array  # () int32, the most probable goal at the end (-1 for an invalid episode)
    success: jax.Array  # () bool, converged on the true goal
    p_max: jax.Array  # () final maximum posterior
    invalid_decoder_outputs: jax.Array  # () int32, decoder outputs that were not probabilities (ignored)
    invalid: jax.Array  # () bool, goal or start not a cell: no action was taken


class EpisodeLog(NamedTuple):
    states: jax.Array  # (T + 1,) int32, state before each action and after the last
    actions: jax.Array  # (T,) int32
    decoder_p: jax.Array  # (T,) p(c | x) of each action
    correct: jax.Array  # (T,) bool, true label of each action
    posterior: jax.Array  # (T + 1, G) goal probabilities, before the first action and after each
    active: jax.Array  # (T,) bool, the action was performed (before convergence)
    decoder_invalid: jax.Array  # (T,) bool, the decoder output was not a probability (no update)


def episode_inputs(config: EpisodeConfig, key: jax.Array, dtype) -> EpisodeInputs:
    """What the episode with PRNG ``key`` draws before its first action."""
    return draw_inputs(config.n_blocks, config.n_goals, key, dtype)


class Step(NamedTuple):
    """One action of Algorithm 2 and what follows from it (trailing batch axes ``...``)."""

    action: jax.Array  # (...) int32
    decoder_p: jax.Array  # (...) p(c | x)
    correct: jax.Array  # (...) bool, the true label
    state: jax.Array  # (...) int32, the state after the action
    log_post: jax.Array  # (G, ...) the posterior after the update (unchanged if decoder_invalid)
    converged: jax.Array  # (...) bool, the criterion holds on that posterior
    decoder_invalid: jax.Array  # (...) bool, decoder_p was not a probability


def observe(
    config: EpisodeConfig,
    params: errp.InferenceParams,
    tabs: Tables,
    state: jax.Array,
    action: jax.Array,
    log_post: jax.Array,
    decoder_p: jax.Array,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """The device's side of one action: ``(next state, posterior, converged, decoder_invalid)``.

    Eq. 3 with the decoder output ``decoder_p`` (...) for ``action`` (...) taken at ``state`` (...),
    on the posterior ``log_post`` (G, ...); an invalid ``decoder_p`` leaves it unchanged.
    """
    grid = errp.grid_model(config.n)
    sa = state * len(errp.ACTIONS) + action
    log_post = errp.log_update(params, log_post, tabs.p_corr.reshape(config.n_goals, -1)[:, sa], decoder_p)
    new_state = jnp.asarray(grid.next_state).reshape(-1)[sa]
    invalid = ~errp.valid_decoder_output(decoder_p)
    return new_state, log_post, errp.converged(params, log_post), invalid


def _select(config, params, tabs, state, log_post, inputs, u):
    grid = errp.grid_model(config.n)
    return errp.select_action(
        config.strategy, params, grid, tabs.Q, tabs.p_corr, log_post, state, u[:6], inputs.priority
    )


def select(
    config: EpisodeConfig,
    params: errp.InferenceParams,
    tabs: Tables,
    state: jax.Array,
    log_post: jax.Array,
    inputs: EpisodeInputs,
    t: jax.Array,
) -> jax.Array:
    """The device's choice of action ``t`` (int32) at ``state`` on the posterior ``log_post``: the
    selection :func:`act` makes, with the same draws. The robot loop calls this, executes the action,
    waits for the decoder's output and then :func:`observe`."""
    u, _ = action_draws(inputs.seeds, t, log_post.dtype)
    return _select(config, params, tabs, state, log_post, inputs, u)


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
    one episode, or a batch laid out batch-last (the pools' lanes).
    """
    G, n_act = config.n_goals, len(errp.ACTIONS)
    u, noise = action_draws(inputs.seeds, t, log_post.dtype)
    a = _select(config, params, tabs, state, log_post, inputs, u)
    correct = tabs.optimal.reshape(-1)[goal * (G * n_act) + state * n_act + a]
    decoder_p, _ = errp_user.decode(user, errp_user.separations(user), correct, u[6], noise)
    new_state, log_post, done, invalid = observe(config, params, tabs, state, a, log_post, decoder_p)
    return Step(a, decoder_p, correct, new_state, log_post, done, invalid)


def uniform_posterior(config: EpisodeConfig, dtype, batch: tuple[int, ...] = ()) -> jax.Array:
    """(G, *batch) the log of the uniform prior over goals."""
    return jnp.full((config.n_goals, *batch), -jnp.log(config.n_goals), dtype)


def result(params: errp.InferenceParams, goal, log_post, count, invalid_outputs, valid) -> EpisodeResult:
    """The :class:`EpisodeResult` of a finished episode (trailing batch axes)."""
    inferred = jnp.where(valid, errp.first_argmax(log_post), -1)
    done = errp.converged(params, log_post) & valid  # the posterior stops changing once it holds
    p_max = jnp.exp(jnp.max(log_post, axis=0))
    return EpisodeResult(done, count, inferred, done & (inferred == goal), p_max, invalid_outputs, ~valid)


def online_episode(
    config: EpisodeConfig,
    params: errp.InferenceParams,
    user: errp_user.ErrPUserParams,
    tabs: Tables,
    goal: jax.Array,
    start: jax.Array,
    key: jax.Array,
) -> tuple[EpisodeResult, EpisodeLog | None]:
    """Algorithm 2 for one true ``goal`` and ``start`` state (int cells): a ``lax.scan`` of
    ``max_actions`` actions with a done flag (after convergence nothing changes). Batches:
    :func:`bcijax.sim.errp.batch.run_online`; jitted and validated: :func:`episode_fn`."""
    check_cells(config.n_goals, goal=goal, start=start)
    goal, start = jnp.asarray(goal, jnp.int32), jnp.asarray(start, jnp.int32)
    valid = cells_valid(config.n_goals, goal, start)
    start = jnp.where(valid, start, 0)
    log_post0 = uniform_posterior(config, params.tau.dtype)
    inputs = episode_inputs(config, key, log_post0.dtype)

    def body(carry, t):
        state, log_post, done, count, bad = carry
        step = act(config, params, user, tabs, goal, state, log_post, inputs, t)
        active = ~done
        log_post = jnp.where(active, step.log_post, log_post)
        new_state = jnp.where(active, step.state, state)
        count = count + active.astype(jnp.int32)
        bad = bad + (active & step.decoder_invalid).astype(jnp.int32)
        done = done | step.converged
        out = (new_state, jnp.exp(log_post), step.action, step.decoder_p, step.correct, active)
        out = (*out, step.decoder_invalid)
        return (new_state, log_post, done, count, bad), out if config.log else None

    zero = jnp.asarray(0, jnp.int32)
    init = (start, log_post0, ~valid, zero, zero)
    (_, log_post, _, count, bad), out = jax.lax.scan(body, init, jnp.arange(config.max_actions))
    res = result(params, goal, log_post, count, bad, valid)
    if not config.log:
        return res, None
    states, post, actions, decoder_p, correct, active, decoder_invalid = out
    log = EpisodeLog(
        states=jnp.concatenate([start[None], states]),
        actions=actions,
        decoder_p=decoder_p,
        correct=correct,
        posterior=jnp.concatenate([jnp.exp(log_post0)[None], post]),
        active=active,
        decoder_invalid=decoder_invalid,
    )
    return res, log


@functools.lru_cache(maxsize=32)
def episode_fn(config: EpisodeConfig):
    """``jit(online_episode)`` for one config (cached), with ``goal`` and ``start`` checked
    (:func:`check_cells`) before the call when they are concrete."""
    jitted = jax.jit(functools.partial(online_episode, config))

    def run(params, user, tabs, goal, start, key):
        check_cells(config.n_goals, goal=goal, start=start)
        return jitted(params, user, tabs, goal, start, key)

    return run
