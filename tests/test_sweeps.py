"""Sweeps: spec validation, designs, the chunked runner against one unchunked vmap, SIGKILL resume (bit
for bit), refusal of a folder made by another spec, and Dask against the local executor.

The ErrP objective on a 3 x 3 grid (max 40 actions) keeps every compiled function small.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pandas as pd
import pytest

from bcijax import documents, paramfile
from bcijax.sweeps import objectives, runner
from bcijax.sweeps import spec as specs


@pytest.fixture(scope="module")
def base_file(tmp_path_factory) -> Path:
    doc = documents.defaults("errp")
    doc = doc._replace(config={**doc.config, "n": 3, "max_actions": 40})
    path = tmp_path_factory.mktemp("base") / "errp3.toml"
    documents.save(doc, path)
    return path


def _spec(tmp_path: Path, base: Path, body: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'objective = "errp-episode"\nbase = "{base}"\n' + body)
    return path


GRID = """trials = 6
seed = 3
chunk = 8
[vary]
"inference.tau" = {values = [0.5, 2.0]}
"inference.conv_p" = {lo = 0.8, hi = 0.9, num = 3}
"""


def test_grid_design_order(tmp_path, base_file):
    spec = specs.load(_spec(tmp_path, base_file, GRID))
    pts = specs.points(spec)
    assert pts.shape == (6, 2)
    np.testing.assert_allclose(pts[:, 0], [0.5, 0.5, 0.5, 2.0, 2.0, 2.0])  # the first leaf varies slowest
    np.testing.assert_allclose(pts[:, 1], [0.8, 0.85, 0.9] * 2)


def test_random_and_sobol_designs(tmp_path, base_file):
    pts = {}
    for kind, n in (("random", 400), ("sobol", 16)):
        body = f"""trials = 2
[design]
kind = "{kind}"
points = {n}
[vary]
"inference.tau" = {{lo = 0.1, hi = 10.0, log = true}}
"inference.epsilon" = {{lo = 0.0, hi = 0.5}}
"""
        spec = specs.load(_spec(tmp_path, base_file, body, f"{kind}.toml"))
        pts[kind] = specs.points(spec)
        x = pts[kind]
        assert x.shape == (n, 2)
        assert np.all((x[:, 0] >= 0.1) & (x[:, 0] <= 10.0) & (x[:, 1] >= 0) & (x[:, 1] <= 0.5))
        np.testing.assert_array_equal(x, specs.points(spec))  # reproducible from the seed
    # log-uniform: half the mass below the geometric mean 1.0 (400 draws: 5 sigma is +/- 0.125)
    assert 0.375 < np.mean(pts["random"][:, 0] < 1.0) < 0.625
    # Sobol is stratified: each quarter of either axis (tau on its log scale) holds 4 of the 16 points
    counts = np.histogram(pts["sobol"][:, 1], bins=4, range=(0, 0.5))[0]
    np.testing.assert_array_equal(counts, [4, 4, 4, 4])
    counts = np.histogram(np.log10(pts["sobol"][:, 0]), bins=4, range=(-1, 1))[0]
    np.testing.assert_array_equal(counts, [4, 4, 4, 4])


SPEC_ERRORS = [
    ("trials = 2\nfoo = 1\n", "key 'foo'", "unknown key"),
    (
        'trials = 2\n[vary]\n"inference.taux" = {values = [1.0]}\n',
        "vary.inference.taux",
        "did you mean 'inference.tau'",
    ),
    ('trials = 2\n[vary]\n"inference.tau" = {lo = 1.0, hi = 2.0}\n', "vary.inference.tau.num", "needs num"),
    (
        'trials = 2\n[vary]\n"inference.tau" = {lo = 2.0, hi = 1.0, num = 2}\n',
        "vary.inference.tau",
        "lo must be below",
    ),
    ("[vary]\n", "key 'trials'", "missing"),
    (
        'trials = 2\n[design]\nkind = "random"\n[vary]\n"inference.tau" = {lo = 1.0, hi = 2.0}\n',
        "design.points",
        "needs points",
    ),
    ('trials = 2\n[design]\nkind = "lattice"\n', "design.kind", "must be one of"),
    (
        'trials = 2\n[design]\nkind = "list"\n[vary]\n"inference.tau" = {values = [1.0, 2.0]}\n'
        '"inference.conv_p" = {values = [0.8]}\n',
        "key 'vary'",
        "one length",
    ),
    ('trials = 2\n[vary]\n"config.n" = {values = [3.0]}\n', "vary.config.n", "not a real leaf"),
    ("trials = 2\nseed = 4294967296\n", "key 'seed'", "[0, 4294967295]"),
    ('trials = 2\n[design]\nkind = "sobol"\npoints = 4\n', "key 'vary'", "needs at least one leaf"),
    ('trials = 2\n[design]\nkind = "bounds"\n', "design.kind", "design of a tuning spec"),
]


@pytest.mark.parametrize(("body", "where", "rule"), SPEC_ERRORS)
def test_spec_errors_are_named(tmp_path, base_file, body, where, rule):
    path = _spec(tmp_path, base_file, body)
    with pytest.raises(paramfile.ParamFileError) as info:
        specs.load(path)
    assert str(info.value).startswith(str(path)) and where in str(info.value) and rule in str(info.value)


def test_unknown_objective_and_wrong_base_kind(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('objective = "errp"\ntrials = 1\n')
    with pytest.raises(paramfile.ParamFileError, match="unknown objective; registered: filter-stats"):
        specs.load(path)
    base = tmp_path / "f.toml"
    documents.save(documents.defaults("filters"), base)
    path.write_text(f'objective = "errp-episode"\nbase = "{base}"\ntrials = 1\n')
    with pytest.raises(paramfile.ParamFileError, match="needs a 'errp' file"):
        specs.load(path)


def test_base_and_fixed_leaves(tmp_path, base_file):
    """A missing base file is named as the spec's key; a leaf the objective's protocol fixes is refused;
    a chunk larger than the work is cut to it."""
    path = tmp_path / "s.toml"
    path.write_text('objective = "errp-episode"\nbase = "nope.toml"\ntrials = 1\n')
    with pytest.raises(paramfile.ParamFileError, match=rf"{path}: key 'base' = 'nope.toml': no such"):
        specs.load(path)
    path.write_text('objective = "filter-stats"\ntrials = 1\n[vary]\n"user.dt_s" = {values = [0.125]}\n')
    with pytest.raises(paramfile.ParamFileError, match=r"vary.user.dt_s': is fixed by the 'filter-stats'"):
        specs.load(path)
    spec = specs.load(_spec(tmp_path, base_file, GRID.replace("chunk = 8", "chunk = 5000")))
    assert runner.plan(spec).chunk == 36


def test_point_outside_a_rule_is_named(tmp_path, base_file):
    body = 'trials = 2\n[design]\nkind = "list"\n[vary]\n"inference.conv_p" = {values = [0.9, 1.5]}\n'
    with pytest.raises(paramfile.ParamFileError, match=r"\(point 1\): key 'inference.conv_p' = 1.5"):
        runner.plan(specs.load(_spec(tmp_path, base_file, body)))


def test_chunks_equal_one_unchunked_vmap(tmp_path, base_file):
    """6 points x 6 trials in chunks of 8 (the last padded), against one vmap over all 36 items."""
    spec = specs.load(_spec(tmp_path, base_file, GRID))
    result = runner.run_sweep(spec, tmp_path / "out", progress=False)
    trial = objectives.get("errp-episode").build(spec.base)
    p = runner.plan(spec)
    point, t = np.divmod(np.arange(36), 6)
    params = jax.tree.map(lambda a: a[point], p.params)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(3), i))(np.asarray(t, np.uint32))
    with jax.enable_x64(False):  # a float32 document runs in 32-bit JAX (runner.compute_chunk)
        expected = jax.device_get(jax.vmap(trial)(params, keys))
    table = result.trials
    np.testing.assert_array_equal(table.point, point)
    np.testing.assert_array_equal(table.trial, t)
    np.testing.assert_array_equal(table["inference.tau"], p.points[point, 0])
    for name, value in expected.items():
        np.testing.assert_array_equal(table[name].to_numpy(), np.asarray(value, np.float64), err_msg=name)
    # per-point means are the trials' means; the CI brackets it
    first = table[table.point == 0]
    assert result.points.loc[0, "n_actions"] == pytest.approx(first.n_actions.mean())
    assert (
        result.points.loc[0, "n_actions.lo"]
        <= result.points.loc[0, "n_actions"]
        <= result.points.loc[0, "n_actions.hi"]
    )
    # n_actions is censored at the cap (40) where not converged: its restricted mean counts the cap
    assert np.all(first.n_actions[first.converged == 0] == 40)
    assert result.points.loc[0, "n_actions.restricted_mean"] == pytest.approx(first.n_actions.mean())
    assert (tmp_path / "out" / "sweep.png").stat().st_size > 10_000
    # a second run resumes everything and changes nothing
    again = runner.run_sweep(spec, tmp_path / "out", progress=False)
    assert again.resumed_chunks == p.n_chunks
    pd.testing.assert_frame_equal(again.trials, result.trials, check_exact=True)


def test_another_spec_is_refused(tmp_path, base_file):
    out = tmp_path / "out"
    runner.run_sweep(specs.load(_spec(tmp_path, base_file, GRID)), out, progress=False, figure=False)
    changed = specs.load(_spec(tmp_path, base_file, GRID.replace("trials = 6", "trials = 5"), "other.toml"))
    with pytest.raises(runner.SweepMismatch, match="holds a sweep of another spec"):
        runner.run_sweep(changed, out, progress=False)


KILL_SPEC = """trials = 40
seed = 1
chunk = 4
[vary]
"inference.tau" = {values = [0.5, 1.0, 2.0]}
"""


def _cli(spec: Path, out: Path) -> subprocess.Popen:
    env = {**os.environ, "BCIJAX_PROGRESS": "0", "JAX_PLATFORMS": "cpu"}
    cmd = [sys.executable, "-m", "bcijax.cli", "sweep", str(spec), "--out", str(out)]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_sigkill_then_resume_is_bit_identical(tmp_path, base_file):
    spec = _spec(tmp_path, base_file, KILL_SPEC)
    n_chunks = 30
    killed = tmp_path / "killed"
    proc = _cli(spec, killed)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        done = len(list((killed / "chunks").glob("*.parquet"))) if (killed / "chunks").exists() else 0
        if done >= 2:
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.02)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stdout.read()
    committed = len(list((killed / "chunks").glob("*.parquet")))
    assert 2 <= committed < n_chunks
    assert not (killed / "trials.parquet").exists()
    resumed = _cli(spec, killed)
    text = resumed.communicate(timeout=300)[0]
    assert resumed.returncode == 0, text
    assert f"{committed} chunks resumed" in text or f"{committed + 1} chunks resumed" in text, text
    whole = _cli(spec, tmp_path / "whole")
    assert whole.wait(timeout=300) == 0
    for name in ("trials.parquet", "points.parquet"):
        assert (killed / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name


def test_dask_equals_local(tmp_path, base_file):
    from bcijax.sweeps.dask_executor import DaskExecutor

    spec = specs.load(_spec(tmp_path, base_file, GRID))
    local = runner.run_sweep(spec, tmp_path / "local", progress=False, figure=False)
    executor = DaskExecutor(workers=2)
    try:
        remote = runner.run_sweep(spec, tmp_path / "dask", executor, progress=False, figure=False)
        workers = len(executor.client.scheduler_info()["workers"])
    finally:
        executor.close()
    assert workers == 2
    pd.testing.assert_frame_equal(local.trials, remote.trials, check_exact=True)
    pd.testing.assert_frame_equal(local.points, remote.points, check_exact=True)


def test_cli_joins_a_running_scheduler(tmp_path, base_file, capsys):
    """``bcijax sweep --scheduler ADDRESS`` runs on a cluster started elsewhere, with the same tables."""
    from dask.distributed import LocalCluster

    from bcijax.cli import main

    spec_path = _spec(tmp_path, base_file, GRID)
    local = runner.run_sweep(specs.load(spec_path), tmp_path / "local", progress=False, figure=False)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        code = main(
            [
                "sweep",
                str(spec_path),
                "--out",
                str(tmp_path / "joined"),
                "--scheduler",
                cluster.scheduler_address,
            ]
        )
    assert code == 0, capsys.readouterr()
    joined = pd.read_parquet(tmp_path / "joined" / "trials.parquet")
    pd.testing.assert_frame_equal(local.trials, joined, check_exact=True)


def test_dask_worker_killed_mid_sweep(tmp_path, base_file):
    """SIGKILL one of two workers after the first chunk arrives: its tasks are rescheduled (the nanny
    restarts the worker) and the tables still equal the local executor's."""
    from bcijax.sweeps.dask_executor import DaskExecutor

    spec = specs.load(_spec(tmp_path, base_file, GRID.replace("chunk = 8", "chunk = 2")))
    local = runner.run_sweep(spec, tmp_path / "local", progress=False, figure=False)
    executor = DaskExecutor(workers=2)
    pids = executor.client.run(os.getpid)
    victim = sorted(pids.values())[0]
    killed = []

    class Killing:
        def run(self, p, pending, commit):
            def commit_then_kill(c, rows):
                commit(c, rows)
                if not killed:
                    os.kill(victim, signal.SIGKILL)
                    killed.append(c)

            executor.run(p, pending, commit_then_kill)

    try:
        remote = runner.run_sweep(spec, tmp_path / "dask", Killing(), progress=False, figure=False)
        after = executor.client.run(os.getpid)
    finally:
        executor.close()
    assert killed and victim not in after.values()  # the worker died and another process took its place
    pd.testing.assert_frame_equal(local.trials, remote.trials, check_exact=True)
