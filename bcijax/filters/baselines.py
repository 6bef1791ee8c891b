"""Baselines the dynamic filters are compared against.

* **Raw argmax** (the seed's "without filters", Fig. 4 middle): the command is the most probable class
  of the current classifier output; it always emits a command for a valid input.
* **Exponential smoothing** with rejection and decision thresholds, the evidence integrator most MI
  systems ship (e.g. the rosneuro ``integrator_exponential`` of the filter authors' lab)::

      y_t = y_{t-1}                              if max(x_t) <= reject_below  (input rejected)
      y_t = a * y_{t-1} + (1 - a) * x_t          otherwise
      command = argmax(y_t) if max(y_t) >= threshold else none

  ``y`` starts (and, with ``reset_on_command``, restarts after a command) at the uniform vector.
  Defaults: a = 0.97; reject_below and threshold 10% and 40% of the way from chance to certainty,
  ``1/K + f (1 - 1/K)`` (0.55 and 0.7 for 2 classes, 0.325 and 0.55 for 4); no reset on command.

Class indices are those of the input vector (for 4 classes: :class:`~bcijax.commands.Command` values).
A valid input (every component within ``prob_tol`` of [0, 1], sum within ``prob_tol`` of 1) is clipped
to [0, 1] componentwise before use; an invalid one gives no command, holds the state and sets
``invalid``. An input whose length is not the filter's class count is refused at trace time
(:class:`~bcijax.errors.InvalidProbability`). Defaults and their sources: ``docs/mi-filters.md``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.errors import InvalidParameter, InvalidProbability
from bcijax.filters.base import COMMAND_DTYPE, Filter, check_vector_input, vector_is_valid
from bcijax.params import Flag, ParamSpec, Real, Rule


class ArgmaxParams(NamedTuple):
    """Parameters of the raw-argmax baseline."""

    prob_tol: jax.Array  # () float, tolerance of the input validity check, in [0, 0.5]


ARGMAX_SPEC = ParamSpec(ArgmaxParams, {"prob_tol": Real(0.0, 0.5)})


class ArgmaxState(NamedTuple):
    """The raw argmax keeps no state."""


class ArgmaxOutput(NamedTuple):
    """Per-step output of the raw argmax."""

    command: jax.Array  # () int8, index of the most probable class, -1 if the input is invalid
    invalid: jax.Array  # () bool, the input vector was rejected


def argmax_params(prob_tol: float = 1e-3, dtype: jnp.dtype = jnp.float32) -> ArgmaxParams:
    """Validated :class:`ArgmaxParams`; raises :class:`~bcijax.errors.InvalidParameter`."""
    return ARGMAX_SPEC.build({"prob_tol": prob_tol}, dtype)


def argmax_init(params: ArgmaxParams) -> ArgmaxState:
    """No state."""
    return ArgmaxState()


def argmax_step(params: ArgmaxParams, state: ArgmaxState, x: jax.Array) -> tuple[ArgmaxState, ArgmaxOutput]:
    """The most probable class of ``x`` (K,) (ties: the lowest index), or -1 for an invalid vector."""
    if jnp.ndim(x) != 1 or jnp.shape(x)[0] < 2:
        raise InvalidProbability(
            "x", f"shape {jnp.shape(x)}", "the raw argmax takes one vector of K >= 2 probabilities per step"
        )
    valid = vector_is_valid(x, params.prob_tol)
    safe = jnp.where(jnp.isfinite(x), x, -jnp.inf)
    command = jnp.where(valid, jnp.argmax(safe, axis=-1), -1).astype(COMMAND_DTYPE)
    return state, ArgmaxOutput(command=command, invalid=~valid)


class SmoothingParams(NamedTuple):
    """Parameters of the exponential-smoothing baseline."""

    a: jax.Array  # () float, smoothing factor in [0, 1): weight of the previous evidence
    reject_below: jax.Array  # () float, inputs whose max is <= this are ignored, in [0, 1]
    threshold: jax.Array  # () float, decision threshold on max(y), in (0, 1]
    y0: jax.Array  # (K,) float, initial (and reset) evidence, a probability vector (uniform by default)
    reset_on_command: jax.Array  # () bool, set y to y0 after each command
    prob_tol: jax.Array  # () float, tolerance of the input validity check, in [0, 0.5]


SMOOTHING_SPEC = ParamSpec(
    SmoothingParams,
    {
        "a": Real(0.0, 1.0, hi_open=True),
        "reject_below": Real(0.0, 1.0),
        "threshold": Real(0.0, 1.0, lo_open=True),
        "y0": Real(0.0, 1.0, shape=(None,)),
        "reset_on_command": Flag(),
        "prob_tol": Real(0.0, 0.5),
    },
    rules=[
        Rule(("y0",), lambda y: np.abs(y.sum(axis=-1) - 1) <= 1e-5, "y0 must be a probability vector"),
        Rule(("y0",), lambda y: np.full(y.shape[:-1], y.shape[-1] >= 2), "y0 needs K >= 2 classes"),
    ],
)


class SmoothingState(NamedTuple):
    """State of the exponential-smoothing baseline."""

    y: jax.Array  # (K,) float, smoothed probabilities


class SmoothingOutput(NamedTuple):
    """Per-step output of the exponential-smoothing baseline."""

    command: jax.Array  # () int8, class index, or -1 (below threshold, or invalid input)
    y: jax.Array  # (K,) float, smoothed probabilities y_t (before any reset)
    rejected: jax.Array  # () bool, the input was valid but ignored (max below reject_below)
    invalid: jax.Array  # () bool, the input vector was rejected as not a probability vector


def smoothing_params(
    n_classes: int = 4,
    a: float = 0.97,
    reject_below: float | None = None,
    threshold: float | None = None,
    reset_on_command: bool = False,
    prob_tol: float = 1e-3,
    dtype: jnp.dtype = jnp.float32,
) -> SmoothingParams:
    """Validated :class:`SmoothingParams` for ``n_classes`` classes (scalars or equal-shape arrays).

    ``reject_below`` and ``threshold`` default to 10% and 40% of the way from chance to certainty.
    """
    if not isinstance(n_classes, int | np.integer) or n_classes < 2:
        raise InvalidParameter("n_classes", n_classes, "must be an integer >= 2")
    chance = 1.0 / n_classes
    values = {
        "a": a,
        "reject_below": chance + 0.1 * (1 - chance) if reject_below is None else reject_below,
        "threshold": chance + 0.4 * (1 - chance) if threshold is None else threshold,
        "y0": np.full(n_classes, chance),
        "reset_on_command": reset_on_command,
        "prob_tol": prob_tol,
    }
    return SMOOTHING_SPEC.build(values, dtype)


def smoothing_init(params: SmoothingParams) -> SmoothingState:
    """Evidence starts at ``y0`` (uniform)."""
    return SmoothingState(y=params.y0)


def smoothing_step(
    params: SmoothingParams, state: SmoothingState, x: jax.Array
) -> tuple[SmoothingState, SmoothingOutput]:
    """One step of exponential smoothing with rejection on ``x`` (K,); invalid input holds the state."""
    p = params
    check_vector_input(x, state.y.shape[-1], "exponential smoothing")
    valid = vector_is_valid(x, p.prob_tol)
    x = jnp.where(valid, jnp.clip(x, 0.0, 1.0), state.y)
    rejected = valid & (jnp.max(x, axis=-1) <= p.reject_below)
    update = valid & ~rejected
    y = jnp.where(update, p.a * state.y + (1 - p.a) * x, state.y)
    fire = valid & (jnp.max(y, axis=-1) >= p.threshold)
    command = jnp.where(fire, jnp.argmax(y, axis=-1), -1).astype(COMMAND_DTYPE)
    y_next = jnp.where(fire & p.reset_on_command, p.y0, y)
    return SmoothingState(y=y_next), SmoothingOutput(command=command, y=y, rejected=rejected, invalid=~valid)


#: The raw argmax baseline as a :class:`~bcijax.filters.base.Filter`.
argmax_filter = Filter(init=argmax_init, step=argmax_step)

#: The exponential-smoothing baseline as a :class:`~bcijax.filters.base.Filter`.
smoothing_filter = Filter(init=smoothing_init, step=smoothing_step)
