"""Every study runs what its parameter file says: ``bcijax study run NAME --params FILE``, in-process.

For each kind, one study run with an edited file (against the defaults, with the same seed) changes the
result the way the edit should; every run writes the document it ran as ``params.toml``, which loads
back equal to the file it was given; a file of another kind is refused.
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bcijax import documents, paramfile, studies
from bcijax.cli import main


def _file(path: Path, kind: str, changes: dict[str, object]) -> Path:
    """The default ``kind`` document with the dotted leaves (or ``config.*`` keys) of ``changes`` set."""
    mapping = documents.to_mapping(documents.defaults(kind))
    for key, value in changes.items():
        documents.replace_leaf(mapping, key, value)
    path.write_text(paramfile.dumps(mapping))
    return path


def _run(name: str, out: Path, trials: int, params: Path | None = None) -> Path:
    """Run study ``name`` through the CLI; check the ``params.toml`` it wrote is the document it ran."""
    argv = ["study", "run", name, "--trials", str(trials), "--out", str(out)]
    assert main([*argv, "--params", str(params)] if params else argv) == 0
    ran = documents.defaults(studies.get(name).kind) if params is None else documents.load(params)
    assert documents.equal(documents.load(out / "params.toml"), ran)
    return out


def test_filter_stats_runs_the_files_user_and_cascade(tmp_path):
    """A better user (accuracy 0.95) raises the time with the correct command of the unfiltered argmax
    and of the smoothing; the step-1/16 row is the file's cascade with the study's step."""
    base = _run("gillini-filter-stats", tmp_path / "base", 4)
    path = _file(tmp_path / "f.toml", "filters", {"user.accuracy": 0.95, "cascade.sense.chi": 1.5})
    edited = _run("gillini-filter-stats", tmp_path / "edited", 4, path)
    a, b = (
        pd.read_csv(d / "filter_stats_summary.csv").set_index(["filter", "metric"]) for d in (base, edited)
    )
    for row in ("raw argmax", "exponential smoothing"):
        assert b.loc[(row, "accuracy"), "mean"] > a.loc[(row, "accuracy"), "mean"] + 0.1
    per_a, per_b = (pd.read_csv(d / "filter_stats_per_trial.csv") for d in (base, edited))
    for name in per_a["filter"].unique():
        assert not per_a[per_a["filter"] == name].equals(per_b[per_b["filter"] == name]), name


def test_fig1_overlays_the_files_filters_and_keeps_the_seed_figure(tmp_path):
    """omega 0.25 on both cascade filters moves their repellers to 0.25 and 0.75; the seed Fig. 1 curve
    (psi 0.4, omega 0.3) stays."""
    changes = {
        f"cascade.{f}.{k}": 0.25 for f in ("direction", "sense") for k in ("omega", "command_threshold")
    }
    out = _run("gillini-fig1", tmp_path / "fig1", 1, _file(tmp_path / "f.toml", "filters", changes))
    seed = pd.read_csv(out / "fig1_fixed_points.csv")
    np.testing.assert_allclose(seed["y"], [0.0, 0.2, 0.5, 0.8, 1.0], atol=1e-5)
    ours = pd.read_csv(out / "fig1_document_fixed_points.csv")
    assert set(ours["filter"]) == {"filter 1 (direction)", "filter 2 (sense)"}
    for _, points in ours.groupby("filter"):
        np.testing.assert_allclose(points["y"], [0.0, 0.25, 0.5, 0.75, 1.0], atol=1e-5)


def test_table2_converges_later_with_a_higher_p_c(tmp_path):
    """p_c 0.99 instead of 0.9: the same draws converge later (or hit the cap) in every condition."""
    base = _run("jaquier-table2", tmp_path / "base", 2)
    edited = _run(
        "jaquier-table2",
        tmp_path / "edited",
        2,
        _file(tmp_path / "e.toml", "errp", {"inference.conv_p": 0.99}),
    )
    a, b = (pd.read_csv(d / "table2_episodes.csv") for d in (base, edited))
    assert (b.n_actions.to_numpy() >= a.n_actions.to_numpy()).all()
    assert b.n_actions.sum() > a.n_actions.sum()


def test_wam_points_from_the_files_standoff(tmp_path):
    """standoff 0.1 m instead of 0.05 m: every move but the one back from the board ends 0.1 m in front of
    the board (in -x); the episode is the file's (config.max_actions 4: at most 4 actions, then back and
    point)."""
    from bcijax.sim import wam_reach

    path = _file(tmp_path / "w.toml", "wam-reach", {"reach.standoff_m": 0.1, "config.max_actions": 4})
    out = _run("jaquier-wam", tmp_path / "wam", 1, path)
    moves = pd.read_csv(out / "wam_moves.csv")
    assert len(moves) <= 4 + 2
    board_x = float(np.asarray(wam_reach.board_cells_m())[..., 0].mean())
    at_board = np.r_[moves.x_m.to_numpy()[:-2], moves.x_m.to_numpy()[-1]]  # [-2]: back from the board
    np.testing.assert_allclose(at_board, board_x - 0.1, atol=2e-3)
    assert moves.x_m.iloc[-2] < board_x - 0.1 - 0.05


def test_fig7_runs_the_files_trial(tmp_path):
    """A 2 s trial (config.n_filter_steps 32): the log of the run shown ends by 2 s, before the last task."""
    path = _file(tmp_path / "p.toml", "pick-place", {"config.n_filter_steps": 32})
    out = _run("gillini-fig7", tmp_path / "fig7", 1, path)
    log = pd.read_csv(out / "fig7_log.csv")
    assert log.time_s.max() <= 2.0 and (log.task < 4).all()


def test_ik_safety_uses_the_files_gains(tmp_path, monkeypatch):
    """k_pos 0.2 instead of 2 (1/s) in the scenario with the file's gains: the run ends farther from its
    target after its 5 s (the default gains do not reach it either: the set tasks hold the arm back).
    One solver/law, for time; the study's other configurations run the same code."""
    from bcijax.studies import ik_safety

    runs = ik_safety.runs
    monkeypatch.setattr(
        ik_safety, "runs", lambda *a, **k: runs(*a, **k, configs=(("cholesky", "recursive"),))
    )
    base = pd.read_csv(_run("ik-safety", tmp_path / "base", 1) / "ik_safety_runs.csv")
    path = _file(tmp_path / "i.toml", "ik", {"ik.k_pos": 0.2})
    edited = pd.read_csv(_run("ik-safety", tmp_path / "edited", 1, path) / "ik_safety_runs.csv")
    assert base.gains.tolist() == edited.gains.tolist() == ["default"]
    assert (base.k_pos.tolist(), edited.k_pos.tolist()) == ([2.0], [0.2])
    assert edited.final_pos_error_m[0] > base.final_pos_error_m[0] + 0.05


def test_a_file_of_another_kind_is_refused(tmp_path, capsys):
    path = _file(tmp_path / "e.toml", "errp", {})
    with pytest.raises(paramfile.ParamFileError, match="needs a 'filters' file"):
        documents.load(path, kind=studies.get("gillini-fig1").kind)
    assert main(["study", "run", "gillini-fig1", "--out", str(tmp_path / "x"), "--params", str(path)]) == 2
    assert "needs a 'filters' file" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
