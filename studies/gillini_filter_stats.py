"""``gillini-filter-stats``: command-stream metrics of the raw argmax, exponential smoothing and the
seed's cascade over many synthetic trials of the filter protocol, with 95% confidence intervals.

The protocol is the seed's LEFT, FORWARD, RIGHT, BACKWARD (10 s each) preceded by 10 s of rest, so that
false commands during rest are measured too. A fourth row runs the cascade with ``step_scale = 1/16``
(the reference implementation's Euler step, without its reset), to show why the seed's literal eq. 1
(``step_scale = 1``) is the default: with small steps the outer attractors are absorbing.

Every filter and the user come from the ``filters`` document; the fourth row is the document's cascade
with the study setting ``step_scale = 1/16`` on both filters (for the default document, the seed's
cascade at the reference implementation's step).
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bcijax.batch import map_chunked
from bcijax.filters import CascadeParams
from bcijax.metrics import CommandMetrics
from bcijax.protocols import GILLINI_SEQUENCE_WITH_REST, count_segments, intentions_from_segments
from bcijax.sim.filter_trials import FilterTrialParams, filter_trial_metrics
from bcijax.stats import mean_ci
from bcijax.studies.output import save_figure, save_table
from bcijax.studies.registry import register

if TYPE_CHECKING:
    from bcijax.documents import Document

METRIC_LABELS = {
    "accuracy": "time with the correct command",
    "precision": "correct / emitted commands",
    "time_to_first_correct_s": "time to first correct command [s]",
    "missed": "segments without a correct command",
    "rest_false_per_min": "false commands in rest [1/min]",
    "rest_command_fraction": "rest time with a command",
    "switches_per_min": "output switches [1/min]",
    "no_output_fraction": "time without output",
}


def small_step_cascade(cascade: CascadeParams) -> CascadeParams:
    """``cascade`` with the reference implementation's dt = 1/16 (``step_scale``) on both filters (for
    the seed's cascade, equal leaf for leaf to ``dynamic_params(..., step_scale=1 / 16)`` per filter)."""

    def small(p):
        return p._replace(step_scale=jnp.full_like(p.step_scale, 1 / 16))

    return cascade._replace(direction=small(cascade.direction), sense=small(cascade.sense))


def per_trial_metrics(
    trials: int, seed: int, params: FilterTrialParams, chunk_size: int = 512
) -> pd.DataFrame:
    """One row per (trial, filter) with every :class:`CommandMetrics` field, trials run with ``params``."""
    intentions = jnp.asarray(intentions_from_segments(GILLINI_SEQUENCE_WITH_REST))
    fn = functools.partial(filter_trial_metrics, max_segments=count_segments(np.asarray(intentions)))
    keys = jax.random.split(jax.random.key(seed), trials)
    seed_run = map_chunked(fn, keys, shared=(params, intentions), chunk_size=chunk_size, progress="trials")
    small = map_chunked(
        fn,
        keys,
        shared=(params._replace(cascade=small_step_cascade(params.cascade)), intentions),
        chunk_size=chunk_size,
        progress="trials (step 1/16)",
    )
    frames = []
    for name, metrics in (
        ("raw argmax", seed_run.argmax),
        ("exponential smoothing", seed_run.smoothing),
        ("cascade (seed)", seed_run.cascade),
        ("cascade, step 1/16", small.cascade),
    ):
        frame = pd.DataFrame({field: np.asarray(v, np.float64) for field, v in metrics._asdict().items()})
        frame.insert(0, "filter", name)
        frame.insert(0, "trial", np.arange(trials))
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def summarise(per_trial: pd.DataFrame) -> pd.DataFrame:
    """Mean, std and 95% CI of every metric for every filter."""
    rows = []
    for name, group in per_trial.groupby("filter", sort=False):
        for field in CommandMetrics._fields:
            s = mean_ci(group[field].to_numpy())
            rows.append(
                {
                    "filter": name,
                    "metric": field,
                    "mean": s.mean,
                    "std": s.std,
                    "ci95_lo": s.lo,
                    "ci95_hi": s.hi,
                    "n": s.n,
                }
            )
    return pd.DataFrame(rows)


def plot(summary: pd.DataFrame):
    filters = list(dict.fromkeys(summary["filter"]))
    fig, axes = plt.subplots(2, 4, figsize=(13, 5.6))
    colors = ["0.55", "tab:purple", "tab:green", "tab:olive"]
    for ax, field in zip(axes.ravel(), CommandMetrics._fields, strict=True):
        rows = summary[summary["metric"] == field].set_index("filter").loc[filters]
        err = np.vstack([rows["mean"] - rows["ci95_lo"], rows["ci95_hi"] - rows["mean"]])
        ax.bar(range(len(filters)), rows["mean"], yerr=np.nan_to_num(err), color=colors, capsize=3)
        ax.set_xticks(range(len(filters)), [f.replace(" ", "\n", 1) for f in filters], fontsize=7)
        ax.set_title(METRIC_LABELS[field], fontsize=9)
    fig.tight_layout()
    return fig


@register(
    "gillini-filter-stats",
    "metrics of argmax, exponential smoothing and the cascade over many synthetic trials, with 95% CIs",
    default_trials=1000,
    kind="filters",
)
def run(trials: int, seed: int, out: Path, params: Document) -> str:
    per_trial = per_trial_metrics(trials, seed, params.params)
    summary = summarise(per_trial)
    save_table(per_trial, out, "filter_stats_per_trial")
    save_table(summary, out, "filter_stats_summary")
    save_figure(plot(summary), out, "filter_stats")
    lines = [
        f"{trials} trials of {GILLINI_SEQUENCE_WITH_REST[0][1]:.0f} s rest + LEFT/FORWARD/RIGHT/BACKWARD:"
    ]
    for name in dict.fromkeys(summary["filter"]):
        s = summary[summary["filter"] == name].set_index("metric")["mean"]
        lines.append(
            f"  {name:22s} correct {s['accuracy']:.0%} of the time, precision {s['precision']:.0%}, "
            f"rest false {s['rest_false_per_min']:.1f}/min, {s['switches_per_min']:.0f} switches/min"
        )
    return "\n".join(lines)
