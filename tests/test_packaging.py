"""Installing bcijax claims only the ``bcijax`` name; the CLI reaches the studies and the hardware tools."""

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from bcijax import cli

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_installed_under_bcijax():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "bcijax").rglob("__init__.py")}
    found |= {"bcijax.studies", "bcijax.hardware"}
    hw = ROOT / "hardware"
    found |= {
        ".".join(("bcijax.hardware", *p.parent.relative_to(hw).parts)) for p in hw.rglob("*/__init__.py")
    }
    assert listed == found
    assert all(name == "bcijax" or name.startswith("bcijax.") for name in listed)
    assert config["package-dir"] == {"bcijax.studies": "studies", "bcijax.hardware": "hardware"}


def test_studies_and_hardware_are_not_top_level_names(tmp_path):
    code = (
        "import importlib.util as u, bcijax.studies as s, bcijax.hardware.replay as r;"
        "print(u.find_spec('studies'), u.find_spec('hardware'), len(s.STUDIES) > 0, r.__name__)"
    )
    run = [sys.executable, "-c", code]
    out = subprocess.run(run, cwd=tmp_path, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["None", "None", "True", "bcijax.hardware.replay"]


def test_cli_replay_runs_the_hardware_tool_and_reports_bad_files(tmp_path, capsys):
    good = tmp_path / "rec.csv"
    good.write_text("p_left,p_right,p_forward,p_backward\n0.7,0.1,0.1,0.1\n0.1,0.1,0.1,0.7\n")
    assert cli.main(["replay", str(good), "--filter", "argmax"]) == 0
    assert "2 samples through argmax: {'LEFT': 1, 'BACKWARD': 1}" in capsys.readouterr().out
    bad = tmp_path / "bad.csv"
    bad.write_text("left,right\n0.5,0.5\n")
    assert cli.main(["replay", str(bad)]) == 2
    assert "columns=['left', 'right'] breaks the rule: must include p_left" in capsys.readouterr().err


def test_run_sh_resolves_paths_where_the_user_stands(tmp_path):
    """``/path/to/run.sh ARGS`` from another folder: file arguments are the user's (relative to where
    they ran it), not the repository's."""
    repo = Path(__file__).resolve().parent.parent
    if not (repo / ".venv" / "bin" / "bcijax").exists():  # run.sh would build the environment first
        pytest.skip("no .venv: the suite runs outside run.sh")
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    shown = subprocess.run(
        ["bash", str(repo / "run.sh"), "params", "show", "errp"], cwd=tmp_path, env=env,
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    (tmp_path / "mine.toml").write_text(shown)
    checked = subprocess.run(
        ["bash", str(repo / "run.sh"), "params", "check", "mine.toml"], cwd=tmp_path, env=env,
        capture_output=True, text=True,
    )  # fmt: skip
    assert checked.returncode == 0, checked.stderr
    assert "mine.toml: valid 'errp' parameter file" in checked.stdout
    assert not (repo / "mine.toml").exists()
