"""Every study runs at a tiny size and writes its figures and tables; the CLI lists, runs and fails loudly."""

import math

import numpy as np
import pandas as pd
import pytest

from bcijax import cli, studies
from bcijax.metrics import CommandMetrics

EXPECTED = {
    "gillini-fig1": [
        "fig1_forces.png",
        "fig1_forces.pdf",
        "fig1_forces.csv",
        "fig1_fixed_points.csv",
        "fig1_document_forces.csv",
        "fig1_document_fixed_points.csv",
    ],
    "gillini-fig3": ["fig3_cascade_filters.png", "fig3_cascade_filters.pdf", "fig3_cascade_filters.csv"],
    "gillini-fig4": ["fig4_commands.png", "fig4_commands.pdf", "fig4_commands.csv"],
    "gillini-filter-stats": [
        "filter_stats.png",
        "filter_stats.pdf",
        "filter_stats_summary.csv",
        "filter_stats_per_trial.csv",
    ],
    "ik-safety": [
        "ik_safety.png",
        "ik_safety.pdf",
        "ik_safety_runs.csv",
        "ik_safety_summary.csv",
        "ik_safety_margins.csv",
    ],
}


def _run(name, trials, seed, out):
    """Study ``name``'s run with its default parameter document."""
    study = studies.get(name)
    return study.run(trials, seed, out, study.defaults())


def test_registry_holds_the_issue_studies():
    assert set(EXPECTED) <= set(studies.STUDIES)
    assert studies.get("gillini-filter-stats").default_trials >= 1000
    with pytest.raises(studies.UnknownStudy, match="registered: "):
        studies.get("no-such-study")


@pytest.mark.parametrize("name", sorted(set(EXPECTED) - {"ik-safety"}))  # ik-safety: its own test below
def test_study_writes_its_outputs(name, tmp_path):
    summary = _run(name, 16, 0, tmp_path)
    assert isinstance(summary, str) and summary
    for file in EXPECTED[name]:
        assert (tmp_path / file).stat().st_size > 0, file


def _free_force_eq2(y: float, omega: float, psi: float) -> float:
    """Seed 000 eq. 2, transcribed here independently of bcijax.filters."""
    if y < 0.5 - omega:
        return -math.sin(math.pi / (0.5 - omega) * y)
    if y <= 0.5 + omega:
        return -psi * math.sin(math.pi / omega * (y - 0.5))
    return math.sin(math.pi / (0.5 - omega) * (y - 0.5 - omega))


@pytest.mark.parametrize(("omega", "psi"), [(0.3, 0.4), (0.25, 0.4), (0.35, 1.5)])
def test_fig1_fixed_points(omega, psi):
    """Zeros of eq. 2 in closed form: 0, 0.5 - omega, 0.5, 0.5 + omega, 1; types from the sign of F'."""
    from bcijax.studies.gillini_fig1 import fixed_points

    points = fixed_points(omega, psi)
    expected = [0.0, 0.5 - omega, 0.5, 0.5 + omega, 1.0]
    np.testing.assert_allclose(points["y"], expected, atol=1e-5)
    kinds = []
    for z in expected:
        h = 1e-4
        slope = (_free_force_eq2(min(z + h, 1), omega, psi) - _free_force_eq2(max(z - h, 0), omega, psi)) / h
        kinds.append("attractor" if slope < 0 else "repeller")
    assert points["type"].tolist() == kinds == ["attractor", "repeller", "attractor", "repeller", "attractor"]


def test_fig1_writes_the_default_fixed_points(tmp_path):
    _run("gillini-fig1", 1, 0, tmp_path)
    points = pd.read_csv(tmp_path / "fig1_fixed_points.csv")
    np.testing.assert_allclose(points["y"], [0.0, 0.2, 0.5, 0.8, 1.0], atol=1e-5)


def test_filter_stats_tables_and_behaviour(tmp_path):
    _run("gillini-filter-stats", 24, 1, tmp_path)
    summary = pd.read_csv(tmp_path / "filter_stats_summary.csv")
    assert len(summary) == 4 * len(CommandMetrics._fields)
    per_trial = pd.read_csv(tmp_path / "filter_stats_per_trial.csv")
    assert len(per_trial) == 4 * 24
    # the summary's mean and normal 95% CI, recomputed from the per-trial table
    for row in summary.itertuples():
        v = per_trial.loc[per_trial["filter"] == row.filter, row.metric].to_numpy(float)
        v = v[np.isfinite(v)]
        half = 1.959964 * v.std(ddof=1) / math.sqrt(len(v))
        assert row.mean == pytest.approx(v.mean(), rel=1e-9, abs=1e-12)
        assert (row.ci95_lo, row.ci95_hi) == pytest.approx(
            (v.mean() - half, v.mean() + half), rel=1e-6, abs=1e-9
        )
    mean = summary.set_index(["filter", "metric"])["mean"]
    # what the filter is for: fewer switches, fewer false commands at rest, higher precision than argmax
    assert mean["cascade (seed)", "switches_per_min"] < mean["raw argmax", "switches_per_min"] / 2
    assert mean["cascade (seed)", "rest_false_per_min"] < mean["raw argmax", "rest_false_per_min"] / 2
    assert mean["cascade (seed)", "precision"] > mean["raw argmax", "precision"]


def test_cli_list(capsys):
    assert cli.main(["study", "list"]) == 0
    out = capsys.readouterr().out
    for name in EXPECTED:
        assert name in out
    # the studies whose main-job default is smaller than their full size show both
    assert "gillini-table1           closed" in out and "(default trials: 100, --full: 1000)" in out
    assert "(default trials: 32, --full: 2500)" in out


def test_cli_run_writes_into_out(tmp_path, capsys):
    assert cli.main(["study", "run", "gillini-fig1", "--out", str(tmp_path / "f1")]) == 0
    assert (tmp_path / "f1" / "fig1_forces.png").exists()
    assert "gillini-fig1" in capsys.readouterr().out


def test_cli_errors(capsys):
    assert cli.main(["study", "run", "nope"]) == 2
    assert "no study named 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli.main(["study", "run", "gillini-fig1", "--trials", "0"])
    assert exc.value.code == 2
    assert cli.main(["study", "run", "gillini-fig1", "--full", "--trials", "3"]) == 2
    assert "--full and --trials 3 both name a size" in capsys.readouterr().err


def test_ik_safety_scenarios_are_hard_and_judged(tmp_path):
    """The study at 16 scenarios x 4 solver/law writes its outputs; every target kind and configuration
    occurs, the set tasks engage, no joint-range or velocity violation (MuJoCo's limits), and the summary
    is the per-run table's. Starts are clear of every obstacle by MuJoCo; targets lie where their kind
    says, from the scene's table geom (top at z = 0, x in [-0.9, 0.1] m)."""
    from bcijax.robots import load_model
    from bcijax.sim import arm_check
    from bcijax.studies import ik_safety

    mj = load_model("jaco2_table")
    check = arm_check.arm_check(mj)
    sc = ik_safety.scenarios(16, 0, mj, check)
    assert arm_check.distances(check, sc["q0"], distmax_m=0.1).min() >= ik_safety.START_CLEARANCE_M
    kind = np.asarray(ik_safety.KINDS)[sc["kind"]]
    below, over, behind = kind == "below table", kind == "over table", kind == "behind base"
    assert (sc["p"][below, 2] < 0).all() and (sc["p"][over, 2] >= 0).all()
    assert ((sc["p"][below | over, 0] > -0.9) & (sc["p"][below | over, 0] < 0.1)).all()
    assert (sc["p"][behind, 0] > 0.1).all() and sc["long"].sum() == 2

    summary_line = _run("ik-safety", 16, 0, tmp_path)
    assert isinstance(summary_line, str) and summary_line
    for file in EXPECTED["ik-safety"]:
        assert (tmp_path / file).stat().st_size > 0, file
    table = pd.read_csv(tmp_path / "ik_safety_runs.csv")
    assert len(table) == 16 * 4 and set(table.kind) == set(ik_safety.KINDS)
    assert set(zip(table.solver, table.law, strict=True)) == set(ik_safety.CONFIGS)
    assert set(table.steps) == {ik_safety.SHORT_STEPS, ik_safety.LONG_STEPS}
    assert table.joint_task_engaged.mean() > 0.3 and table.clearance_task_engaged.mean() > 0.2
    assert table.joint_margin_rad.min() > -ik_safety.TOLERANCE_RAD
    assert table.velocity_margin_rad_s.min() > -ik_safety.TOLERANCE_RAD
    assert table.penetration_m.min() > -ik_safety.TOLERANCE_M  # the whole-arm clearance tasks hold
    distances = table.filter(like="distance_").filter(like="_m")
    np.testing.assert_array_equal(table.penetration_m, distances.min(axis=1))
    summary = ik_safety.summary_table(table).set_index(["solver", "law", "kind"])
    for (solver, law), group in table.groupby(["solver", "law"]):
        row = summary.loc[(solver, law, "all")]
        assert row.runs == 16
        assert row.max_penetration_m == max(0.0, -group.penetration_m.min())
        assert row.runs_penetration_beyond_tol == (group.penetration_m < -ik_safety.TOLERANCE_M).sum()
    # clearances and activations drawn per run (0 and sub-centimetre included), judged per bin
    assert (table.clearance_m == 0).any() and (table.clearance_activation_m < 0.01).any()
    np.testing.assert_allclose(table.clearance_margin_m, table.penetration_m - table.clearance_m)
    assert table.clearance_margin_m.min() > -ik_safety.TOLERANCE_M  # at or above its clearance
    margins = pd.read_csv(tmp_path / "ik_safety_margins.csv")
    assert margins.runs.sum() == len(table)
    assert margins.worst_distance_m.min() == table.penetration_m.min()


def test_table1_reports_ours_next_to_the_seed(tmp_path):
    """8 trials per condition: the batch shape the closed-loop tests compile for (one compilation)."""
    _run("gillini-table1", 8, 0, tmp_path)
    for file in ("table1.png", "table1.pdf", "table1_trials.csv", "table1_accuracy_sweep.csv"):
        assert (tmp_path / file).stat().st_size > 0, file
    summary = pd.read_csv(tmp_path / "table1_summary.csv").set_index(["source", "filter"])
    assert summary.loc[("seed Table I", "cascade"), "time_mean_s"] == 80
    assert summary.loc[("seed Table I", "argmax"), "failure_rate"] == pytest.approx(0.4)
    ours = summary.loc["bcijax"]
    assert (ours.runs == 8).all()
    trials = pd.read_csv(tmp_path / "table1_trials.csv")
    # safety failures are the whole-arm MuJoCo judge's (1 mm into the table, 5 mrad past a joint range)
    from bcijax.studies import gillini_table1

    unsafe = (
        (trials.arm_penetration_m < -gillini_table1.TOLERANCE_M)
        | (trials.arm_joint_margin_rad < -gillini_table1.TOLERANCE_RAD)
        | (trials.arm_velocity_margin_rad_s < -gillini_table1.TOLERANCE_RAD)
    )
    assert (trials.safety_violated == unsafe).all()
    assert set(trials.arm_worst_pair) <= {
        f"{g}|table" for g in ("link1", "link2", "link3", "link4", "link5", "link6", "hand")
    }
    for f in ("cascade", "argmax"):
        assert ours.loc[f, "safety_failures"] == unsafe[trials["filter"] == f].sum()
    assert not unsafe.any()  # the whole-arm clearance tasks hold in the pick and place too
    for f in ("cascade", "argmax"):
        mine = trials[trials["filter"] == f]
        failed = int((~(mine.completed & ~mine.safety_violated)).sum())
        # the Wilson score interval of failed / 8, written out here (z = 1.959964)
        z, n = 1.959964, 8
        p = failed / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        row = ours.loc[f]
        assert row.failure_rate == pytest.approx(p)
        assert (row.failure_lo, row.failure_hi) == pytest.approx(
            (max(0, centre - half), min(1, centre + half))
        )
        # censored times: every unsuccessful run counts 120 s, so the restricted mean is their plain mean
        ok = mine.completed & ~mine.safety_violated & ~mine.object_lost
        capped = np.where(ok, mine.time_s, 120.0)
        assert row.time_restricted_mean_s == pytest.approx(capped.mean())
        # Kaplan-Meier with every censoring at the end: the 4th of 8 completion times (inf if fewer)
        done = np.sort(mine.time_s[ok])
        assert row.time_km_median_s == (done[3] if len(done) >= 4 else np.inf)
    # the seed's rows by hand: (108 + 110 + 112 + 113 + 115 + 117 + 4 x 120) / 10, the 5th completion
    seed = summary.loc["seed Table I"]
    assert seed.loc["argmax", "time_restricted_mean_s"] == pytest.approx(115.5)
    assert seed.loc["argmax", "time_km_median_s"] == 115 and seed.loc["cascade", "time_km_median_s"] == 79
    sweep = pd.read_csv(tmp_path / "table1_accuracy_sweep.csv")
    assert len(sweep) == 10 and set(sweep["filter"]) == {"cascade", "argmax"}
    assert len(trials) == 16 and (trials.time_s[trials.completed] <= 120).all()


def test_fig7_draws_a_completed_run_and_writes_its_log(tmp_path):
    summary = _run("gillini-fig7", 1, 0, tmp_path)
    assert "completed in" in summary
    assert (tmp_path / "fig7_path.png").stat().st_size > 0
    log = pd.read_csv(tmp_path / "fig7_log.csv")
    assert {"time_s", "mode", "command", "s", "p_des_m_0", "p_ee_m_2", "quat_ee_3", "q_rad_6"} <= set(log)
    assert set(log["mode"]) == {0, 1, 2}  # all three control modes occur
    assert log["task"].iloc[-1] == 4


@pytest.mark.parametrize(
    "name", ["jaquier-table2", "jaquier-fig9", "jaquier-fig10", "jaquier-sweep", "jaquier-wam"]
)
def test_errp_studies_write_tables_and_figures(name, tmp_path):
    summary = _run(name, 64, 0, tmp_path)
    assert summary
    assert any(p.suffix == ".png" for p in tmp_path.iterdir()) and any(
        p.suffix == ".csv" for p in tmp_path.iterdir()
    )
    if name == "jaquier-table2":
        table = pd.read_csv(tmp_path / "table2_summary.csv")
        assert set(table.condition) >= {"s1", "s2", "s3", "s4", "virtual cursor", "random walk (mean user)"}
        walk = table[table.strategy == "random"].actions_mean.mean()
        assert walk > 2 * table[table.condition == "virtual cursor"].actions_mean.mean()
    if name == "jaquier-wam":
        moves = pd.read_csv(tmp_path / "wam_moves.csv")
        assert moves.end_error_m.max() < 1e-3  # every move ends pointing at its cell


def test_study_all_in_two_processes_writes_what_one_process_writes(tmp_path, capsys):
    names = ["gillini-fig4", "gillini-fig1"]
    cli._run_all(0, tmp_path / "one", 1, names)
    sequential = capsys.readouterr().out
    cli._run_all(0, tmp_path / "two", 2, names)
    parallel = capsys.readouterr().out
    assert "2 studies in" in sequential and "(2 at a time, longest first" in parallel
    # each study's lines come whole and in the registry order given, whatever finished first (the
    # longest, by the registered expectation, starts first), then the times, longest first
    lines = [line.split("]")[0] for line in parallel.splitlines()]
    assert lines == ["[gillini-fig4"] * 3 + ["[gillini-fig1"] * 3 + ["[bcijax"] * 4
    assert all(f"[bcijax]   {n}" in parallel for n in names)
    times = pd.read_csv(tmp_path / "two" / cli.TIMES_FILE).set_index("study")
    assert set(times.index) == set(names) and (times.wall_s > times.compile_s).all()
    assert times.loc["gillini-fig4", "compiled"] + times.loc["gillini-fig4", "cache_hits"] > 0
    # the same tables (to float32 rounding: the workers start JAX without this test session's settings)
    for name in names:
        for csv in (tmp_path / "one" / name).glob("*.csv"):
            pd.testing.assert_frame_equal(
                pd.read_csv(csv), pd.read_csv(tmp_path / "two" / name / csv.name), rtol=0, atol=1e-6
            )


def test_main_job_order_comes_from_the_last_run(tmp_path):
    """The main job starts the longest studies first: by the last run's out/study_times.csv where there
    is one (a study missing from it, or a broken file, keeps its registered expectation)."""
    from bcijax import studies

    names = ["gillini-fig4", "gillini-table1"]
    registered = cli._expected(tmp_path, names)
    assert registered == {n: studies.get(n).expected_s for n in names}
    assert registered["gillini-table1"] > registered["gillini-fig4"]
    (tmp_path / cli.TIMES_FILE).write_text(
        "study,wall_s,compile_s,compiled,cache_hits\ngillini-fig4,500.0,1,2,3\n"
    )
    assert cli._expected(tmp_path, names) == {
        "gillini-fig4": 500.0,
        "gillini-table1": registered["gillini-table1"],
    }
    (tmp_path / cli.TIMES_FILE).write_text("garbage\n1,2\n")
    assert cli._expected(tmp_path, names) == registered
