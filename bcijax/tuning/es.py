"""Derivative-free tuning: evosax's CMA-ES over the bounded leaves of a sweep spec, each generation's
whole population evaluated as one batch of trials through the sweep runner.

A tuning spec is a sweep spec (:mod:`bcijax.sweeps.spec`) whose ``[vary]`` entries give bounds
(``lo``, ``hi``, ``log``) and which adds::

    [tune]
    method = "cmaes"             # or "gradient" (bcijax.tuning.gradient, filters only)
    minimize = "failed"          # or maximize = "metric": the per-point mean of a metric
    then = "time_capped_s"       # optional: a second metric, added with weight then_weight
    then_weight = 0.001
    constraints = [{metric = "wrong_goal", max = 0.05}]   # per-point means; penalty per unit excess
    penalty = 1000.0
    generations = 6
    population = 8
    reeval_trials = 64           # fresh-seed re-evaluation of each generation's best (default: trials)
    holdout_trials = 200         # the final start-vs-best comparison, on seeds never used before

The fitness of a point is ``s * mean(objective) + then_weight * mean(then) + penalty * sum(max(0,
mean(c) - max_c))`` (``s = -1`` to maximise), from the same trials for every candidate of a generation
(common random numbers: keys from the generation's seed). The search runs in the unit cube (log
leaves on a log scale), starting at the base document's values with step 0.25. A candidate that breaks
a parameter rule gets the worst fitness of its generation plus one. Each generation's best candidate
is re-evaluated on fresh seeds, and the incumbent is the best *re-evaluated* point, so a lucky draw
does not crown a point. Every evaluation is a sweep folder under ``OUT/evals/``: a killed tuning run
resumes (the search is deterministic, evaluations already committed are read back).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from bcijax import documents, paramfile
from bcijax.stats import mean_ci
from bcijax.sweeps import runner
from bcijax.sweeps import spec as specs

GENERATION, REEVALUATION, HOLDOUT = 0, 1, 2  # the random streams of a tuning run


def stream_seed(seed: int, stream: int, index: int = 0) -> int:
    """A uint32 seed for evaluation ``index`` of ``stream`` (generation, re-evaluation, hold-out) of a
    run seeded ``seed``: independent draws (NumPy's SeedSequence), so a re-evaluation and the hold-out
    never reuse a generation's trials, whatever the seed."""
    return int(np.random.SeedSequence([seed, stream, index]).generate_state(1)[0])


class Goal(NamedTuple):
    """The scalar a tuning run minimises, from per-point metric means."""

    metric: str
    sign: float  # +1 minimise, -1 maximise
    then: str | None
    then_weight: float
    constraints: tuple[tuple[str, float], ...]  # (metric, max)
    penalty: float

    def fitness(self, means: Mapping[str, np.ndarray]) -> np.ndarray:
        """:meth:`score` of the means plus ``penalty`` per unit of each constraint's excess."""
        f = self.score(means)
        for metric, bound in self.constraints:
            f = f + self.penalty * np.maximum(0.0, np.asarray(means[metric]) - bound)
        return f

    def score(self, values: Mapping[str, np.ndarray]) -> np.ndarray:
        """The objective without the constraints' penalty (per trial: a constraint bounds a mean)."""
        f = self.sign * np.asarray(values[self.metric], np.float64)
        if self.then:
            f = f + self.then_weight * np.asarray(values[self.then], np.float64)
        return f

    def describe(self, means: Mapping[str, np.ndarray], i: int) -> str:
        """Point ``i`` of ``means`` in words: the metric's mean, each constraint's value against its
        bound, and the penalty and fitness where a constraint is broken (the fitness is what CMA-ES
        ranks: the metric plus the penalty)."""
        value = lambda m: float(np.asarray(means[m], np.float64)[i])  # noqa: E731
        parts = [f"{self.metric} {value(self.metric):.4g}"]
        if self.then:
            parts.append(f"then {self.then} {value(self.then):.4g}")
        for metric, bound in self.constraints:
            parts.append(f"{metric} {value(metric):.4g} {'>' if value(metric) > bound else '<='} {bound:g}")
        point = {m: np.asarray(v)[i : i + 1] for m, v in means.items()}
        fit, score = float(self.fitness(point)[0]), float(self.score(point)[0])
        if fit > score:
            parts.append(f"infeasible: penalty {fit - score:.4g}, fitness {fit:.4g}")
        elif self.constraints:
            parts.append("feasible")
        return ", ".join(parts)

    def feasible(self, means: Mapping[str, np.ndarray]) -> np.ndarray:
        ok = np.ones(np.shape(means[self.metric]), bool)
        for metric, bound in self.constraints:
            ok &= np.asarray(means[metric]) <= bound
        return ok


class Settings(NamedTuple):
    goal: Goal
    generations: int
    population: int
    reeval_trials: int
    holdout_trials: int


_TUNE_KEYS = (
    "method",
    "minimize",
    "maximize",
    "then",
    "then_weight",
    "constraints",
    "penalty",
    "generations",
    "population",
    "reeval_trials",
    "holdout_trials",
    "steps",
    "learning_rate",
    "temperature",
)


def settings(spec: specs.Spec, metrics: list[str]) -> Settings:
    """Validate the ``[tune]`` table of a CMA-ES spec (named errors: file, key, value, rule)."""
    t, file = spec.tune, spec.file

    def err(key, value, rule):
        return paramfile.ParamFileError(file, f"tune.{key}", value, rule)

    for key in t:
        if key not in _TUNE_KEYS:
            raise err(key, t[key], f"unknown key (valid keys: {', '.join(_TUNE_KEYS)})")
    if ("minimize" in t) == ("maximize" in t):
        raise err("minimize", t.get("minimize"), "give exactly one of minimize = METRIC or maximize = METRIC")
    metric = t.get("minimize", t.get("maximize"))

    def known(key, name):
        if name not in metrics:
            raise err(key, name, f"not a metric of {spec.objective!r} ({', '.join(metrics)})")
        return name

    def number(key, value, lo=None):
        ok = isinstance(value, int | float) and not isinstance(value, bool) and np.isfinite(value)
        if not ok or (lo is not None and value < lo):
            raise err(key, value, "must be a finite number" + ("" if lo is None else f" >= {lo:g}"))
        return float(value)

    known("minimize" if "minimize" in t else "maximize", metric)
    then = known("then", t["then"]) if "then" in t else None
    constraints = []
    if not isinstance(t.get("constraints", []), list):
        raise err("constraints", t["constraints"], "must be an array of {metric = NAME, max = NUMBER}")
    for i, c in enumerate(t.get("constraints", [])):
        if not isinstance(c, Mapping) or set(c) != {"metric", "max"}:
            raise err(f"constraints[{i}]", c, "must be {metric = NAME, max = NUMBER}")
        constraints.append(
            (known(f"constraints[{i}].metric", c["metric"]), number(f"constraints[{i}].max", c["max"]))
        )

    def count(key, default, lo=1):
        v = t.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise err(key, v, f"must be an integer >= {lo}")
        return v

    for v in spec.vary:
        if v.lo is None:
            raise paramfile.ParamFileError(file, f"vary.{v.path}", v.values, "tuning needs bounds: lo and hi")
    if not spec.vary:
        raise paramfile.ParamFileError(file, "vary", {}, "name at least one leaf to tune, with lo and hi")
    goal = Goal(
        metric,
        1.0 if "minimize" in t else -1.0,
        then,
        number("then_weight", t.get("then_weight", 1e-3), 0.0),
        tuple(constraints),
        number("penalty", t.get("penalty", 1000.0), 0.0),
    )
    return Settings(
        goal,
        count("generations", 6),
        count("population", 8, 2),
        count("reeval_trials", spec.trials),
        count("holdout_trials", 200),
    )


def _to_unit(spec: specs.Spec, values: np.ndarray) -> np.ndarray:
    out = []
    for v, x in zip(spec.vary, values, strict=True):
        lo, hi, x = (np.log(a) for a in (v.lo, v.hi, x)) if v.log else (v.lo, v.hi, x)
        out.append((x - lo) / (hi - lo))
    return np.clip(np.asarray(out), 0.0, 1.0)


def _from_unit(spec: specs.Spec, unit: np.ndarray) -> np.ndarray:
    unit = np.clip(unit, 0.0, 1.0)
    cols = []
    for j, v in enumerate(spec.vary):
        lo, hi = (np.log(v.lo), np.log(v.hi)) if v.log else (v.lo, v.hi)
        x = lo + unit[..., j] * (hi - lo)
        cols.append(np.exp(x) if v.log else x)
    return np.stack(cols, axis=-1)


def base_values(spec: specs.Spec) -> np.ndarray:
    """(V,) the base document's values of the tuned leaves."""
    mapping = documents.to_mapping(spec.base)
    return np.asarray([float(documents.get_leaf(mapping, v.path)) for v in spec.vary])


def evaluate(
    spec: specs.Spec, pts: np.ndarray, trials: int, seed: int, out: Path, executor
) -> tuple[dict[str, np.ndarray], pd.DataFrame, np.ndarray]:
    """Per-point metric means of ``pts`` (P, V) (NaN where ``ok`` is False: the point breaks a parameter
    rule), the per-trial table, ``ok`` and the number of chunks found committed; ``trials`` trials each
    from ``seed``, stored as a resumable sweep folder ``out``."""
    ok = np.ones(len(pts), bool)
    docs = []
    for i, row in enumerate(pts):
        try:
            docs.extend(specs.point_documents(spec, row[None]))
        except paramfile.ParamFileError:
            ok[i] = False
    if not ok.any():  # no point to run: every candidate breaks a parameter rule
        return {}, pd.DataFrame(), ok, 0
    sub = spec._replace(trials=trials, seed=seed, design="list")
    good = pts[ok]
    p = runner.plan_points(sub, good, docs)
    raw, resumed = runner.execute(p, out, executor, progress=False)
    trials, table = runner.tables(p, raw)
    means = {m: np.full(len(pts), np.nan) for m in table.columns if not m.endswith((".lo", ".hi"))}
    for m in means:
        means[m][ok] = table[m].to_numpy()
    trials["point"] = np.flatnonzero(ok)[trials.point.to_numpy()]  # numbered as in pts
    return means, trials, ok, resumed


class Search:
    """CMA-ES (evosax) in the unit cube of ``spec``'s bounded leaves (log leaves on a log scale), from
    ``start`` with step ``std_init``, keyed by ``spec.seed``: :meth:`ask` a generation's points,
    :meth:`tell` their fitness (lower is better). ``bcijax tune`` and :mod:`bcijax.tuning.calibrate`
    search with it."""

    def __init__(self, spec: specs.Spec, start: np.ndarray, population: int, std_init: float = 0.25):
        from evosax.algorithms import CMA_ES

        self.spec = spec
        self._es = CMA_ES(population_size=population, solution=jnp.zeros(len(spec.vary)))
        self._params = self._es.default_params.replace(std_init=std_init)
        self._key = jax.random.PRNGKey(spec.seed)
        self._state = self._es.init(self._key, jnp.asarray(_to_unit(spec, start)), self._params)
        self._unit = self._k_tell = None

    def ask(self) -> np.ndarray:
        """(P, V) the next generation's points, in the leaves' own units."""
        self._key, k_ask, self._k_tell = jax.random.split(self._key, 3)
        self._unit, self._state = self._es.ask(k_ask, self._state, self._params)
        return _from_unit(self.spec, np.asarray(self._unit, np.float64))

    def tell(self, fitness: np.ndarray) -> None:
        """The fitness of the points :meth:`ask` gave last."""
        f = jnp.asarray(fitness, jnp.float32)
        self._state, _ = self._es.tell(self._k_tell, self._unit, f, self._state, self._params)


def generation_line(
    tag: str, g: int, generations: int, best: str, incumbent: str, trials: int, spec, x
) -> str:
    """The progress line of generation ``g`` (0-based): the best candidate (``best``, in words), the
    incumbent's on ``trials`` fresh trials (``incumbent``) and the incumbent's values ``x``."""
    values = ", ".join(f"{v.path} = {x[j]:.4g}" for j, v in enumerate(spec.vary))
    return (
        f"[{tag}] generation {g + 1}/{generations}: best candidate {best}; incumbent {incumbent} "
        f"on {trials} fresh trials ({values})"
    )


class TuneResult(NamedTuple):
    out: Path
    best: documents.Document
    history: pd.DataFrame
    holdout: pd.DataFrame
    summary: str
    resumed_chunks: int = 0  # evaluation chunks read back from an earlier, interrupted run


def tune_cmaes(spec: specs.Spec, out: Path, executor=None, progress: bool = True) -> TuneResult:
    """Run CMA-ES on ``spec`` (see the module docstring); writes history, holdout, best.toml, figure;
    prints one line per generation (``progress``)."""
    out = Path(out)
    metrics = list(runner.metric_names(spec.objective, spec.base))
    s = settings(spec, metrics)
    start = base_values(spec)
    search = Search(spec, start, s.population)
    rows, incumbent, incumbent_fit, resumed = [], start, np.nan, 0
    for g in range(s.generations):
        pts = search.ask()
        means, _, ok, n = evaluate(
            spec,
            pts,
            spec.trials,
            stream_seed(spec.seed, GENERATION, g),
            out / "evals" / f"gen{g:03d}",
            executor,
        )
        resumed += n
        means = means or {m: np.full(len(pts), np.nan) for m in metrics}
        fit = s.goal.fitness(means)
        worst = np.nanmax(np.where(ok, fit, -np.inf)) if ok.any() else 0.0
        fit = np.where(ok & np.isfinite(fit), fit, worst + 1.0)
        search.tell(fit)
        for i in range(len(pts)):
            row = {
                "generation": g,
                "kind": "candidate",
                "candidate": i,
                "valid": bool(ok[i]),
                "fitness": fit[i],
            }
            row.update({v.path: pts[i, j] for j, v in enumerate(spec.vary)})
            row.update({m: means[m][i] for m in metrics})
            rows.append(row)
        best = int(np.argmin(fit))
        check_pts = np.stack([pts[best], incumbent])
        re_seed = stream_seed(spec.seed, REEVALUATION, g)
        re_means, _, re_ok, n = evaluate(
            spec, check_pts, s.reeval_trials, re_seed, out / "evals" / f"reeval{g:03d}", executor
        )
        resumed += n
        re_fit = np.where(re_ok, s.goal.fitness(re_means) if re_means else np.inf, np.inf)
        # the incumbent (the start before any generation) changes only when beaten on the same fresh trials
        kept = 0 if re_fit[0] < re_fit[1] else 1
        if kept == 0:
            incumbent = pts[best]
        incumbent_fit = re_fit[kept]
        row = {"generation": g, "kind": "incumbent", "candidate": -1, "valid": True, "fitness": incumbent_fit}
        row.update({v.path: incumbent[j] for j, v in enumerate(spec.vary)})
        rows.append(row)
        if progress:
            said = s.goal.describe(re_means, kept) if re_means and re_ok[kept] else "not valid"
            line = generation_line(
                "tune", g, s.generations, s.goal.describe(means, best), said, s.reeval_trials, spec, incumbent
            )
            print(line, flush=True)
    history = pd.DataFrame(rows)
    result = _finish(spec, s, out, executor, start, incumbent, history, metrics)
    return result._replace(resumed_chunks=resumed + result.resumed_chunks)


def _finish(spec, s: Settings, out: Path, executor, start, best, history, metrics) -> TuneResult:
    """Held-out start vs best on fresh seeds, the exported file, the tables and the figure."""
    pts = np.stack([start, best])
    _, trials, _, resumed = evaluate(
        spec, pts, s.holdout_trials, stream_seed(spec.seed, HOLDOUT), out / "evals" / "holdout", executor
    )
    rows = []
    score = {}  # per trial: the objective without the constraints' penalty (a penalty is on means)
    for name, index in (("start", 0), ("tuned", 1)):
        group = trials[trials.point == index].sort_values("trial")
        score[index] = s.goal.score({m: group[m].to_numpy() for m in metrics})
        row: dict[str, object] = {"point": name}
        row.update({v.path: pts[index, j] for j, v in enumerate(spec.vary)})
        means = {m: group[m].to_numpy().mean() for m in metrics}
        ci = mean_ci(score[index])
        row.update({"fitness": float(s.goal.fitness(means)), "feasible": bool(s.goal.feasible(means))})
        row.update({"score": ci.mean, "score.lo": ci.lo, "score.hi": ci.hi, "n": len(group)})
        for m in metrics:
            c = mean_ci(group[m].to_numpy())
            row.update({m: c.mean, f"{m}.lo": c.lo, f"{m}.hi": c.hi})
        rows.append(row)
    # the same trial keys for both points (common random numbers): the paired difference per trial
    diff = mean_ci(score[0] - score[1])
    rows.append({"point": "start - tuned", "score": diff.mean, "score.lo": diff.lo, "score.hi": diff.hi})
    holdout = pd.DataFrame(rows)
    best_doc = specs.point_documents(spec, best[None])[0]
    documents.save(
        best_doc,
        out / "best.toml",
        header=f"tuned by bcijax tune ({spec.file}): "
        + ", ".join(f"{v.path} = {best[j]:.6g}" for j, v in enumerate(spec.vary)),
    )
    history.to_parquet(out / "history.parquet", index=False)
    holdout.to_parquet(out / "holdout.parquet", index=False)
    _plot(history, holdout, s.goal, out / "convergence.png")
    h = holdout.set_index("point")
    summary = (
        f"{s.goal.metric}: start {h.loc['start', s.goal.metric]:.4g} "
        f"[{h.loc['start', s.goal.metric + '.lo']:.4g}, {h.loc['start', s.goal.metric + '.hi']:.4g}], tuned "
        f"{h.loc['tuned', s.goal.metric]:.4g} [{h.loc['tuned', s.goal.metric + '.lo']:.4g}, "
        f"{h.loc['tuned', s.goal.metric + '.hi']:.4g}] on {s.holdout_trials} fresh trials each; "
        + f"paired gain (start - tuned, > 0: tuned better) {diff.mean:.4g} [{diff.lo:.4g}, {diff.hi:.4g}]"
        + "".join(f"; {m} {h.loc['start', m]:.3g} -> {h.loc['tuned', m]:.3g}" for m, _ in s.goal.constraints)
        + f"; feasible: start {h.loc['start', 'feasible']}, tuned {h.loc['tuned', 'feasible']}"
        + "; best: "
        + ", ".join(f"{v.path} = {best[j]:.4g}" for j, v in enumerate(spec.vary))
        + f"; wrote {out}/best.toml"
    )
    return TuneResult(out, best_doc, history, holdout, summary, resumed)


def _plot(history: pd.DataFrame, holdout: pd.DataFrame, goal: Goal, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.2))
    cand = history[history.kind == "candidate"]
    inc = history[history.kind == "incumbent"]
    ax1.plot(cand.generation, cand.fitness, ".", color="0.6", label="candidates")
    ax1.plot(cand.groupby("generation").fitness.min(), "o-", label="generation best")
    ax1.plot(inc.generation, inc.fitness, "s-", label="incumbent (re-evaluated)")
    ax1.set(xlabel="generation", ylabel="fitness (lower is better)")
    ax1.legend(fontsize=7)
    pair = holdout[holdout.point.isin(["start", "tuned"])]
    x = np.arange(len(pair))
    err = [pair.score - pair["score.lo"], pair["score.hi"] - pair.score]
    ax2.bar(x, pair.score, yerr=err, capsize=4, color=["0.6", "tab:blue"])
    ax2.set_xticks(x, pair.point)
    ax2.set(ylabel="held-out objective (95% CI)", title=f"goal: {goal.metric}", xlabel="")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
