"""The persistent XLA compilation cache of the command line and the studies.

A compiled program is stored on disk the first time it is compiled and loaded from there by every later
process that compiles the same program, so a second run of a study compiles nothing. The cache is JAX's
own (``jax_compilation_cache_dir``, an LRU cache of files); this module chooses where it lives, what
else keys it, its size bound, and reports on it (``bcijax cache info|clear``).

Where: ``--cache-dir DIR``, else ``$BCIJAX_CACHE_DIR``, else ``$XDG_CACHE_HOME/bcijax/xla``, else
``~/.cache/bcijax/xla``. ``--no-cache`` (or ``BCIJAX_CACHE_DIR=off``) turns it off.

What keys an entry. JAX hashes the program (its StableHLO), the jaxlib version, the XLA flags
(``XLA_FLAGS``), the compile options and the devices' topology. It does not hash the CPU's instruction-set
features (XLA:CPU compiles for the host's; the CPU platform version is the constant ``"cpu"``: an entry
made on an AVX-512 machine would load on one without AVX-512), the jax Python package's version, or
bcijax's. Those go into the name of a subfolder (:func:`partition`), so that another CPU, another
jax/jaxlib/bcijax version or other bcijax sources never read an entry made by the first.

Concurrent processes (the main job runs studies side by side; Dask workers share a machine): JAX's LRU
cache holds a file lock (the ``filelock`` package) around every read and write once a size bound is
set, which it always is here, so a process never reads a half-written entry.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
from pathlib import Path
from typing import NamedTuple

from bcijax.errors import BcijaxError

#: the environment variable that names the cache's folder (``off``: no cache)
ENV = "BCIJAX_CACHE_DIR"
#: set beside JAX's own variables when :func:`enable` set them (a JAX cache configured by someone else,
#: e.g. the test suite's, is left alone unless the cache is named explicitly)
_OURS = "BCIJAX_CACHE_ENABLED"
#: the cache's default size bound; the least recently used entries are removed past it
MAX_BYTES = 2 * 1024**3
#: subfolders kept (the most recently used); older ones (other versions, other sources) are removed
KEEP_PARTITIONS = 3
_OFF = ("off", "none", "0", "")


class CacheError(BcijaxError):
    """The cache's folder cannot be used."""


def default_root() -> Path | None:
    """The cache's root folder from the environment (:data:`ENV`, ``XDG_CACHE_HOME``, ``~/.cache``);
    None when :data:`ENV` says ``off``."""
    named = os.environ.get(ENV)
    if named is not None:
        return None if named.strip().lower() in _OFF else Path(named).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "bcijax" / "xla"


def cpu_features() -> str:
    """The CPU's model and instruction-set flags (``/proc/cpuinfo``; elsewhere what :mod:`platform` says)."""
    info = Path("/proc/cpuinfo")
    model, flags = "", ""
    if info.exists():
        for line in info.read_text(errors="replace").splitlines():
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("model name", "Model") and not model:
                model = value.strip()
            elif key in ("flags", "Features") and not flags:
                flags = " ".join(sorted(value.split()))
    return f"{platform.machine()} | {model or platform.processor()} | {flags}"


@functools.lru_cache(maxsize=1)
def sources_digest() -> str:
    """SHA-256 of bcijax's Python sources (the library, the studies and the hardware package,
    :func:`digest_of`): the same code in another clone gives the same digest."""
    import bcijax

    roots = {Path(bcijax.__file__).resolve().parent}
    for extra in ("bcijax.studies", "bcijax.hardware"):
        try:
            module = __import__(extra, fromlist=["__file__"])
            roots.add(Path(module.__file__).resolve().parent)
        except ImportError:
            pass
    return digest_of(roots)


def digest_of(roots) -> str:
    """SHA-256 of the ``*.py`` files under ``roots``, each named by its path below its root (with the
    root's own name): independent of where the roots lie."""
    h = hashlib.sha256()
    for root in sorted(Path(r) for r in roots):
        for path in sorted(root.rglob("*.py")):
            h.update(f"{root.name}/{path.relative_to(root).as_posix()}".encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def partition_key() -> str:
    """What the cache's subfolder stands for, as text: everything JAX's own key leaves out."""
    from importlib.metadata import version

    return "\n".join(
        [
            f"jax {version('jax')}",
            f"jaxlib {version('jaxlib')}",
            f"bcijax {version('bcijax')} sources {sources_digest()}",
            f"cpu {cpu_features()}",
        ]
    )


def partition(root: Path) -> Path:
    """The subfolder of ``root`` for this jax/jaxlib/bcijax version, these sources and this CPU."""
    return root / hashlib.sha256(partition_key().encode()).hexdigest()[:16]


def enable(root: Path | None, max_bytes: int = MAX_BYTES, explicit: bool = True) -> Path | None:
    """Turn the persistent cache on in :func:`partition` of ``root`` (None: off), for this process and the
    processes it starts (through JAX's environment variables). Must run before the first compilation;
    returns the folder used. Unless ``explicit`` (the folder or ``off`` named by an option or
    :data:`ENV`), a JAX cache the environment already configures (``JAX_COMPILATION_CACHE_DIR``, set by
    someone else) is left as it is, and its folder returned."""
    theirs = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if not explicit and theirs and os.environ.get(_OURS) != "1":
        return Path(theirs)
    if root is None:
        os.environ["JAX_ENABLE_COMPILATION_CACHE"] = "false"
        _update_jax(jax_enable_compilation_cache=False)
        return None
    folder = partition(root)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "KEY").write_text(partition_key() + "\n")  # its time: when this subfolder was last used
    except OSError as exc:
        raise CacheError(f"--cache-dir {root}: cannot write the cache there ({exc.strerror})") from None
    _prune(root)
    settings = {
        "jax_enable_compilation_cache": True,
        "jax_compilation_cache_dir": str(folder),
        # every program, however quick to compile: a second run then compiles nothing
        "jax_persistent_cache_min_compile_time_secs": 0.0,
        "jax_persistent_cache_min_entry_size_bytes": 0,
        # a bound enables JAX's LRU eviction and its file lock (safe under concurrent processes)
        "jax_compilation_cache_max_size": int(max_bytes),
    }
    for name, value in settings.items():
        os.environ[name.upper()] = str(value).lower() if isinstance(value, bool) else str(value)
    os.environ[_OURS] = "1"
    _update_jax(**settings)
    return folder


def _partitions(root: Path) -> list[Path]:
    """The subfolders this module made in ``root`` (those with a ``KEY`` file), most recently used first."""
    found = [p for p in root.iterdir() if (p / "KEY").is_file()] if root.is_dir() else []
    return sorted(found, key=lambda p: (p / "KEY").stat().st_mtime, reverse=True)


def _prune(root: Path) -> None:
    """Remove all but the :data:`KEEP_PARTITIONS` most recently used subfolders: the total size stays
    within ``KEEP_PARTITIONS * max_bytes``."""
    import shutil

    for stale in _partitions(root)[KEEP_PARTITIONS:]:
        shutil.rmtree(stale, ignore_errors=True)


def _update_jax(**settings) -> None:
    import sys

    if "jax" in sys.modules:  # already imported: its flags read the environment at import
        import jax

        for name, value in settings.items():
            jax.config.update(name, value)


class Info(NamedTuple):
    """What a cache's root folder holds."""

    root: Path
    partitions: int  # subfolders (one per CPU / version / sources combination)
    current: Path  # this process's subfolder (:func:`partition`)
    entries: int  # compiled programs in all subfolders
    current_entries: int  # compiled programs in this process's subfolder
    bytes: int  # their size on disk, all subfolders


def _entries(folder: Path) -> list[Path]:
    return list(folder.glob("*-cache")) if folder.is_dir() else []


def info(root: Path) -> Info:
    """The contents of the cache at ``root``."""
    folders = _partitions(root)
    files = [f for p in folders for f in _entries(p)]
    current = partition(root)
    return Info(
        root=root,
        partitions=len(folders),
        current=current,
        entries=len(files),
        current_entries=len(_entries(current)),
        bytes=sum(f.stat().st_size for f in files),
    )


def clear(root: Path) -> int:
    """Remove every subfolder of the cache at ``root`` (only what this module made there: folders with a
    ``KEY`` file); returns the number of compiled programs removed."""
    import shutil

    removed = 0
    for folder in _partitions(root):
        removed += len(_entries(folder))
        shutil.rmtree(folder)
    return removed
