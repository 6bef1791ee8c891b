"""A synthetic ErrP user and decoder: the true label of an action in, the decoder's p(correct | x) out.

For each action the user's label is *correct* when the action is optimal for their goal (moving
towards it, or goal-reached on it), else *error*. The user misjudges with probability
``assessment_error`` (the label is flipped). The decoder then sees a score

    z ~ N(+mu_c, 1) for a correct label,   z ~ N(-mu_e, 1) for an error label,
    p(c | x) = 1 / (1 + exp(-y)),   y = confidence * (mu_c + mu_e) * z          (seed eq. 1)

so that it decides "correct" (``y >= 0``) with probability ``tpr = Phi(mu_c)`` for correct labels
and "error" with probability ``tnr = Phi(mu_e)`` for errors: ``mu_c = Phi^-1(tpr)``, ``mu_e =
Phi^-1(tnr)``. The slope ``mu_c + mu_e`` makes ``y`` the log-likelihood ratio of the two score
distributions up to a shift (the decision boundary stays at ``y = 0``, as in eq. 1); ``confidence``
scales it (1: about calibrated). The user is parameterised by the online accuracies that the seed
reports per subject (Table 2): :data:`SEED_SUBJECTS`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.special import ndtri

from bcijax.errors import broadcast_leaves, check_range

#: Seed 001 Table 2: online accuracy on correct / erroneous actions, and actions per target (mean, std).
SEED_SUBJECTS = {
    "s1": {"tpr": 0.793, "tnr": 0.688, "actions": (47, 6)},
    "s2": {"tpr": 0.692, "tnr": 0.571, "actions": (47, 14)},
    "s3": {"tpr": 0.682, "tnr": 0.600, "actions": (31, 6)},
    "s4": {"tpr": 0.909, "tnr": 0.400, "actions": (33, 6)},
}
#: The virtual-cursor condition the seed cites (Iturrate et al. 2013): offline 74.3% / 74.5%, 25 +/- 13.
VIRTUAL_CURSOR = {"tpr": 0.743, "tnr": 0.745, "actions": (25, 13)}


class ErrPUserParams(NamedTuple):
    """The synthetic ErrP user and decoder; every leaf may carry batch axes."""

    tpr: jax.Array  # () decoder accuracy on correct actions, in (0, 1)
    tnr: jax.Array  # () decoder accuracy on erroneous actions, in (0, 1)
    assessment_error: jax.Array  # () probability that the user misjudges an action, in [0, 0.5]
    confidence: jax.Array  # () slope factor of the logistic output, > 0


def errp_user_params(
    tpr: float = 0.769,
    tnr: float = 0.565,
    assessment_error: float = 0.0,
    confidence: float = 1.0,
    dtype=jnp.float32,
) -> ErrPUserParams:
    """Validated :class:`ErrPUserParams`; defaults: the seed's mean online accuracies (76.9% / 56.5%).

    A rate of exactly 1 is allowed (a perfect decoder: the score separation is capped at 8 sigma).
    """
    values = {
        "tpr": check_range("tpr", tpr, 0.0, 1.0, lo_open=True),
        "tnr": check_range("tnr", tnr, 0.0, 1.0, lo_open=True),
        "assessment_error": check_range("assessment_error", assessment_error, 0.0, 0.5),
        "confidence": check_range("confidence", confidence, 0.0, lo_open=True),
    }
    leaves, _ = broadcast_leaves(values, dtype=dtype)
    return ErrPUserParams(**leaves)


def _separation(rate):
    return jnp.clip(ndtri(jnp.clip(rate, 1e-6, 1 - 1e-15)), -8.0, 8.0)


def decoder_output(params: ErrPUserParams, correct: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(p(c | x), perceived label)`` for one action whose true label is ``correct`` (bool)."""
    k_judge, k_score = jax.random.split(key)
    noise = jax.random.normal(k_score, (), params.tpr.dtype)
    return decode(params, separations(params), correct, jax.random.uniform(k_judge), noise)


def separations(params: ErrPUserParams) -> tuple[jax.Array, jax.Array]:
    """``(mu_c, mu_e) = (Phi^-1(tpr), Phi^-1(tnr))``, computed once per user (not per action)."""
    return _separation(params.tpr), _separation(params.tnr)


def decode(
    params: ErrPUserParams,
    mu: tuple[jax.Array, jax.Array],
    correct: jax.Array,
    u_judge: jax.Array,
    noise: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """:func:`decoder_output` from a U(0, 1) draw (misjudgement) and a N(0, 1) draw (score noise)."""
    mu_c, mu_e = mu
    perceived = jnp.where(u_judge < params.assessment_error, ~correct, correct)
    z = jnp.where(perceived, mu_c, -mu_e) + noise
    y = params.confidence * (mu_c + mu_e) * z
    return jax.nn.sigmoid(y), perceived
