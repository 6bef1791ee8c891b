"""Survival statistics for completion times censored by a time limit (a trial that did not finish in
120 s is right-censored at 120 s): Kaplan-Meier, its median, and the restricted mean.

A mean over the completed runs only is biased low when many runs time out; these are not.

**Kaplan-Meier.** At the distinct event times ``t_1 < t_2 < ...``, with ``d_j`` events (completions) and
``n_j`` runs still at risk just before ``t_j`` (not completed and not censored before it):

    S(t) = prod_{t_j <= t} (1 - d_j / n_j)
    Var S(t) = S(t)^2 sum_{t_j <= t} d_j / (n_j (n_j - d_j))                 (Greenwood)

The pointwise confidence band uses the log-log transform (it stays in [0, 1]): with
``v = sum d_j / (n_j (n_j - d_j)) / log(S)^2``, ``S^exp(+-z sqrt(v))``.

**Median.** The smallest ``t`` with ``S(t) <= 0.5`` (inf when the curve never reaches 0.5: more than half
the runs censored). Its confidence interval is where the band crosses 0.5 (Brookmeyer and Crowley's
construction): from the first time the lower band is ``<= 0.5`` to the first time the upper band is.

**Restricted mean** up to ``tau``: ``RMST = int_0^tau S(t) dt``, the mean of ``min(T, tau)``, with
variance ``sum_{t_j <= tau} A_j^2 d_j / (n_j (n_j - d_j))`` where ``A_j = int_{t_j}^tau S(t) dt``.
Without censoring it is the plain mean of ``min(T, tau)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.stats import _z


class KaplanMeier(NamedTuple):
    """The Kaplan-Meier curve at its distinct event times (NumPy, float64)."""

    time: np.ndarray  # (J,) distinct event times, increasing
    survival: np.ndarray  # (J,) S(t_j), the survival just after t_j
    at_risk: np.ndarray  # (J,) n_j
    events: np.ndarray  # (J,) d_j
    greenwood: np.ndarray  # (J,) sum_{i <= j} d_i / (n_i (n_i - d_i))


class Estimate(NamedTuple):
    value: float
    lo: float
    hi: float


def _check(times, completed) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(times, np.float64).ravel()
    e = np.asarray(completed).ravel()
    if e.dtype != np.bool_:
        raise InvalidParameter(
            "completed", e.dtype.name, "must be booleans (True: completed, False: censored)"
        )
    if t.shape != e.shape or t.size == 0:
        raise InvalidParameter("times", t.shape, f"must be non-empty and match completed {e.shape}")
    if not np.all(np.isfinite(t)) or np.any(t < 0):
        bad = t[~np.isfinite(t) | (t < 0)][0]
        raise InvalidParameter("times", float(bad), "must be finite and >= 0 (censored runs: their limit)")
    return t, e


def kaplan_meier(times, completed) -> KaplanMeier:
    """The curve of runs with ``times`` (s: the completion time, or the censoring time where not
    ``completed``) (module docstring). A censoring at an event time counts as at risk at it."""
    t, e = _check(times, completed)
    event_times = np.unique(t[e])
    at_risk = np.array([np.sum(t >= u) for u in event_times], np.float64)
    events = np.array([np.sum((t == u) & e) for u in event_times], np.float64)
    survival = np.cumprod(1.0 - events / at_risk)
    with np.errstate(divide="ignore"):
        terms = np.where(at_risk > events, events / (at_risk * (at_risk - events)), np.inf)
    return KaplanMeier(event_times, survival, at_risk, events, np.cumsum(terms))


def survival_band(km: KaplanMeier, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """The pointwise log-log confidence band ``(lo, hi)`` of ``km.survival``."""
    z = _z(level)
    s = km.survival
    with np.errstate(divide="ignore", invalid="ignore"):
        log_s = np.log(s)
        half = z * np.sqrt(km.greenwood) / np.abs(log_s)
        lo, hi = s ** np.exp(half), s ** np.exp(-half)
    undefined = (s <= 0) | (s >= 1) | ~np.isfinite(half)
    lo = np.where(undefined, np.where(s >= 1, 1.0, 0.0), lo)
    hi = np.where(undefined, np.where(s <= 0, 0.0, 1.0), hi)
    return lo, hi


def _first_at_or_below(time: np.ndarray, curve: np.ndarray, p: float) -> float:
    hit = np.flatnonzero(curve <= p + 1e-12)
    return float(time[hit[0]]) if hit.size else float("inf")


def median(times, completed, level: float = 0.95) -> Estimate:
    """The Kaplan-Meier median completion time and its confidence interval (inf where undefined)."""
    km = kaplan_meier(times, completed)
    lo, hi = survival_band(km, level)
    return Estimate(
        _first_at_or_below(km.time, km.survival, 0.5),
        _first_at_or_below(km.time, lo, 0.5),
        _first_at_or_below(km.time, hi, 0.5),
    )


def restricted_mean(times, completed, tau: float, level: float = 0.95) -> Estimate:
    """The restricted mean ``int_0^tau S(t) dt`` (s) and its normal-approximation confidence interval."""
    if not (np.isfinite(tau) and tau > 0):
        raise InvalidParameter("tau", tau, "must be finite and > 0 (s)")
    km = kaplan_meier(times, completed)
    keep = km.time <= tau
    t, s = km.time[keep], km.survival[keep]
    edges = np.concatenate([[0.0], t, [tau]])
    heights = np.concatenate([[1.0], s])
    pieces = heights * np.diff(edges)  # S is constant between consecutive edges
    rmst = float(pieces.sum())
    tails = np.cumsum(pieces[::-1])[::-1][1:]  # A_j = int_{t_j}^tau S dt, for each event time kept
    d, n = km.events[keep], km.at_risk[keep]
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(n > d, tails**2 * d / (n * (n - d)), 0.0)
    half = _z(level) * float(np.sqrt(terms.sum()))
    return Estimate(rmst, rmst - half, rmst + half)
