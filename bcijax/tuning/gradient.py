"""Gradient-based tuning of the filter cascade (seed 000, eqs. 1-9) through relaxed command decisions.

The cascade's commands are step functions of its parameters (eqs. 4, 7-9: a command fires when
``|d| >= c``, ``d = y - 0.5``), so any command metric is piecewise constant in them. Here every hard
decision is replaced by a sigmoid of temperature ``T`` (in units of ``d``, like ``c``)::

    first(d)  = sigmoid(( d - c) / T)      ~ [d >= c]       second(d) = sigmoid((-d - c) / T) ~ [d <= -c]

(``first + second < 1`` because ``c > 0``), and the cascade is run as a two-branch mixture: with
``h = first(d1)``, ``v = second(d1)`` (horizontal / vertical manifold of filter 1) and ``g = h + v``::

    d2_M  = advance(sense, d2_start(M), u2_M)            M in {h: (left, right), v: (forward, backward)}
    d2_t  = (1 - g) d2_start + h d2_h + v d2_v            (filter 2 holds while undecided)
    P_t   = (h first(d2_h), h second(d2_h), v first(d2_v), v second(d2_v))   LEFT, RIGHT, FORWARD, BACKWARD

``d2_start`` applies the pending reset of filter 2 (probability ``r2``) and, in branch ``M``, the reset
on a manifold switch with the probability that the last chosen manifold was the other one (``m_h``,
``m_v``, updated as ``m_M <- M + (1 - g) m_M``). Filter 1's reset after a decision fires with
probability ``g``, filter 2's with ``sum(P_t)``. The dynamics are the library's :func:`dynamic.advance`
(eqs. 1-3) and :func:`cascade.centred_ratio` (eqs. 8-9); only the decisions are relaxed. As
``T -> 0`` every sigmoid is 0 or 1 (no ``|d| = c`` ties) and the soft cascade *is* the hard one:
``P_t`` is the one-hot of the hard command and ``d1, d2`` are its trajectories. With the seed's
defaults no reset fires on a command (``reset_on_command`` False) and only the switch reset is active.

Objective (per trial; lower is better), with the segment weights of :func:`bcijax.metrics.command_metrics`::

    J = -accuracy + w * rest_false_per_min
    accuracy           = sum_t a_t P_t[c_t]                      a_t = 1 / (n_active_seg len(seg(t))) off rest
    rest_false_per_min = sum_t r_t sum_k max(P_t[k] - P_{t-1}[k], 0)    r_t = 1 / rest minutes in rest
                                                                          P_{-1} = 0 (no command before)

``accuracy`` is a fraction of time, ``rest_false_per_min`` is command onsets per minute of rest and ``w``
(:data:`FALSE_WEIGHT`, minutes) prices one false command per minute of rest in accuracy. The soft onset
is the rise of each class's soft command (the onset probability when consecutive steps are maximally
coupled, as the filter's slowly moving output is): a soft command that rises 0 -> 1 over several
steps counts one onset, a steady one none (the independent-steps form ``P_t[k] (1 - P_{t-1}[k])``
would count 0.25 per step at a steady 0.5). With one-hot ``P`` it is the exact onset count (a switch
from class k to j is a rise of j only). It is continuous and piecewise smooth in the parameters (the
max has a kink where ``P_t[k] = P_{t-1}[k]``). The exact objective is the same ``J`` from the real
cascade's commands and :func:`command_metrics`.

:func:`tune_gradient` maps each tuned leaf to an unconstrained ``theta`` (``value = lo + (hi - lo)
sigmoid(theta)``), runs Adam on the relaxed objective over a fixed batch of trials (common random
numbers: the same classifier outputs for every evaluation) while ``T`` anneals geometrically, and keeps
the point with the best *exact* objective; start and tuned point are compared on fresh trials.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pandas as pd

from bcijax import documents
from bcijax.commands import REST
from bcijax.errors import InvalidParameter
from bcijax.filters import cascade, dynamic
from bcijax.filters.base import check_vector_input, run, vector_is_valid
from bcijax.metrics import command_metrics
from bcijax.protocols import GILLINI_SEQUENCE_WITH_REST, count_segments, intentions_from_segments
from bcijax.stats import MeanCI, mean_ci
from bcijax.users import MIUserParams, simulate

#: Default weight ``w`` of the false commands in rest [min]: 1 false command / min of rest = 1% accuracy.
FALSE_WEIGHT = 0.01


class SoftCascadeState(NamedTuple):
    """State of the relaxed cascade (all () float)."""

    d1: jax.Array  # filter 1's d = y - 0.5
    d2: jax.Array  # filter 2's d (mixture over the manifold branches)
    reset1: jax.Array  # probability that filter 1 restarts from y0 at the next step, in [0, 1]
    reset2: jax.Array  # probability that filter 2 restarts from y0 at the next step, in [0, 1]
    last_h: jax.Array  # probability that the last chosen manifold is horizontal, in [0, 1]
    last_v: jax.Array  # probability that the last chosen manifold is vertical, in [0, 1]


class SoftCascadeOutput(NamedTuple):
    """Per-step output of the relaxed cascade."""

    command: jax.Array  # (4,) float, soft command P_t (LEFT, RIGHT, FORWARD, BACKWARD); none = 1 - sum
    d1: jax.Array  # () float, filter 1's d
    d2: jax.Array  # () float, filter 2's d


class TrialSet(NamedTuple):
    """A fixed batch of classifier outputs for one intention sequence, with the objective's weights."""

    probs: jax.Array  # (N, T, 4) float, classifier output of N trials
    intentions: jax.Array  # (T,) int32, intention per step (REST = -1)
    accuracy_weight: jax.Array  # (T,) float, a_t (0 in rest; sums to 1)
    rest_weight: jax.Array  # (T,) float 1/min, r_t (1 / rest minutes in rest, else 0)
    dt_s: jax.Array  # () float s, classifier period


class ObjectiveTerms(NamedTuple):
    """The two terms of ``J`` per trial."""

    accuracy: jax.Array  # (N,) float, fraction of non-rest time with the intended command (segment mean)
    rest_false_per_min: jax.Array  # (N,) float 1/min, command onsets per minute of rest


class GradientResult(NamedTuple):
    """What :func:`tune_gradient` returns."""

    history: pd.DataFrame  # one row per step: step, temperature, relaxed, <each path>, exact (NaN between)
    best: documents.Document  # the point with the best exact objective on the training trials
    best_step: int  # its row in ``history``
    start_heldout: MeanCI  # exact J of the start point on fresh trials
    tuned_heldout: MeanCI  # exact J of ``best`` on the same fresh trials
    improvement_heldout: MeanCI  # per-trial start J - tuned J on the fresh trials (> 0: tuned is better)


# ----------------------------------------------------------------------------------------------------
# the relaxed cascade


def soft_decide(d: jax.Array, threshold: jax.Array, temperature: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(sigmoid((d - c) / T), sigmoid((-d - c) / T))``: the relaxed ``d >= c`` and ``d <= -c`` (eq. 4)."""
    return jax.nn.sigmoid((d - threshold) / temperature), jax.nn.sigmoid((-d - threshold) / temperature)


def _soft_start(params: dynamic.DynamicParams, d: jax.Array, reset: jax.Array) -> jax.Array:
    """``d_{t-1}`` after a reset to ``y0`` that is pending with probability ``reset``."""
    return d + reset * (params.y0 - 0.5 - d)


def soft_init(params: cascade.CascadeParams) -> SoftCascadeState:
    """Both filters at their ``y0``, no reset pending, no manifold chosen yet."""
    d1 = jnp.asarray(params.direction.y0 - 0.5)
    zero = jnp.zeros_like(d1)
    return SoftCascadeState(d1, jnp.asarray(params.sense.y0 - 0.5), zero, zero, zero, zero)


def soft_step(
    params: cascade.CascadeParams, state: SoftCascadeState, x: jax.Array, temperature: jax.Array
) -> tuple[SoftCascadeState, SoftCascadeOutput]:
    """One step of the relaxed cascade on ``x`` (4,) (see the module docstring); invalid input holds."""
    check_vector_input(x, cascade.N_CLASSES, "relaxed cascade")
    p1, p2 = params.direction, params.sense
    valid = vector_is_valid(x, params.prob_tol)
    left, right, forward, backward = (jnp.clip(x[i], 0.0, 1.0) for i in range(cascade.N_CLASSES))

    d1_prev = _soft_start(p1, state.d1, state.reset1)
    d1 = jnp.where(valid, dynamic.advance(p1, d1_prev, jnp.clip(left + right, 0.0, 1.0) - 0.5), d1_prev)
    h, v = soft_decide(d1, p1.command_threshold, temperature)
    h, v = jnp.where(valid, h, 0.0), jnp.where(valid, v, 0.0)
    g = h + v

    d2_prev = _soft_start(p2, state.d2, state.reset2)
    switch = jnp.where(params.reset_sense_on_switch, 1.0, 0.0) * (p2.y0 - 0.5 - d2_prev)
    d2_h = dynamic.advance(p2, d2_prev + state.last_v * switch, cascade.centred_ratio(left, right))
    d2_v = dynamic.advance(p2, d2_prev + state.last_h * switch, cascade.centred_ratio(forward, backward))
    first_h, second_h = soft_decide(d2_h, p2.command_threshold, temperature)
    first_v, second_v = soft_decide(d2_v, p2.command_threshold, temperature)
    command = jnp.stack([h * first_h, h * second_h, v * first_v, v * second_v])
    d2 = (1 - g) * d2_prev + h * d2_h + v * d2_v

    new_state = SoftCascadeState(
        d1=d1,
        d2=d2,
        reset1=jnp.where(p1.reset_on_command, g, 0.0),
        reset2=jnp.where(p2.reset_on_command, jnp.sum(command), 0.0),
        last_h=h + (1 - g) * state.last_h,
        last_v=v + (1 - g) * state.last_v,
    )
    return new_state, SoftCascadeOutput(command=command, d1=d1, d2=d2)


def soft_run(params: cascade.CascadeParams, probs: jax.Array, temperature: jax.Array) -> SoftCascadeOutput:
    """The relaxed cascade over one trial's ``probs`` (T, 4); outputs with a leading time axis."""
    _, out = jax.lax.scan(lambda s, x: soft_step(params, s, x, temperature), soft_init(params), probs)
    return out


# ----------------------------------------------------------------------------------------------------
# trials and objectives


def step_weights(intentions: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(a_t, r_t)`` of the objective for concrete ``intentions`` (T,); ``r_t`` in 1/min.

    ``sum_t a_t [cmd_t == c_t]`` is :func:`command_metrics`'s accuracy and ``sum_t r_t onset_t`` its
    ``rest_false_per_min``. Raises :class:`InvalidParameter` without rest or without a non-rest step.
    """
    c = np.asarray(intentions, np.int64)
    seg = np.concatenate([[0], np.cumsum(c[1:] != c[:-1])])
    lengths = np.bincount(seg)
    seg_intention = c[np.searchsorted(seg, np.arange(lengths.size))]
    n_active = int(np.count_nonzero(seg_intention != REST))
    rest = c == REST
    if n_active == 0 or not rest.any():
        raise InvalidParameter(
            "intentions", f"{n_active} active segments, {rest.sum()} rest steps", "need both"
        )
    accuracy_weight = np.where(rest, 0.0, 1.0 / (n_active * lengths[seg]))
    rest_weight = np.where(rest, 60.0 / (rest.sum() * dt_s), 0.0)
    return accuracy_weight, rest_weight


def make_trials(user: MIUserParams, intentions: np.ndarray, keys: jax.Array) -> TrialSet:
    """The synthetic user's classifier output for ``intentions`` (T,) and each of ``keys`` (N,)."""
    intentions = np.asarray(intentions, np.int32)
    probs = jax.vmap(lambda k: simulate(user, k, jnp.asarray(intentions), cascade.N_CLASSES).probs)(keys)
    dtype = jnp.asarray(user.dt_s).dtype
    a, r = step_weights(intentions, float(user.dt_s))
    return TrialSet(
        probs=probs,
        intentions=jnp.asarray(intentions),
        accuracy_weight=jnp.asarray(a, dtype),
        rest_weight=jnp.asarray(r, dtype),
        dt_s=jnp.asarray(user.dt_s),
    )


def terms_from_commands(commands: jax.Array, trials: TrialSet) -> ObjectiveTerms:
    """Both terms from soft (or one-hot) commands ``commands`` (N, T, 4) by the module's formulas."""
    correct = jnp.take_along_axis(commands, jnp.clip(trials.intentions, 0)[None, :, None], axis=-1)[..., 0]
    previous = jnp.concatenate([jnp.zeros_like(commands[:, :1]), commands[:, :-1]], axis=1)
    onset = jnp.sum(jnp.maximum(commands - previous, 0.0), axis=-1)
    return ObjectiveTerms(correct @ trials.accuracy_weight, onset @ trials.rest_weight)


def objective(terms: ObjectiveTerms, false_weight: float = FALSE_WEIGHT) -> jax.Array:
    """Per-trial ``J = -accuracy + w * rest_false_per_min`` (N,)."""
    return -terms.accuracy + false_weight * terms.rest_false_per_min


@jax.jit
def relaxed_terms(params: cascade.CascadeParams, trials: TrialSet, temperature: jax.Array) -> ObjectiveTerms:
    """The relaxed terms of every trial (differentiable in the cascade's real leaves)."""
    commands = jax.vmap(lambda p: soft_run(params, p, temperature).command)(trials.probs)
    return terms_from_commands(commands, trials)


def relaxed_objective(
    params: cascade.CascadeParams, trials: TrialSet, temperature: float, false_weight: float = FALSE_WEIGHT
) -> jax.Array:
    """Mean relaxed ``J`` over the trials at temperature ``temperature`` (units of ``d``)."""
    return jnp.mean(objective(relaxed_terms(params, trials, temperature), false_weight))


@functools.partial(jax.jit, static_argnames="max_segments")
def _exact_terms(params: cascade.CascadeParams, trials: TrialSet, max_segments: int) -> ObjectiveTerms:
    def one(probs):
        _, out = run(cascade.cascade_filter, params, probs)
        m = command_metrics(out.command, trials.intentions, trials.dt_s, max_segments)
        return m.accuracy, m.rest_false_per_min

    return ObjectiveTerms(*jax.vmap(one)(trials.probs))


def exact_terms(params: cascade.CascadeParams, trials: TrialSet) -> ObjectiveTerms:
    """The terms of every trial from the real cascade and :func:`bcijax.metrics.command_metrics`."""
    return _exact_terms(params, trials, count_segments(np.asarray(trials.intentions)))


def exact_objective(
    params: cascade.CascadeParams, trials: TrialSet, false_weight: float = FALSE_WEIGHT
) -> jax.Array:
    """Mean exact (unrelaxed) ``J`` over the trials."""
    return jnp.mean(objective(exact_terms(params, trials), false_weight))


# ----------------------------------------------------------------------------------------------------
# tuning


def get_leaf(tree: Any, path: str) -> Any:
    """The leaf at dotted ``path`` of a NamedTuple tree."""
    for name in path.split("."):
        tree = getattr(tree, name)
    return tree


def set_leaf(tree: Any, path: str, value: Any) -> Any:
    """A copy of the NamedTuple tree with the leaf at dotted ``path`` replaced by ``value``."""
    head, _, rest = path.partition(".")
    return tree._replace(**{head: set_leaf(getattr(tree, head), rest, value) if rest else value})


def to_unconstrained(values: jax.Array, lo: jax.Array, hi: jax.Array) -> jax.Array:
    """``theta = logit((value - lo) / (hi - lo))``; ``values`` strictly inside ``(lo, hi)``."""
    z = (values - lo) / (hi - lo)
    return jnp.log(z) - jnp.log1p(-z)


def from_unconstrained(theta: jax.Array, lo: jax.Array, hi: jax.Array) -> jax.Array:
    """``value = lo + (hi - lo) sigmoid(theta)``, in ``(lo, hi)``."""
    return lo + (hi - lo) * jax.nn.sigmoid(theta)


def with_values(
    params: cascade.CascadeParams, paths: Sequence[str], values: jax.Array
) -> cascade.CascadeParams:
    """``params`` with the leaf at ``paths[i]`` (relative to the cascade) set to ``values[i]``."""
    for i, path in enumerate(paths):
        params = set_leaf(params, path, values[i])
    return params


@functools.partial(jax.jit, static_argnames="paths")
def _relaxed_value_and_grad(theta, lo, hi, base, trials, temperature, false_weight, paths):
    def loss(th):
        params = with_values(base, paths, from_unconstrained(th, lo, hi))
        return relaxed_objective(params, trials, temperature, false_weight)

    return jax.value_and_grad(loss)(theta)


def trial_keys(seed: int, n: int, heldout: bool = False) -> jax.Array:
    """The ``n`` PRNG keys of :func:`tune_gradient`'s training (``fold_in(key(seed), 0)``) or held-out
    (``fold_in(key(seed), 1)``) trials: disjoint streams, so held-out trials are fresh."""
    return jax.random.split(jax.random.fold_in(jax.random.key(seed), int(heldout)), n)


def temperatures(t0: float, t1: float, steps: int) -> np.ndarray:
    """``T_k = T0 (T1 / T0)^(k / steps)``, ``k = 0 .. steps`` (geometric annealing)."""
    return t0 * (t1 / t0) ** (np.arange(steps + 1) / max(steps, 1))


def _check_paths(doc: documents.Document, paths: Sequence[str], bounds: Mapping[str, tuple[float, float]]):
    real = set(documents.leaf_paths(doc))
    for path in paths:
        if not path.startswith("cascade.") or path not in real:
            raise InvalidParameter(
                "paths", path, "must be a real leaf of the cascade (cascade.<filter>.<leaf>)"
            )
        if path not in bounds:
            raise InvalidParameter("bounds", path, "every tuned path needs (lo, hi) bounds")
        lo, hi = bounds[path]
        value = float(np.asarray(get_leaf(doc.params, path)))
        if not lo < value < hi:
            raise InvalidParameter(path, value, f"the start value must be inside the bounds ({lo}, {hi})")


def export(doc: documents.Document, values: Mapping[str, float]) -> documents.Document:
    """``doc`` with the leaves ``values`` (path -> value) set, validated through :func:`from_mapping`."""
    mapping = documents.to_mapping(doc)
    for path, value in values.items():
        documents.replace_leaf(mapping, path, float(value))
    return documents.from_mapping(mapping, "<tuned>", doc.kind)


def tune_gradient(
    doc: documents.Document,
    paths: Sequence[str],
    bounds: Mapping[str, tuple[float, float]],
    *,
    steps: int,
    trials: int,
    seed: int,
    learning_rate: float,
    temperature: tuple[float, float] = (0.05, 0.005),
    false_weight: float = FALSE_WEIGHT,
    intentions: np.ndarray | None = None,
    exact_every: int = 10,
    heldout_trials: int | None = None,
) -> GradientResult:
    """Adam on the relaxed objective over ``paths`` (leaves of ``doc.params.cascade``) within ``bounds``.

    ``trials`` training trials (:func:`trial_keys`) are drawn once (common random numbers);
    ``temperature = (T0, T1)`` anneals geometrically over the ``steps`` updates (:func:`temperatures`).
    The exact objective is evaluated every ``exact_every`` steps and at the last; the best of those
    points becomes ``best``. ``heldout_trials`` (default ``trials``) fresh trials
    (:func:`trial_keys` with ``heldout``) compare it with the start. ``intentions`` defaults to the seed's
    protocol with rest (``GILLINI_SEQUENCE_WITH_REST``).
    """
    paths = tuple(paths)
    _check_paths(doc, paths, bounds)
    if intentions is None:
        intentions = intentions_from_segments(GILLINI_SEQUENCE_WITH_REST)
    user = doc.params.user
    train = make_trials(user, intentions, trial_keys(seed, trials))
    dtype = jnp.asarray(user.dt_s).dtype
    lo = jnp.asarray([bounds[p][0] for p in paths], dtype)
    hi = jnp.asarray([bounds[p][1] for p in paths], dtype)
    base = doc.params.cascade
    leaf = [p.removeprefix("cascade.") for p in paths]
    start = jnp.asarray([get_leaf(base, p) for p in leaf], dtype)
    theta = to_unconstrained(start, lo, hi)
    optimizer = optax.adam(learning_rate)
    opt_state = optimizer.init(theta)
    schedule = temperatures(*temperature, steps)
    false_w = jnp.asarray(false_weight, dtype)

    rows, best_value, best_step, best_values = [], np.inf, 0, np.asarray(start)
    for k in range(steps + 1):
        t_k = jnp.asarray(schedule[k], dtype)
        value, grad = _relaxed_value_and_grad(theta, lo, hi, base, train, t_k, false_w, tuple(leaf))
        values = np.asarray(from_unconstrained(theta, lo, hi))
        row = {"step": k, "temperature": float(schedule[k]), "relaxed": float(value)}
        row.update({p: float(v) for p, v in zip(paths, values, strict=True)})
        row["exact"] = np.nan
        if k % exact_every == 0 or k == steps:
            params = with_values(base, tuple(leaf), jnp.asarray(values, dtype))
            row["exact"] = float(exact_objective(params, train, false_weight))
            if row["exact"] < best_value:
                best_value, best_step, best_values = row["exact"], k, values
        rows.append(row)
        if k < steps:
            updates, opt_state = optimizer.update(grad, opt_state, theta)
            theta = optax.apply_updates(theta, updates)

    best = export(doc, dict(zip(paths, best_values, strict=True)))
    n_held = trials if heldout_trials is None else heldout_trials
    held = make_trials(user, intentions, trial_keys(seed, n_held, heldout=True))
    j_start = np.asarray(objective(exact_terms(base, held), false_weight), np.float64)
    j_tuned = np.asarray(objective(exact_terms(best.params.cascade, held), false_weight), np.float64)
    return GradientResult(
        history=pd.DataFrame(rows),
        best=best,
        best_step=best_step,
        start_heldout=mean_ci(j_start),
        tuned_heldout=mean_ci(j_tuned),
        improvement_heldout=mean_ci(j_start - j_tuned),
    )
