"""The seed's online protocol (seed 001, section 4 and Table 2) as one sweep trial: ``errp-table2``.

Each subject of the seed tried two fixed targets and two self-chosen ones, one online run (Algorithm
2) each. A trial is one such run, its target drawn from the trial's key with the seed's proportions:

- condition 0 (probability 1/4): the fixed target ``FIXED_TARGETS[0]`` = (4;5) from (4;2);
- condition 1 (1/4): the fixed target ``FIXED_TARGETS[1]`` = (2;2) from (4;2);
- condition 2 (1/2): a self-chosen target, uniform over the cells other than the centre (3;3), from
  the centre (:data:`bcijax.papers.jaquier.CENTRE`).

Cells are the seed's 1-based (row; column); the grid is ``config.n`` (at least 5). The run is the same
sequence of actions as :func:`bcijax.sim.errp.online_episode` with the same key (each action is
:func:`bcijax.sim.errp.act`), but it stops at convergence (a ``while_loop``: a batch costs its longest
run, not ``max_actions``), and it counts, over the actions performed, what the seed's online accuracies
are measured on. The true label of an action is whether it is optimal for the run's target (the label
the experimenter knows, whatever the user perceived); the decoder classifies it "correct" when its
output ``p(c | x) >= 0.5`` (eq. 1's ``y >= 0``). Metrics, one row per run:

- ``condition`` (0, 1, 2 above), ``goal`` and ``start`` (0-based state indices);
- ``converged``, ``success`` (converged on the target), ``wrong_goal`` (converged elsewhere),
  ``n_actions`` (actions until convergence; ``max_actions`` where not converged: censored);
- ``correct_actions`` and ``correct_hits``: actions whose true label is correct, and of those the ones
  the decoder classified correct; ``error_actions`` and ``error_hits`` likewise for error labels. The
  seed's online accuracies pool a subject's runs: ``sum(correct_hits) / sum(correct_actions)`` over
  runs (and likewise for errors) is the measured accuracy to compare with them;
- ``decoder_tpr`` and ``decoder_tnr``: the fraction of :data:`PROBES` extra decoder draws per label,
  from the run's key, that the decoder classifies right: the decoder's accuracy on true labels, of
  which the pooled ratio above is a consistent estimate (each action's output depends only on its
  label and fresh noise, so ``hits - rate * actions`` is a martingale and Wald's identity gives
  ``E[sum hits] = rate E[sum actions]``). Its per-run mean estimates that rate without bias. The
  per-run ratio ``hits / actions`` would not: a run stops sooner when its decoder was right more
  often, so short runs have high ratios (the mean user's correct actions over 4,000 runs: 0.699 per
  run, 0.674 pooled, ``Phi(d / 2) = 0.674``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from bcijax import documents
from bcijax.errors import InvalidParameter
from bcijax.papers import jaquier
from bcijax.sim import errp as ee
from bcijax.users import errp_user

#: The trial conditions, in the order of the ``condition`` metric.
CONDITIONS = (
    f"fixed {jaquier.FIXED_TARGETS[0][0]};{jaquier.FIXED_TARGETS[0][1]}",
    f"fixed {jaquier.FIXED_TARGETS[1][0]};{jaquier.FIXED_TARGETS[1][1]}",
    "self-chosen",
)
#: Probability of each condition: two fixed and two self-chosen targets per subject (section 4).
CONDITION_P = (0.25, 0.25, 0.5)
#: Extra decoder draws per label and run behind ``decoder_tpr`` and ``decoder_tnr``.
PROBES = 16


def episode_config(
    base: documents.Document, strategy: str | None = None, log: bool = False
) -> ee.EpisodeConfig:
    """The episode structure of an ``errp`` or ``wam-reach`` document (``strategy``: a study's own,
    instead of ``config.strategy``; ``log``: keep the per-action log).
    :class:`~bcijax.errors.InvalidParameter` if its grid is smaller than the seed's 5x5 (the seed's
    cells would not exist)."""
    c = base.config
    n = jaquier.GRID_N
    if c["n"] < n:
        raise InvalidParameter(
            "config.n",
            c["n"],
            f"must be >= {n}: the seed's cells (4;5), (2;2), (4;2) are on its {n}x{n} grid",
        )
    return ee.EpisodeConfig(
        n=c["n"],
        max_actions=c["max_actions"],
        strategy=c["strategy"] if strategy is None else strategy,
        labelling=c["labelling"],
        log=log,
    )


def draw_target(n: int, key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(condition, goal, start)`` (int32 scalars) of one run of the protocol, drawn from ``key`` (module
    docstring); the key is the trial key's first split, as :func:`build`'s trial uses it."""
    cells = n * n
    fixed = jnp.asarray([jaquier.cell_index(t, n) for t in jaquier.FIXED_TARGETS], jnp.int32)
    start_fixed = jaquier.cell_index(jaquier.START_FIXED, n)
    middle = jaquier.cell_index((n // 2 + 1, n // 2 + 1), n)
    k_condition, k_goal = jax.random.split(key)
    condition = jnp.minimum(jax.random.randint(k_condition, (), 0, 4), 2)  # 0, 1: 1/4 each; 2: 1/2
    chosen = (middle + jax.random.randint(k_goal, (), 1, cells)) % cells
    goal = jnp.where(condition < 2, fixed[jnp.minimum(condition, 1)], chosen)
    start = jnp.where(condition < 2, start_fixed, middle)
    return condition.astype(jnp.int32), goal.astype(jnp.int32), jnp.asarray(start, jnp.int32)


def run_counted(config: ee.EpisodeConfig, params, user, tabs, goal, start, key) -> dict[str, jax.Array]:
    """One online run to ``goal`` from ``start`` (cells) with ``key``, stopped at convergence, and its
    counts (module docstring): ``{converged, success, n_actions, correct_actions, correct_hits,
    error_actions, error_hits}``. ``params`` are the inference parameters, ``user`` the
    :class:`~bcijax.users.errp_user.ErrPUserParams`, ``tabs`` :func:`bcijax.sim.errp.tables`."""
    log_post0 = ee.uniform_posterior(config, params.tau.dtype)
    inputs = ee.episode_inputs(config, key, log_post0.dtype)
    zero = jnp.asarray(0, jnp.int32)

    def more(carry):
        _, _, done, t, *_ = carry
        return ~done & (t < config.max_actions)

    def body(carry):
        state, log_post, _, t, n_c, hit_c, n_e, hit_e = carry
        step = ee.act(config, params, user, tabs, goal, state, log_post, inputs, t)
        said_correct = step.decoder_p >= 0.5
        one = jnp.asarray(1, jnp.int32)
        return (
            step.state,
            step.log_post,
            step.converged,
            t + one,
            n_c + jnp.where(step.correct, one, 0),
            hit_c + jnp.where(step.correct & said_correct, one, 0),
            n_e + jnp.where(step.correct, 0, one),
            hit_e + jnp.where(~step.correct & ~said_correct, one, 0),
        )

    init = (jnp.asarray(start, jnp.int32), log_post0, jnp.asarray(False), zero, zero, zero, zero, zero)
    _, log_post, _, count, n_c, hit_c, n_e, hit_e = jax.lax.while_loop(more, body, init)
    r = ee.result(params, goal, log_post, count, zero, jnp.asarray(True))
    return {
        "converged": r.converged,
        "success": r.success,
        "n_actions": count,
        "correct_actions": n_c,
        "correct_hits": hit_c,
        "error_actions": n_e,
        "error_hits": hit_e,
    }


def probe_accuracy(user: errp_user.ErrPUserParams, correct: bool, key: jax.Array) -> jax.Array:
    """The fraction of :data:`PROBES` decoder draws for the true label ``correct`` that the decoder
    classifies right at ``p(c | x) >= 0.5`` (the user's misjudgement included)."""
    keys = jax.random.split(key, PROBES)
    p, _ = jax.vmap(lambda k: errp_user.decoder_output(user, jnp.asarray(correct), k))(keys)
    return jnp.mean(((p >= 0.5) == correct).astype(user.tpr.dtype))


def build(base: documents.Document):
    """The ``errp-table2`` trial of an ``errp`` document: ``trial(params, key) -> metrics`` (module
    docstring); the grid, action cap, strategy and labelling come from ``base.config``."""
    config = episode_config(base)

    def trial(params, key):
        k_target, k_run, k_probe = jax.random.split(key, 3)
        condition, goal, start = draw_target(config.n, k_target)
        tabs = ee.tables(config, params.inference)
        m = run_counted(config, params.inference, params.user, tabs, goal, start, k_run)
        k_c, k_e = jax.random.split(k_probe)
        return {
            "condition": condition,
            "goal": goal,
            "start": start,
            **m,
            "wrong_goal": m["converged"] & ~m["success"],
            "decoder_tpr": probe_accuracy(params.user, True, k_c),
            "decoder_tnr": probe_accuracy(params.user, False, k_e),
        }

    return trial
