"""Seed 001's Table 2 per subject as counts and calibration statistics, for
``jaquier-table2-calibrated``: the online-accuracy counts behind each rate, the fitted and the held-out
statistics, parametric bootstrap draws, and the decoder's separation."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import stats as sps

from bcijax.papers import jaquier
from bcijax.tuning import calibrate as cb

CORRECT_SHARE = 0.5
TARGETS_TRIED = jaquier.FIXED_TARGETS_TRIED + jaquier.CHOSEN_TARGETS_TRIED


class SeedCounts(NamedTuple):
    """A subject's online accuracies as counts (:func:`seed_counts`)."""

    actions: int  # actions of the reached targets' runs
    correct_hits: int
    correct_actions: int
    error_hits: int
    error_actions: int


def seed_counts(s: jaquier.Subject) -> SeedCounts:
    """The seed's online accuracies of subject ``s`` as counts: ``N = round(actions_mean * reached)``
    actions, ``round(CORRECT_SHARE * N)`` of them with a correct label, the hits ``round(rate * n)``."""
    total = round(s.actions_mean * (s.fixed_reached + s.chosen_reached))
    n_c = int(np.floor(CORRECT_SHARE * total + 0.5))
    n_e = total - n_c
    return SeedCounts(total, round(s.online_tpr * n_c), n_c, round(s.online_tnr * n_e), n_e)


def observed(s: jaquier.Subject) -> cb.Observed:
    """The fitted statistics of subject ``s``: both online accuracies and the actions per target."""
    c = seed_counts(s)
    reached = s.fixed_reached + s.chosen_reached
    return (
        cb.Proportion("online_tpr", "decoder_tpr", c.correct_hits, c.correct_actions),
        cb.Proportion("online_tnr", "decoder_tnr", c.error_hits, c.error_actions),
        cb.Sample("actions", "n_actions", float(s.actions_mean), float(s.actions_std), reached, "success"),
    )


def held_out(s: jaquier.Subject) -> cb.Observed:
    """The predicted, never fitted, statistic of ``s``: its reached targets of the 4 it tried."""
    return (cb.Proportion("reached", "success", s.fixed_reached + s.chosen_reached, TARGETS_TRIED),)


def parametric_draw(obs: cb.Observed):
    """``draw(rng)`` for :func:`bootstrap`: the seed's statistics redrawn at their sample sizes (a
    binomial count at the seed's proportion; a normal mean with the seed's std / sqrt(n) and a std from
    the chi-square law with n - 1 degrees of freedom)."""

    def draw(rng: np.random.Generator) -> cb.Observed:
        out = []
        for c in obs:
            if isinstance(c, cb.Proportion):
                out.append(c._replace(k=int(rng.binomial(c.n, c.k / c.n))))
            else:
                mean = rng.normal(c.mean, c.std / np.sqrt(c.n))
                std = c.std * np.sqrt(rng.chisquare(c.n - 1) / (c.n - 1))
                out.append(c._replace(mean=float(mean), std=float(std)))
        return tuple(out)

    return draw


def separation(tpr, tnr) -> np.ndarray:
    """``d = Phi^-1(tpr) + Phi^-1(tnr)``: what a calibrated decoder's behaviour depends on."""
    return sps.norm.ppf(np.asarray(tpr, np.float64)) + sps.norm.ppf(np.asarray(tnr, np.float64))
