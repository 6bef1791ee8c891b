"""gillini-table1-calibrated: the seed's rows as calibration statistics (checked by hand), its bootstrap
draws, and the whole study at a tiny size (short trials, two generations) writing consistent tables."""

import statistics

import jax
import numpy as np
import pandas as pd
import pytest

from bcijax import documents, studies
from bcijax.papers import gillini
from bcijax.studies import gillini_table1_calibrated as g
from bcijax.tuning import calibrate as cb


def test_the_seed_rows_as_statistics():
    runs = {"cascade": [80, 85, 87, 82, 79, 77, 80, 77, 75, 78], "argmax": [110, 115, 108, 112, 113, 117]}
    for f, failed in (("cascade", 0), ("argmax", 4)):
        prop, sample = g.observed(gillini.TABLE1_TIMES_S[f])
        assert (prop.k, prop.n, prop.metric) == (failed, 10, "failed")
        assert sample.n == len(runs[f]) and sample.where == "~failed"
        assert sample.mean == pytest.approx(statistics.mean(runs[f]))
        assert sample.std == pytest.approx(statistics.stdev(runs[f]))
    row = g.seed_summary("cascade")  # t interval with 9 degrees of freedom: t = 2.2622
    assert row["time_mean_lo_s"] == pytest.approx(
        80 - 2.2622 * statistics.stdev(runs["cascade"]) / 10**0.5, 1e-4
    )
    assert row["failure_rate"] == 0 and row["failure_hi"] == pytest.approx(
        0.2775, abs=1e-3
    )  # Wilson, 0 of 10


def test_bootstrap_draws_resample_the_seed_runs():
    draw = g.resampled(gillini.TABLE1_TIMES_S["argmax"])
    rng = np.random.default_rng(0)
    ks = []
    for _ in range(200):
        prop, sample = draw(rng)
        assert prop.n == 10 and sample.n == 10 - prop.k >= 2
        assert 108 <= sample.mean <= 117
        ks.append(prop.k)
    assert 3.5 < np.mean(ks) < 4.5 and min(ks) < 4 < max(ks)  # binomial(10, 0.4) around 4


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Two-second trials (nothing completes), two generations of two candidates, one prediction chunk."""
    out = tmp_path_factory.mktemp("g1c")
    mapping = documents.to_mapping(documents.defaults("pick-place"))
    documents.replace_leaf(mapping, "config.n_filter_steps", 32)
    doc = documents.from_mapping(mapping, kind="pick-place")
    patch = pytest.MonkeyPatch()
    for name, value in (
        ("GENERATIONS", 2),
        ("POPULATION", 2),
        ("PREDICTION_FACTOR", 2),
        ("BOOTSTRAP_REPLICATES", 20),
    ):
        patch.setattr(g, name, value)
    compiled = []  # the programs XLA compiled during the run (each distinct one should compile once)
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, _, fun_name=None, **__: (
            compiled.append(fun_name)
            if event == "/jax/core/compile/backend_compile_duration" and recording
            else None
        )
    )
    recording = True
    try:
        summary = g.run(2, 0, out, doc)
    finally:
        recording = False
        patch.undo()
    return out, summary, compiled


def test_each_distinct_trial_compiles_once(tiny):
    """One trial program per filter for the whole study (compiled for each JAX device the sweep runner
    puts a chunk on: the suite runs two CPU devices, the command line one): no recompilation per
    generation, per re-evaluation, per prediction point or per condition's spec (they share one chunk
    shape). Recompiling per evaluation would compile it 14 times here."""
    assert 2 <= tiny[2].count("jit(trial)") <= 2 * jax.local_device_count(), tiny[2]


def test_the_study_writes_its_tables_and_figure(tiny):
    out, summary, _ = tiny
    assert "fitted on the with-filters row" in summary
    for name in (
        "fit",
        "history",
        "profile",
        "bootstrap",
        "prediction",
        "prediction_intervals",
        "time_budget",
    ):
        assert (out / f"{name}.csv").stat().st_size > 0, name
    assert (out / "table1_calibrated.png").stat().st_size > 0
    fit = pd.read_csv(out / "fit.csv").set_index("leaf")
    assert list(fit.index) == list(g.FREE)
    for leaf, (lo, hi, _) in g.PLAUSIBLE.items():
        if leaf in fit.index:
            assert lo <= fit.loc[leaf, "fitted"] <= hi and lo <= fit.loc[leaf, "bootstrap_lo"] <= hi


def test_the_predictions_and_the_time_budget_are_consistent(tiny):
    out, _, _ = tiny
    pred = pd.read_csv(out / "prediction.csv")
    expected = {("seed Table I", f) for f in ("cascade", "argmax")} | {
        (name, f) for name, (_, filters) in g.points({}).items() for f in filters
    }
    assert set(zip(pred.source, pred["filter"], strict=True)) == expected
    ours = pred[pred.source != "seed Table I"]
    assert (ours.runs == 4).all() and (ours.failure_rate == 1.0).all()  # 2 s trials: nothing completes
    assert np.allclose(ours.time_restricted_mean_s, 2.0)  # every run censored at the trial's end
    budget = pd.read_csv(out / "time_budget.csv")
    modes = budget[["user_2d_s", "robot_s", "user_1d_s"]].sum(axis=1)
    np.testing.assert_allclose(modes, budget.time_capped_s, atol=1 / 16)
    intervals = pd.read_csv(out / "prediction_intervals.csv")
    finite = intervals.dropna(subset=["lo", "hi"])
    assert (finite.lo <= finite.hi).all()
    # the seed's 0 of 10 failures lies outside the prediction of a model that always fails
    k = intervals[(intervals.statistic == "k") & (intervals["filter"] == "cascade")]
    assert (~k.inside).all() and (k.lo == 10).all()


def test_the_study_is_registered_with_its_kind():
    from bcijax import studies

    study = studies.get("gillini-table1-calibrated")
    assert study.kind == "pick-place" and study.default_trials == g.DEFAULT_TRIALS
    assert set(g.FREE) <= set(g.PLAUSIBLE) and all(lo < hi for lo, hi, _ in g.PLAUSIBLE.values())
    assert isinstance(g.observed(gillini.TABLE1_TIMES_S["cascade"])[0], cb.Proportion)


def test_default_sizes_share_one_compiled_trial_with_tune_cascade():
    """At the main job's sizes the calibration's evaluations and tune-cascade's run one chunk shape on
    the same cascade document structure, so the compilation cache compiles their trial once; --full
    gives the former default (8 runs per candidate)."""
    from bcijax.studies import tune_showcase as ts

    base = documents.defaults("pick-place")
    ours = g.calibration_spec(g.condition(base, g.FIT_FILTER, g.start_values(base)), g.DEFAULT_TRIALS, 0)
    theirs = ts.sized(ts.CASCADE_SPEC, "tune-cascade", studies.get("tune-cascade").default_trials, 0, base)
    assert ours.chunk == theirs.chunk == g.POPULATION * g.DEFAULT_TRIALS
    assert ours.base.config == theirs.base.config
    # one generation, one re-evaluation and one prediction are a chunk each
    assert g.PREDICTION_FACTOR * g.DEFAULT_TRIALS == ours.chunk == 2 * g.REEVAL_FACTOR * g.DEFAULT_TRIALS
    assert studies.get("gillini-table1-calibrated").full == g.FULL_TRIALS == 8
    assert theirs.tune["reeval_trials"] * 2 == theirs.chunk
