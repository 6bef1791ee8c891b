"""CMA-ES tuning: the fitness in closed form, the [tune] table's errors, and a short run on the 3 x 3
ErrP grid from a deliberately slow start that must improve on fresh seeds, export a valid file and
resume from its committed evaluations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bcijax import documents, paramfile
from bcijax.cli import main
from bcijax.sweeps import spec as specs
from bcijax.tuning import es


def test_fitness_closed_form():
    goal = es.Goal("n_actions", 1.0, "p_max", 0.5, (("wrong_goal", 0.05),), 1000.0)
    means = {
        "n_actions": np.array([10.0, 10.0]),
        "p_max": np.array([0.9, 0.9]),
        "wrong_goal": np.array([0.04, 0.07]),
    }
    np.testing.assert_allclose(goal.fitness(means), [10.45, 10.45 + 1000 * 0.02])
    np.testing.assert_array_equal(goal.feasible(means), [True, False])
    maximise = es.Goal("p_max", -1.0, None, 0.0, (), 0.0)
    np.testing.assert_allclose(maximise.fitness(means), [-0.9, -0.9])
    # the progress line's words: the metric, each constraint against its bound, the penalty apart
    assert goal.describe(means, 0) == "n_actions 10, then p_max 0.9, wrong_goal 0.04 <= 0.05, feasible"
    assert goal.describe(means, 1) == (
        "n_actions 10, then p_max 0.9, wrong_goal 0.07 > 0.05, infeasible: penalty 20, fitness 30.45"
    )
    assert maximise.describe(means, 0) == "p_max 0.9"


@pytest.fixture(scope="module")
def slow_base(tmp_path_factory) -> Path:
    """3 x 3 grid, a cautious start: p_c 0.99 and a high temperature (many actions)."""
    mapping = documents.to_mapping(documents.defaults("errp"))
    mapping["config"].update(n=3, max_actions=60)
    documents.replace_leaf(mapping, "inference.conv_p", 0.99)
    documents.replace_leaf(mapping, "inference.tau", 8.0)
    path = tmp_path_factory.mktemp("tune") / "slow.toml"
    documents.save(documents.from_mapping(mapping), path)
    return path


TUNE = """objective = "errp-episode"
base = "{base}"
trials = 24
seed = 0
chunk = 48
[vary]
"inference.tau" = {{lo = 0.1, hi = 10.0, log = true}}
"inference.conv_p" = {{lo = 0.6, hi = 0.995}}
[tune]
minimize = "n_actions"
constraints = [{{metric = "wrong_goal", max = 0.2}}]
generations = 3
population = 6
reeval_trials = 24
holdout_trials = 96
"""


@pytest.mark.parametrize(
    ("old", "new", "where", "rule"),
    [
        ('minimize = "n_actions"', "", "tune.minimize", "exactly one of minimize"),
        (
            'minimize = "n_actions"',
            'minimize = "n_actons"',
            "tune.minimize",
            "not a metric of 'errp-episode'",
        ),
        ("generations = 3", "generations = 0", "tune.generations", "integer >= 1"),
        ("max = 0.2}]", "}]", "tune.constraints[0]", "{metric = NAME"),
        ("population = 6", "populaton = 6", "tune.populaton", "unknown key"),
    ],
)
def test_tune_table_errors(tmp_path, slow_base, old, new, where, rule):
    text = TUNE.format(base=slow_base).replace(old, new)
    path = tmp_path / "t.toml"
    path.write_text(text.replace('"wrong_goal", }', '"wrong_goal"}'))
    spec = specs.load(path)
    with pytest.raises(paramfile.ParamFileError) as info:
        es.settings(spec, ["n_actions", "wrong_goal", "converged", "success", "p_max"])
    assert where in str(info.value) and rule in str(info.value), str(info.value)


def test_vary_without_bounds_refused(tmp_path, slow_base):
    text = TUNE.format(base=slow_base).replace("{lo = 0.6, hi = 0.995}", "{values = [0.9]}")
    text = text.replace("[vary]", '[design]\nkind = "list"\n[vary]').replace(
        '"inference.tau" = {lo = 0.1, hi = 10.0, log = true}\n', ""
    )
    path = tmp_path / "t.toml"
    path.write_text(text)
    with pytest.raises(paramfile.ParamFileError, match="tuning needs bounds"):
        es.settings(specs.load(path), ["n_actions", "wrong_goal"])


def test_cmaes_improves_a_slow_start_and_resumes(tmp_path, slow_base, capsys):
    spec_path = tmp_path / "tune.toml"
    spec_path.write_text(TUNE.format(base=slow_base))
    out = tmp_path / "out"
    assert main(["tune", str(spec_path), "--out", str(out)]) == 0
    first = capsys.readouterr().out
    holdout = es.pd.read_parquet(out / "holdout.parquet").set_index("point")
    # fewer actions on fresh seeds, by a paired difference whose CI excludes 0, within the constraint
    assert holdout.loc["tuned", "n_actions"] < holdout.loc["start", "n_actions"]
    assert holdout.loc["start - tuned", "score.lo"] > 0
    assert holdout.loc["tuned", "wrong_goal"] <= 0.2 + 0.1  # the constraint, with sampling slack
    history = es.pd.read_parquet(out / "history.parquet")
    assert (history.kind == "candidate").sum() == 3 * 6 and (history.kind == "incumbent").sum() == 3
    # the exported point is a valid parameter file of the base's kind, with the tuned values
    best = documents.load(out / "best.toml", kind="errp")
    assert best.config == {"n": 3, "max_actions": 60, "strategy": "greedy", "labelling": "max_normalised"}
    assert float(best.params.inference.tau) == pytest.approx(holdout.loc["tuned", "inference.tau"], rel=1e-6)
    assert main(["params", "check", str(out / "best.toml")]) == 0
    # the incumbent changes only when the generation's best beats it on the same fresh trials; in
    # generation 0 the incumbent is the start
    spec = specs.load(spec_path)
    goal = es.settings(spec, ["n_actions", "wrong_goal", "converged", "success", "p_max"]).goal
    incumbent = es.base_values(spec)
    for g in range(3):
        re = es.pd.read_parquet(out / "evals" / f"reeval{g:03d}" / "chunks")
        fit = [
            goal.fitness({m: re[re.point == i][m].to_numpy().mean() for m in ("n_actions", "wrong_goal")})
            for i in (0, 1)
        ]
        cand = history[(history.generation == g) & (history.kind == "candidate")]
        best = cand.loc[cand.fitness.idxmin(), ["inference.tau", "inference.conv_p"]].to_numpy(float)
        row = history[(history.generation == g) & (history.kind == "incumbent")]
        now = row[["inference.tau", "inference.conv_p"]].to_numpy(float)[0]
        np.testing.assert_allclose(now, best if fit[0] < fit[1] else incumbent)
        incumbent = now
    # lose a generation's and the hold-out's evaluations: a rerun recomputes them only, and ends the same
    chunks = len(list((out / "evals").rglob("*.parquet")))
    lost = list((out / "evals" / "gen002").rglob("*.parquet")) + list(
        (out / "evals" / "holdout").rglob("*.parquet")
    )
    for path in lost:
        path.unlink()
    capsys.readouterr()
    assert main(["tune", str(spec_path), "--out", str(out)]) == 0
    again = capsys.readouterr().out
    assert f"({chunks - len(lost)} evaluation chunks resumed)" in again, again
    assert again.split("best:")[1].split(";")[0] == first.split("best:")[1].split(";")[0]


def test_tune_errp_study_at_a_tiny_size(tmp_path):
    """The registered showcase study runs both searches and exports files every errp study loads."""
    from bcijax import studies

    study = studies.get("tune-errp")
    summary = study.run(4, 0, tmp_path, study.defaults())
    assert "tau, p_c:" in summary and "tau, p_c, epsilon:" in summary
    for tag in ("", "-epsilon"):
        doc = documents.load(tmp_path / f"tuned{tag}.toml", kind="errp")
        holdout = es.pd.read_csv(tmp_path / f"holdout{tag}.csv").set_index("point")
        assert holdout.loc["tuned", "n"] == 40  # 4000 held-out trials at 400 per evaluation, scaled to 4
        assert float(doc.params.inference.tau) == pytest.approx(
            holdout.loc["tuned", "inference.tau"], rel=1e-6
        )
    assert (tmp_path / "tuning" / "convergence.png").stat().st_size > 0
