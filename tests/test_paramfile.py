"""Parameter files: the round trip of every kind, and a named error for every kind of mistake.

The references are independent of the loader: the defaults are built by the library's constructors
(the studies' own entry points), and every error case is a hand-edited copy of the written file whose
expected message (file, key path, value, rule) is spelled out here.
"""

from __future__ import annotations

import re

import jax
import numpy as np
import pytest

from bcijax import documents, paramfile
from bcijax.cli import main

KINDS = tuple(documents.KINDS)


def _edit(text: str, pattern: str, replacement: str, count: int = 1) -> str:
    new, n = re.subn(pattern, replacement, text, count=count, flags=re.M)
    assert n == count, f"pattern {pattern!r} not found"
    return new


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_round_trip_is_exact(kind, dtype):
    doc = documents.defaults(kind, dtype)
    text = documents.dumps(doc)
    back = documents.loads(text, "x.toml")
    assert documents.equal(doc, back)
    # the same leaves, bit for bit, with the same dtypes and shapes (documents.equal's promise, checked
    # here leaf by leaf so that a failure names the leaf)
    for (path, a), b in zip(
        jax.tree_util.tree_leaves_with_path(doc.params), jax.tree.leaves(back.params), strict=True
    ):
        assert a.dtype == b.dtype and a.shape == b.shape, jax.tree_util.keystr(path)
        assert np.array_equal(np.asarray(a), np.asarray(b)), jax.tree_util.keystr(path)
    assert documents.dumps(back) == text  # and the file is a fixed point


def test_defaults_are_the_constructors():
    """The pick-place document is the seed experiment of pick_place_setup (an independent builder)."""
    from bcijax.sim import pick_place_setup

    _, trial = pick_place_setup.experiment("cascade")
    doc = documents.defaults("pick-place")
    _, again = pick_place_setup.from_document(doc)
    for a, b in zip(jax.tree.leaves(trial), jax.tree.leaves(again), strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))


def test_float32_written_shortest():
    text = documents.dumps(documents.defaults("errp"))
    assert "\ntpr = 0.769\n" in text  # not 0.76899999380111694


@pytest.fixture(scope="module")
def errp_text():
    return documents.dumps(documents.defaults("errp"))


CASES = [
    # (description, pattern, replacement, expected message fragments)
    ("unknown key", r"^tau = 1.0$", "taux = 1.0", ["key 'inference.taux'", "did you mean 'tau'?"]),
    ("unknown section", r"^\[user\]$", "[usr]", ["key 'usr'", "did you mean 'user'?"]),
    ("missing key", r"^tau = 1.0\n", "", ["key 'inference.tau'", "missing required key of InferenceParams"]),
    ("out of range", r"^tau = 1.0$", "tau = -1", ["key 'inference.tau' = -1.0", "(0, inf]"]),
    ("open bound", r"^conv_p = 0.9$", "conv_p = 1.0", ["inference.conv_p", "(0, 1)"]),
    ("string for real", r"^tau = 1.0$", 'tau = "1.0"', ["inference.tau", "wrong type str", "a number"]),
    ("bool for real", r"^tau = 1.0$", "tau = true", ["inference.tau", "wrong type bool"]),
    ("number for flag", r"^pairwise = false$", "pairwise = 0", ["inference.pairwise", "a boolean"]),
    (
        "cross-field rule",
        r"^wrong_goal_reward = -10.0$",
        "wrong_goal_reward = 0.0",
        ["inference.wrong_goal_reward, inference.step_reward", "must be below step_reward"],
    ),
    (
        "user rule",
        r"^tnr = 0.565$",
        "tnr = 0.2",
        ["user.tpr, user.tnr", "tpr + tnr must exceed 1"],
    ),
    ("table for value", r"^tau = 1.0$", "tau = {x = 1}", ["inference.tau", "not a table"]),
    ("config choice", r'^strategy = "greedy"$', 'strategy = "gredy"', ["config.strategy", "must be one of"]),
    ("config integer", r"^n = 5$", "n = 5.0", ["config.n", "must be an integer"]),
    ("config unknown", r"^n = 5$", "n = 5\nm = 3", ["config.m", "unknown key"]),
    ("config missing", r"^n = 5\n", "", ["config.n", "missing required key"]),
    ("unknown kind", r'^kind = "errp"$', 'kind = "erp"', ["key 'kind' = 'erp'", "unknown kind"]),
    ("bad dtype", r'^dtype = "float32"$', 'dtype = "float16"', ["key 'dtype' = 'float16'"]),
    ("syntax", r"^tau = 1.0$", "tau = = 1.0", ["is not valid TOML", "line"]),
    (
        "batch axis",
        r"^tau = 1.0$",
        "tau = [1.0, 2.0]",
        ["inference.tau", "must be a scalar (a file holds one"],
    ),
    ("overflow", r"^tau = 1.0$", "tau = 1e300", ["inference.tau", "overflows float32"]),
    ("kind not a string", r'^kind = "errp"$', 'kind = ["errp"]', ["key 'kind'", "unknown kind"]),
]


@pytest.mark.parametrize(("what", "pattern", "replacement", "fragments"), CASES, ids=[c[0] for c in CASES])
def test_every_mistake_is_named(errp_text, tmp_path, what, pattern, replacement, fragments):
    path = tmp_path / "bad.toml"
    path.write_text(_edit(errp_text, pattern, replacement))
    with pytest.raises(paramfile.ParamFileError) as info:
        documents.load(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    for fragment in fragments:
        assert fragment in message, message


def test_missing_section(tmp_path):
    text = documents.dumps(documents.defaults("filters"))
    start = text.index("[cascade.sense]")
    text = text[:start]  # drops cascade.sense and what follows it
    path = tmp_path / "f.toml"
    path.write_text(text)
    with pytest.raises(paramfile.ParamFileError, match=r"cascade.sense': missing required section"):
        documents.load(path)


def test_shapes_and_nested_rules(tmp_path):
    """A vector of the wrong length, a rule inside a nested section, a shape rule across fields."""
    text = documents.dumps(documents.defaults("pick-place"))
    bad = _edit(text, r"^q0_rad = \[.*\]$", "q0_rad = [0.0, 1.0]")
    with pytest.raises(paramfile.ParamFileError, match=r"start.q0_rad.*trailing shape \(7\)"):
        documents.loads(bad, "p.toml")
    bad = _edit(text, r"^sphere_centers_m = \[\]$", "sphere_centers_m = [[0.0, 0.0, 1.0]]")
    with pytest.raises(paramfile.ParamFileError, match=r"ik.sphere_centers_m, ik.sphere_radii_m.*one radius"):
        documents.loads(bad, "p.toml")
    bad = _edit(text, r"^dt_s = 0.015625$", "dt_s = 0.02")
    with pytest.raises(paramfile.ParamFileError, match=r"ik_dt_s.*mi.dt_s / control_per_filter"):
        documents.loads(bad, "p.toml")
    good = _edit(
        text,
        r"^sphere_centers_m = \[\]\nsphere_radii_m = \[\]$",
        "sphere_centers_m = [[0.0, 0.0, 1.0]]\nsphere_radii_m = [0.1]",
    )
    doc = documents.loads(good, "p.toml")
    assert doc.params.ik.sphere_centers_m.shape == (1, 3)


def test_wrong_kind_refused(tmp_path):
    path = tmp_path / "e.toml"
    documents.save(documents.defaults("errp"), path)
    with pytest.raises(paramfile.ParamFileError, match=r"this command needs a 'filters' file"):
        documents.load(path, kind="filters")


def test_cli_show_and_check(tmp_path, capsys):
    assert main(["params", "show", "jaquier-sweep"]) == 0
    text = capsys.readouterr().out
    assert 'kind = "errp"' in text
    path = tmp_path / "s.toml"
    path.write_text(text)
    assert main(["params", "check", str(path)]) == 0
    assert "valid 'errp' parameter file" in capsys.readouterr().out
    path.write_text(text.replace("conv_p = 0.9", "conv_p = 2.0"))
    assert main(["params", "check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "inference.conv_p" in err and "= 2.0" in err
