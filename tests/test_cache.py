"""The command line's persistent compilation cache (bcijax.cache): reuse, byte-identical results, its
key (another CPU or version never reads an entry), concurrent writers, ``--no-cache``, info and clear.

The study runs are real ``bcijax`` processes (the cache is a property of a process's start), on the
smallest study, ``gillini-fig4`` (six programs).
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from bcijax import cache

STUDY = "gillini-fig4"
TIME_LINE = re.compile(r"\((\d+) programs compiled, (\d+) from the cache\)")


def _env(root: Path | None = None) -> dict:
    # the suite's own JAX cache is not the command line's
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "BCIJAX_CACHE"))}
    env["BCIJAX_PROGRESS"] = "0"
    if root is not None:
        env[cache.ENV] = str(root)
    return env


def _bcijax(*args, env: dict) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "bcijax.cli", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _finish(proc: subprocess.Popen) -> str:
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out
    return out


def _counts(out: str) -> tuple[int, int]:
    """(programs compiled, programs loaded from the cache) from a study's closing line."""
    found = TIME_LINE.search(out)
    assert found, out
    return int(found.group(1)), int(found.group(2))


def _tables(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.csv"))}


def test_concurrent_writers_then_a_run_that_compiles_nothing(tmp_path):
    """Two processes fill the same empty cache at once (the main job's two workers): both finish with the
    same tables; a third run then loads every program, compiles none, and writes byte-identical tables."""
    root = tmp_path / "xla"
    procs = [_bcijax("study", "run", STUDY, "--out", str(tmp_path / n), env=_env(root)) for n in "ab"]
    outs = [_finish(p) for p in procs]
    assert _tables(tmp_path / "a") and _tables(tmp_path / "a") == _tables(tmp_path / "b")
    programs = max(sum(_counts(o)) for o in outs)  # compiled, or loaded from what the other stored
    assert programs > 0
    third = _finish(_bcijax("study", "run", STUDY, "--out", str(tmp_path / "c"), env=_env(root)))
    assert _counts(third) == (0, programs)
    assert _tables(tmp_path / "c") == _tables(tmp_path / "a")
    held = cache.info(root)
    # every program the study compiled is stored (and those compiled before its clock started)
    assert held.partitions == 1 and held.entries >= programs and held.bytes > 0
    assert held.current == cache.partition(root)


def test_no_cache_writes_nothing_and_compiles_everything(tmp_path):
    root = tmp_path / "xla"
    out = _finish(_bcijax("study", "run", STUDY, "--no-cache", "--out", str(tmp_path / "a"), env=_env(root)))
    compiled, hits = _counts(out)
    assert compiled > 0 and hits == 0
    assert cache.info(root).entries == 0


@pytest.mark.parametrize(
    "change",
    [
        ("cpu_features", lambda: "x86_64 | Some Other CPU | avx512f sse2"),
        ("sources_digest", lambda: "0" * 64),
    ],
)
def test_partition_changes_with_cpu_and_sources(monkeypatch, tmp_path, change):
    before = cache.partition(tmp_path)
    monkeypatch.setattr(cache, *change)
    assert cache.partition(tmp_path) != before


def test_partition_changes_with_versions(monkeypatch, tmp_path):
    import importlib.metadata

    before = cache.partition(tmp_path)
    real = importlib.metadata.version
    for package in ("jax", "jaxlib", "bcijax"):
        monkeypatch.setattr(
            importlib.metadata, "version", lambda name, p=package: "0.0.0" if name == p else real(name)
        )
        assert cache.partition(tmp_path) != before, package
    monkeypatch.setattr(importlib.metadata, "version", real)
    assert cache.partition(tmp_path) == before


def test_sources_digest_does_not_depend_on_the_clone_path(tmp_path):
    """The same sources in two clones digest alike; one changed byte changes the digest."""
    import shutil

    package = Path(cache.__file__).resolve().parent
    for clone in ("a", "b"):
        shutil.copytree(package, tmp_path / clone / "bcijax", ignore=shutil.ignore_patterns("__pycache__"))
    a, b = tmp_path / "a" / "bcijax", tmp_path / "b" / "bcijax"
    assert cache.digest_of([a]) == cache.digest_of([b])
    assert cache.digest_of([package]) == cache.digest_of([a])
    (b / "cache.py").write_text((b / "cache.py").read_text() + "\n")
    assert cache.digest_of([a]) != cache.digest_of([b])


def test_entry_of_another_version_is_not_read(tmp_path, monkeypatch):
    """An entry made under one partition key is invisible under another (a changed version or CPU)."""
    root = tmp_path / "xla"
    folder = cache.partition(root)
    folder.mkdir(parents=True)
    (folder / "KEY").write_text("old\n")
    (folder / "jit_f-abc-cache").write_bytes(b"x" * 10)
    monkeypatch.setattr(cache, "cpu_features", lambda: "another CPU")
    assert cache.partition(root) != folder
    assert cache.info(root).current_entries == 0 and cache.info(root).entries == 1


def test_info_clear_and_prune(tmp_path, monkeypatch):
    root = tmp_path / "xla"
    for k in range(cache.KEEP_PARTITIONS + 2):
        folder = root / f"p{k}"
        folder.mkdir(parents=True)
        (folder / "KEY").write_text(f"{k}\n")
        os.utime(folder / "KEY", (1_000_000 + k, 1_000_000 + k))  # p0 the least recently used
        (folder / "jit_f-abc-cache").write_bytes(b"x" * 100)
    (root / "not-ours").mkdir()  # a folder without a KEY file is left alone
    held = cache.info(root)
    assert (held.partitions, held.entries, held.bytes) == (
        cache.KEEP_PARTITIONS + 2,
        cache.KEEP_PARTITIONS + 2,
        500,
    )
    monkeypatch.setattr(cache, "_update_jax", lambda **_: None)  # this process's JAX keeps its settings
    monkeypatch.setattr(os, "environ", dict(os.environ))  # and its environment (enable() sets JAX_*)
    used = cache.enable(root)
    kept = {p.name for p in root.iterdir()}
    assert used.name in kept and "not-ours" in kept
    assert "p0" not in kept and "p1" not in kept and "p2" not in kept  # only the most recently used stay
    assert len(kept - {"not-ours"}) == cache.KEEP_PARTITIONS
    assert cache.clear(root) == cache.KEEP_PARTITIONS - 1
    assert {p.name for p in root.iterdir()} == {"not-ours"}


def test_cache_commands(tmp_path):
    root = tmp_path / "xla"
    info = subprocess.run(
        [sys.executable, "-m", "bcijax.cli", "cache", "info", "--cache-dir", str(root)],
        capture_output=True, text=True, env=_env(), check=True,
    ).stdout  # fmt: skip
    assert str(root) in info and "0 compiled programs" in info
    off = subprocess.run(
        [sys.executable, "-m", "bcijax.cli", "cache", "info"], capture_output=True, text=True, env=_env("off")
    )
    assert off.returncode == 0 and "off" in off.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "bcijax.cli", "study", "run", STUDY, "--cache-dir"],
        capture_output=True, text=True, env=_env(root),
    )  # fmt: skip
    assert bad.returncode == 2 and "--cache-dir needs a folder" in bad.stderr


def test_default_root_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv(cache.ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache.default_root() == tmp_path / "bcijax" / "xla"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache.default_root() == Path.home() / ".cache" / "bcijax" / "xla"
    monkeypatch.setenv(cache.ENV, str(tmp_path / "mine"))
    assert cache.default_root() == tmp_path / "mine"
    monkeypatch.setenv(cache.ENV, "off")
    assert cache.default_root() is None
