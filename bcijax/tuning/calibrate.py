"""Calibration: fit a simulated user to a seed's reported statistics, then predict what it did not see.

The seed's tables report a few statistics over small samples (10 runs, 4 targets). A calibration
states them as :data:`Observed` components, each with the seed's sample size:

- :class:`Proportion`: ``k`` of ``n`` seed units had the event (a failed run, a reached target); the
  model's probability is the per-trial mean of a boolean metric;
- :class:`Sample`: ``n`` seed values of a metric with their mean and standard deviation (ddof 1),
  the model's distribution is that metric over the trials where ``where`` holds (e.g. the completion
  time of the completed runs).

The fit minimises a *synthetic likelihood* (Wood 2010): the negative log-likelihood of the seed's
statistics if they had been computed from ``n`` draws of the simulated distribution,

- a proportion: ``-log Binomial(k; n, p)``, ``p = (events + 1/2) / (N + 1)`` over the ``N`` simulated
  trials (so that 0 of N is not probability 0);
- a sample mean: ``-log Normal(mean; mu, sigma^2 / n + sigma^2 / N)`` (the seed's sampling error plus
  the simulation's);
- a sample spread (``n >= 2``): ``-log`` of the density of ``std^2`` when ``(n - 1) std^2 / sigma^2`` is
  chi-square with ``n - 1`` degrees of freedom;

where ``mu``, ``sigma`` and ``N`` are the simulated metric's mean, standard deviation and count. With
fewer than :data:`MIN_VALUES` simulated values the seed's standard deviation stands in for ``sigma``
and the spread term is left out (so that a search far from the data still sees which way the mean
lies); with none, a sample component costs :data:`MISSING` (far worse than any fit).

:func:`fit` runs CMA-ES (evosax) on a tuning spec (:mod:`bcijax.sweeps.spec`: the objective, the base
document and the free leaves with their bounds) exactly as ``bcijax tune`` does: the same unit-cube
search, the same evaluations through the sweep runner (resumable folders under ``OUT/evals/``),
common random numbers within a generation, and each generation's best re-evaluated on fresh trials
against the incumbent. Every evaluated point's simulated statistics are kept, so that

- :func:`bootstrap` refits to resampled seed statistics (the seed's small samples drawn again) by
  choosing, for each replicate, the evaluated point of least NLL: no new simulation, and the spread of
  the fitted values includes the simulation's noise;
- :func:`profile` gives, per free leaf, the least NLL over the evaluated points in bins of that
  leaf: a lower envelope that shows which leaves the seed's statistics pin down (a diagnostic, not an
  interval: see its docstring).

:func:`predict` runs the fitted point on another condition (a spec with another base document: the
other filter, the other targets) on fresh trials, and :func:`prediction_intervals` says where the
seed's statistic of that condition would fall with 95% probability if the prediction were right,
given the seed's sample size.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy import stats as sps

from bcijax.errors import InvalidParameter
from bcijax.sweeps import spec as specs
from bcijax.tuning import es

#: NLL of a sample component with too few simulated values to estimate its distribution.
MISSING = 1000.0
#: Simulated values a sample component needs to estimate its spread.
MIN_VALUES = 3
#: chi2(1) 95% quantile / 2: a profile within this of its minimum marks the leaf's plausible values.
PROFILE_THRESHOLD = 0.5 * float(sps.chi2.ppf(0.95, 1))
PREDICTION = 3  # the random stream of predictions (es.GENERATION, REEVALUATION, HOLDOUT are 0-2)


class Proportion(NamedTuple):
    """``k`` of ``n`` seed units had the event; the model's probability is the mean of ``metric``."""

    name: str
    metric: str
    k: int
    n: int


class Sample(NamedTuple):
    """``n`` seed values with ``mean`` and ``std`` (ddof 1); the model's values are ``metric`` over the
    trials where the boolean metric ``where`` is true (``"~name"``: where it is false; every trial if
    None). Non-finite values are left out."""

    name: str
    metric: str
    mean: float
    std: float
    n: int
    where: str | None = None


Component = Proportion | Sample
Observed = tuple[Component, ...]


def check_observed(observed: Sequence[Component]) -> Observed:
    """``observed`` validated: named errors for an empty set, repeated names, bad counts or spreads."""
    if not observed:
        raise InvalidParameter("observed", observed, "must name at least one statistic")
    names = [c.name for c in observed]
    if len(set(names)) != len(names):
        raise InvalidParameter("observed", names, "component names must be unique")
    for c in observed:
        if isinstance(c, Proportion):
            if not (isinstance(c.n, int | np.integer) and c.n >= 1 and 0 <= c.k <= c.n):
                raise InvalidParameter(f"{c.name}.k", (c.k, c.n), "must satisfy 0 <= k <= n, n >= 1")
        elif isinstance(c, Sample):
            if not (isinstance(c.n, int | np.integer) and c.n >= 1):
                raise InvalidParameter(f"{c.name}.n", c.n, "must be an integer >= 1")
            if not np.isfinite(c.mean):
                raise InvalidParameter(f"{c.name}.mean", c.mean, "must be finite")
            if c.n >= 2 and not (np.isfinite(c.std) and c.std > 0):
                raise InvalidParameter(f"{c.name}.std", c.std, "must be finite and > 0 for n >= 2")
        else:
            raise InvalidParameter("observed", c, "components must be Proportion or Sample")
    return tuple(observed)


def summary(component: Component, trials: pd.DataFrame) -> dict[str, float]:
    """The simulated statistics one component needs, from one point's trials: ``events``, ``N`` for a
    proportion; ``mu``, ``sigma``, ``N`` for a sample."""
    v = np.asarray(trials[component.metric], np.float64)
    if isinstance(component, Proportion):
        return {"events": float(np.sum(v)), "N": float(len(v))}
    if component.where is not None:
        negate = component.where.startswith("~")
        mask = np.asarray(trials[component.where.removeprefix("~")], bool)
        v = v[~mask if negate else mask]
    v = v[np.isfinite(v)]
    mu = float(v.mean()) if len(v) else np.nan
    return {"mu": mu, "sigma": float(v.std(ddof=1)) if len(v) >= 2 else np.nan, "N": float(len(v))}


def component_nll(component: Component, s: dict) -> float | np.ndarray:
    """The component's synthetic NLL from its simulated statistics ``s`` (:func:`summary`): scalars, or
    arrays of one shape (one value per evaluated point, as :func:`nll_of_rows` passes them)."""
    if isinstance(component, Proportion):
        p = (np.asarray(s["events"], np.float64) + 0.5) / (np.asarray(s["N"], np.float64) + 1.0)
        return _scalar(-sps.binom.logpmf(component.k, component.n, p))
    mu, raw_sigma, N = (np.asarray(s[k], np.float64) for k in ("mu", "sigma", "N"))
    n = component.n
    spread = (N >= MIN_VALUES) & np.isfinite(raw_sigma)
    with np.errstate(invalid="ignore", divide="ignore"):
        # too few simulated values to estimate the spread: the seed's own spread stands in (no spread term)
        sigma = np.where(spread, raw_sigma, component.std)
        missing = (N < 1) | ~np.isfinite(sigma) | ~np.isfinite(mu)
        sigma = np.maximum(sigma, 1e-9 * np.maximum(1.0, np.abs(mu)))  # a degenerate simulation
        var_mean = sigma**2 / n + sigma**2 / N
        nll = 0.5 * np.log(2 * np.pi * var_mean) + (component.mean - mu) ** 2 / (2 * var_mean)
        if n >= 2:
            x = (n - 1) * component.std**2 / sigma**2
            nll = nll - np.where(spread, sps.chi2.logpdf(x, n - 1) + np.log((n - 1) / sigma**2), 0.0)
    return _scalar(np.where(missing, MISSING, nll))


def _scalar(x: np.ndarray) -> float | np.ndarray:
    return float(x) if np.ndim(x) == 0 else x


def point_nll(observed: Observed, trials: pd.DataFrame) -> tuple[float, dict[str, float]]:
    """Total NLL of one point, and its statistics (``NAME.events``, ``NAME.mu``, ...) and per-component
    NLL (``NAME.nll``) as one flat row."""
    row, total = {}, 0.0
    for c in observed:
        s = summary(c, trials)
        nll = component_nll(c, s)
        total += nll
        row.update({f"{c.name}.{k}": v for k, v in s.items()})
        row[f"{c.name}.nll"] = nll
    return total, row


def nll_of_rows(observed: Observed, rows: pd.DataFrame) -> np.ndarray:
    """NLL of ``observed`` at every evaluated point of ``rows`` (a fit's history) from the stored
    statistics, all rows at once: a new seed sample scored without simulating again."""
    out = np.zeros(len(rows))
    for c in observed:
        keys = ("events", "N") if isinstance(c, Proportion) else ("mu", "sigma", "N")
        out += component_nll(c, {k: rows[f"{c.name}.{k}"].to_numpy(np.float64) for k in keys})
    return out


class Calibration(NamedTuple):
    """A fit: the spec, the seed's statistics, the best point (the re-evaluated incumbent) and every
    evaluated point (``history``: ``kind`` candidate or reevaluation, the free leaves, ``nll``, the
    statistics and per-component NLLs of :func:`point_nll`)."""

    spec: specs.Spec
    observed: Observed
    best: np.ndarray  # (V,) the free leaves' fitted values, in spec.vary order
    best_nll: float  # on the last re-evaluation's fresh trials
    history: pd.DataFrame
    out: Path

    @property
    def paths(self) -> list[str]:
        return [v.path for v in self.spec.vary]

    def best_document(self):
        """The base document with the fitted values."""
        return specs.point_documents(self.spec, self.best[None])[0]


def _evaluated(spec, observed, pts, trials, seed, out, executor):
    _, table, ok, _ = es.evaluate(spec, pts, trials, seed, out, executor)
    nll = np.full(len(pts), np.inf)
    rows = [{} for _ in pts]
    for i in np.flatnonzero(ok):
        nll[i], rows[i] = point_nll(observed, table[table.point == i])
    return nll, rows, ok


def fit(
    spec: specs.Spec,
    observed: Sequence[Component],
    out: Path,
    generations: int = 6,
    population: int = 8,
    reeval_trials: int | None = None,
    executor=None,
    progress: bool = True,
    std_init: float = 0.25,
) -> Calibration:
    """CMA-ES on the synthetic NLL of ``observed`` over ``spec.vary`` (module docstring), ``spec.trials``
    trials per candidate from ``spec.seed``, each generation's best re-evaluated on ``reeval_trials``
    fresh trials (default ``spec.trials``) against the incumbent (the start before the first)."""
    observed = check_observed(observed)
    if not spec.vary or any(v.lo is None for v in spec.vary):
        raise InvalidParameter("vary", [v.path for v in spec.vary], "name free leaves with lo and hi")
    for name, value, least in (("generations", generations, 1), ("population", population, 2)):
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise InvalidParameter(name, value, f"must be an integer >= {least}")
    reeval_trials = spec.trials if reeval_trials is None else reeval_trials
    out = Path(out)
    start = es.base_values(spec)
    search = es.Search(spec, start, population, std_init)
    rows, incumbent, incumbent_nll = [], start, np.inf

    def record(g, kind, i, pt, nll, stats):
        rows.append(
            {
                "generation": g,
                "kind": kind,
                "candidate": i,
                **{v.path: pt[j] for j, v in enumerate(spec.vary)},
                "nll": nll,
                **stats,
            }
        )

    for g in range(generations):
        pts = search.ask()
        seed = es.stream_seed(spec.seed, es.GENERATION, g)
        nll, stats, ok = _evaluated(
            spec, observed, pts, spec.trials, seed, out / "evals" / f"gen{g:03d}", executor
        )
        worst = np.max(nll[ok]) if ok.any() else 0.0
        fitness = np.where(ok, nll, worst + 1.0)
        search.tell(fitness)
        for i in range(len(pts)):
            if ok[i]:
                record(g, "candidate", i, pts[i], nll[i], stats[i])
        best = int(np.argmin(fitness))
        pair = np.stack([pts[best], incumbent])
        seed = es.stream_seed(spec.seed, es.REEVALUATION, g)
        re_nll, re_stats, re_ok = _evaluated(
            spec, observed, pair, reeval_trials, seed, out / "evals" / f"reeval{g:03d}", executor
        )
        for i in np.flatnonzero(re_ok):
            record(g, "reevaluation", i, pair[i], re_nll[i], re_stats[i])
        if re_nll[0] < re_nll[1]:
            incumbent = pts[best]
        incumbent_nll = float(min(re_nll[0], re_nll[1]))
        if progress:
            line = es.generation_line(
                "calibrate",
                g,
                generations,
                f"NLL {nll[best]:.4g}",
                f"NLL {incumbent_nll:.4g}",
                reeval_trials,
                spec,
                incumbent,
            )
            print(line, flush=True)
    history = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    history.to_parquet(out / "history.parquet", index=False)
    return Calibration(spec, observed, np.asarray(incumbent, np.float64), incumbent_nll, history, out)


def bootstrap(
    cal: Calibration, draw: Callable[[np.random.Generator], Observed], replicates: int = 200, seed: int = 0
) -> pd.DataFrame:
    """Refit to ``replicates`` seed samples drawn by ``draw(rng)`` (the seed's runs resampled, or a
    parametric draw of its statistics): for each, the evaluated point of ``cal.history`` with the
    least NLL. One row per replicate: the free leaves' values and the NLL."""
    rng = np.random.default_rng(seed)
    rows = cal.history
    values = rows[cal.paths].to_numpy()
    out = []
    for b in range(replicates):
        obs = check_observed(draw(rng))
        nll = nll_of_rows(obs, rows)
        i = int(np.argmin(nll))
        out.append({"replicate": b, **dict(zip(cal.paths, values[i], strict=True)), "nll": nll[i]})
    return pd.DataFrame(out)


def profile(cal: Calibration, bins: int = 8) -> pd.DataFrame:
    """Per free leaf, the lower envelope of the NLL over the evaluated points: the least NLL among the
    points in each of ``bins`` equal bins of the leaf's range (log bins for a log leaf; NaN for an empty
    bin), and whether it comes within :data:`PROFILE_THRESHOLD` of the overall minimum.

    A diagnostic of identifiability, not a confidence interval: a flat envelope says the seed's
    statistics do not pin the leaf. Each bin's value is a minimum over noisy evaluations, so bins the
    search visited often are biased low and the within-threshold region is too narrow; the bootstrap
    (:func:`bootstrap`) gives the intervals."""
    h = cal.history
    nll = h.nll.to_numpy()
    rows = []
    for v in cal.spec.vary:
        x = h[v.path].to_numpy()
        span = (np.log(v.lo), np.log(v.hi)) if v.log else (v.lo, v.hi)
        t = ((np.log(x) if v.log else x) - span[0]) / (span[1] - span[0])
        b = np.clip((t * bins).astype(int), 0, bins - 1)
        centres = span[0] + (np.arange(bins) + 0.5) / bins * (span[1] - span[0])
        low = np.array([nll[b == k].min() if (b == k).any() else np.nan for k in range(bins)])
        best = np.nanmin(low)
        for k in range(bins):
            rows.append(
                {
                    "leaf": v.path,
                    "value": float(np.exp(centres[k]) if v.log else centres[k]),
                    "min_nll": low[k],
                    "points": int((b == k).sum()),
                    "within": bool(np.isfinite(low[k]) and low[k] <= best + PROFILE_THRESHOLD),
                }
            )
    return pd.DataFrame(rows)


def predict(
    spec: specs.Spec, values: np.ndarray, trials: int, seed: int, out: Path, executor=None
) -> pd.DataFrame:
    """The per-trial table of the point ``values`` (the free leaves of ``spec.vary``) under ``spec``'s
    base document (another condition) on ``trials`` fresh trials (stream :data:`PREDICTION`)."""
    _, table, ok, _ = es.evaluate(
        spec,
        np.asarray(values, np.float64)[None],
        trials,
        es.stream_seed(seed, PREDICTION),
        Path(out),
        executor,
    )
    if not ok[0]:
        raise InvalidParameter("values", list(values), f"break a parameter rule of {spec.file}")
    return table


class Interval(NamedTuple):
    """Where the seed's statistic would fall with 95% probability under the model, and whether it did."""

    name: str
    statistic: str  # "k", "mean" or "std"
    seed: float
    model: float  # the model's value of the statistic (expected k, mu, sigma)
    lo: float
    hi: float

    @property
    def inside(self) -> bool:
        return bool(self.lo <= self.seed <= self.hi)


def prediction_intervals(
    observed: Sequence[Component], trials: pd.DataFrame, level: float = 0.95
) -> list[Interval]:
    """For each component, the central ``level`` interval of the seed's statistic had it been computed
    from the seed's ``n`` units drawn from the simulated trials: a binomial count; a mean with the
    seed's and the simulation's sampling error; a standard deviation from the chi-square law."""
    a = (1 - level) / 2
    out = []
    for c in check_observed(observed):
        s = summary(c, trials)
        if isinstance(c, Proportion):
            p = s["events"] / max(s["N"], 1.0)
            out.append(
                Interval(
                    c.name,
                    "k",
                    c.k,
                    c.n * p,
                    float(sps.binom.ppf(a, c.n, p)),
                    float(sps.binom.ppf(1 - a, c.n, p)),
                )
            )
            continue
        mu, sigma, N = s["mu"], s["sigma"], s["N"]
        half = float(sps.norm.ppf(1 - a)) * np.sqrt(sigma**2 / c.n + sigma**2 / max(N, 1.0))
        out.append(Interval(c.name, "mean", c.mean, mu, mu - half, mu + half))
        if c.n >= 2:
            q = sps.chi2.ppf([a, 1 - a], c.n - 1) / (c.n - 1)
            out.append(Interval(c.name, "std", c.std, sigma, sigma * np.sqrt(q[0]), sigma * np.sqrt(q[1])))
    return out


def intervals_table(intervals: Sequence[Interval]) -> pd.DataFrame:
    """One row per :class:`Interval`, with ``inside``."""
    return pd.DataFrame([{**i._asdict(), "inside": i.inside} for i in intervals])
