"""``bcijax tune SPEC``: dispatch a tuning spec to its method and write its outputs.

- ``method = "cmaes"`` (default): :func:`bcijax.tuning.es.tune_cmaes`, any objective;
- ``method = "gradient"``: :func:`bcijax.tuning.gradient.tune_gradient`, the ``filter-stats``
  objective's cascade leaves, Adam on the sigmoid-relaxed objective (``steps``, ``learning_rate``,
  ``temperature = [T0, T1]``, ``trials``, ``holdout_trials`` in ``[tune]``).

Both write ``history.parquet``, ``convergence.png``, ``holdout.parquet`` (start against tuned on fresh
seeds, with 95% CIs) and ``best.toml`` (a parameter file that ``bcijax params check`` accepts).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from bcijax import documents, paramfile
from bcijax.sweeps import spec as specs
from bcijax.tuning import es


def _gradient(spec: specs.Spec, out: Path) -> es.TuneResult:
    from bcijax.tuning import gradient

    t, file = spec.tune, spec.file
    if spec.objective != "filter-stats":
        raise paramfile.ParamFileError(
            file, "tune.method", "gradient", "gradient tuning takes the filter-stats objective"
        )
    allowed = {"method", "steps", "learning_rate", "temperature", "holdout_trials"}
    for key in t:
        if key not in allowed:
            raise paramfile.ParamFileError(
                file, f"tune.{key}", t[key], f"not a gradient-tuning key ({sorted(allowed)})"
            )

    def err(key, value, rule):
        return paramfile.ParamFileError(file, key, value, rule)

    def positive(key, value, integer=False):
        kind = int if integer else int | float
        if isinstance(value, bool) or not isinstance(value, kind) or not np.isfinite(value) or value <= 0:
            raise err(f"tune.{key}", value, f"must be a positive {'integer' if integer else 'number'}")
        return value

    temperature = t.get("temperature", [0.05, 0.005])
    if not (isinstance(temperature, list) and len(temperature) == 2):
        raise err("tune.temperature", temperature, "must be [T0, T1], both > 0")
    for x in temperature:
        positive("temperature", x)
    if not spec.vary:
        raise err("vary", {}, "name at least one cascade leaf to tune, with lo and hi")
    for v in spec.vary:
        if v.lo is None:
            raise err(f"vary.{v.path}", v.values, "tuning needs bounds: lo and hi")
    paths = [v.path for v in spec.vary]
    bounds = {v.path: (v.lo, v.hi) for v in spec.vary}
    steps = positive("steps", t.get("steps", 60), integer=True)
    learning_rate = positive("learning_rate", t.get("learning_rate", 0.05))
    holdout = positive("holdout_trials", t.get("holdout_trials", spec.trials), integer=True)
    r = gradient.tune_gradient(
        spec.base,
        paths,
        bounds,
        steps=steps,
        trials=spec.trials,
        seed=spec.seed,
        learning_rate=float(learning_rate),
        temperature=(float(temperature[0]), float(temperature[1])),
        heldout_trials=holdout,
    )
    out.mkdir(parents=True, exist_ok=True)
    r.history.to_parquet(out / "history.parquet", index=False)
    best_values = r.history.iloc[r.best_step]
    holdout = pd.DataFrame(
        [
            {
                "point": "start",
                "J": r.start_heldout.mean,
                "J.lo": r.start_heldout.lo,
                "J.hi": r.start_heldout.hi,
            },
            {
                "point": "tuned",
                "J": r.tuned_heldout.mean,
                "J.lo": r.tuned_heldout.lo,
                "J.hi": r.tuned_heldout.hi,
            },
            {
                "point": "start - tuned",
                "J": r.improvement_heldout.mean,
                "J.lo": r.improvement_heldout.lo,
                "J.hi": r.improvement_heldout.hi,
            },
        ]
    )
    holdout.to_parquet(out / "holdout.parquet", index=False)
    header = "tuned by bcijax tune (gradient): " + ", ".join(f"{p} = {best_values[p]:.6g}" for p in paths)
    documents.save(r.best, out / "best.toml", header=header)
    _plot_gradient(r.history, out / "convergence.png")
    summary = (
        f"exact J (lower is better) on fresh trials: start {r.start_heldout.mean:.4g} "
        f"[{r.start_heldout.lo:.4g}, {r.start_heldout.hi:.4g}], tuned {r.tuned_heldout.mean:.4g} "
        f"[{r.tuned_heldout.lo:.4g}, {r.tuned_heldout.hi:.4g}]; best: "
        + ", ".join(f"{p} = {best_values[p]:.4g}" for p in paths)
        + f"; wrote {out}/best.toml"
    )
    return es.TuneResult(out, r.best, r.history, holdout, summary)


def _plot_gradient(history: pd.DataFrame, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(history.step, history.relaxed, label="relaxed J (annealed)")
    exact = history.dropna(subset=["exact"])
    ax.plot(exact.step, exact.exact, "o-", label="exact J")
    ax.set(xlabel="Adam step", ylabel="J (lower is better)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_tune(spec: specs.Spec, out: Path, executor=None) -> es.TuneResult:
    """Run the tuning spec ``spec`` into ``out``."""
    method = spec.tune.get("method", "cmaes")
    if method == "cmaes":
        return es.tune_cmaes(spec, Path(out), executor)
    if method == "gradient":
        if executor is not None:
            raise paramfile.ParamFileError(
                spec.file, "tune.method", method, "gradient tuning runs in this process (no --executor dask)"
            )
        return _gradient(spec, Path(out))
    if method == "calibrate":  # the marker of a calibration spec (a bounds design): its targets are Python
        raise paramfile.ParamFileError(
            spec.file,
            "tune.method",
            method,
            "a calibration spec runs through bcijax.tuning.calibrate.fit (its seed statistics are Python "
            "objects) or a *-calibrated study, not bcijax tune: use cmaes or gradient here",
        )
    raise paramfile.ParamFileError(spec.file, "tune.method", method, "must be cmaes or gradient")


__all__ = ["run_tune"]
