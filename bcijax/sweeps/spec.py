"""Sweep specs: which objective, on which base parameters, varying which leaves, over which design.

A spec is a TOML file::

    objective = "errp-episode"      # a registered trial function (bcijax.sweeps.objectives)
    base = "errp.toml"              # optional: a parameter file of the objective's kind (relative to
                                    # the spec); default: the kind's defaults
    trials = 64                     # trials per point
    seed = 0                        # trial t of every point uses key fold_in(PRNGKey(seed), t)
    chunk = 256                     # optional: (point, trial) pairs per compiled call

    [design]
    kind = "grid"                   # grid | list | random | sobol
    points = 16                     # random and sobol only

    [vary]                          # any real leaf of the document, by key path
    "inference.tau" = {values = [0.5, 1.0, 2.0]}            # grid or list
    "inference.conv_p" = {lo = 0.8, hi = 0.98, num = 4}     # grid: num points from lo to hi
    # random / sobol: {lo = ..., hi = ..., log = false}

``grid`` is the Cartesian product (the first leaf varies slowest); ``list`` zips equal-length value
lists; ``random`` draws uniformly (log-uniformly with ``log = true``) from a NumPy generator seeded by
``seed``; ``sobol`` is scipy's scrambled Sobol sequence. A tuning spec adds a ``[tune]`` table
(:mod:`bcijax.tuning`). Every mistake raises :class:`~bcijax.paramfile.ParamFileError` naming the
file, the key and the rule.
"""

from __future__ import annotations

import difflib
import functools
import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from bcijax import documents, paramfile
from bcijax.sweeps import objectives

DESIGNS = ("grid", "list", "random", "sobol", "bounds")
_TOP = ("objective", "base", "trials", "seed", "chunk", "design", "vary", "tune")
MAX_ITEMS = 50_000_000


class Vary(NamedTuple):
    """One varied leaf."""

    path: str  # dotted key path into the document
    values: tuple[float, ...] | None  # grid/list: explicit values
    lo: float | None
    hi: float | None
    num: int | None  # grid: number of values from lo to hi
    log: bool  # log-spaced (grid) or log-uniform (random, sobol)


class Spec(NamedTuple):
    """A parsed, validated sweep spec."""

    file: str
    objective: str
    base: documents.Document
    vary: tuple[Vary, ...]
    design: str
    n_points: int | None  # random/sobol
    trials: int
    seed: int
    chunk: int | None
    tune: Mapping[str, Any]  # the [tune] table (validated by bcijax.tuning), {} for a sweep
    raw: Mapping[str, Any]  # the spec as read (for the hash)


def _err(file: str, path: str, value: object, rule: str) -> paramfile.ParamFileError:
    return paramfile.ParamFileError(file, path, value, rule)


def _count(
    file: str, raw: Mapping, key: str, lo: int, default: int | None = None, hi: int | None = None
) -> int | None:
    if key not in raw:
        return default
    value = raw[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        rule = f"must be an integer >= {lo}" if hi is None else f"must be an integer in [{lo}, {hi}]"
        raise _err(file, key, value, rule)
    return value


def _number(file: str, path: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise _err(file, path, value, "must be a finite number")
    return float(value)


def _vary(file: str, path: str, raw: object, design: str, leaves: list[str]) -> Vary:
    where = f"vary.{path}"
    if path not in leaves:
        near = difflib.get_close_matches(path, leaves, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise _err(file, where, paramfile.NO_VALUE, f"is not a real leaf of the base document{hint}")
    if not isinstance(raw, Mapping):
        raise _err(file, where, raw, "must be a table: {values = [...]} or {lo = ..., hi = ..., num = ...}")
    allowed = {"grid": {"values", "lo", "hi", "num", "log"}, "list": {"values"}}.get(
        design, {"lo", "hi", "log"}
    )
    for key in raw:
        if key not in allowed:
            raise _err(
                file, f"{where}.{key}", raw[key], f"not allowed in a {design!r} design ({sorted(allowed)})"
            )
    log = raw.get("log", False)
    if not isinstance(log, bool):
        raise _err(file, f"{where}.log", log, "must be true or false")
    if "values" in raw:
        values = raw["values"]
        if not isinstance(values, list) or not values:
            raise _err(file, f"{where}.values", values, "must be a non-empty array of numbers")
        vals = tuple(_number(file, f"{where}.values", v) for v in values)
        return Vary(path, vals, None, None, None, log)
    for key in ("lo", "hi"):
        if key not in raw:
            raise _err(file, f"{where}.{key}", paramfile.NO_VALUE, "missing (or give values = [...])")
    lo, hi = _number(file, f"{where}.lo", raw["lo"]), _number(file, f"{where}.hi", raw["hi"])
    if not lo < hi:
        raise _err(file, where, {"lo": lo, "hi": hi}, "lo must be below hi")
    if log and lo <= 0:
        raise _err(file, f"{where}.lo", lo, "must be > 0 with log = true")
    num = None
    if design == "grid":
        num = raw.get("num")
        if isinstance(num, bool) or not isinstance(num, int) or num < 1:
            raise _err(file, f"{where}.num", num, "a grid from lo to hi needs num, an integer >= 1")
    return Vary(path, None, lo, hi, num, log)


def parse(
    raw: Mapping[str, Any],
    file: str = "<spec>",
    root: Path | None = None,
    base: documents.Document | None = None,
) -> Spec:
    """Validate a spec mapping (``root``: where a relative ``base`` path is found; ``base``: a document
    to use instead of a ``base`` file, e.g. a study's ``--params``)."""
    for key in raw:
        if key not in _TOP:
            near = difflib.get_close_matches(key, _TOP, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise _err(file, key, paramfile.NO_VALUE, f"unknown key{hint} (valid keys: {', '.join(_TOP)})")
    if "objective" not in raw:
        raise _err(
            file, "objective", paramfile.NO_VALUE, f"missing: one of {', '.join(objectives.OBJECTIVES)}"
        )
    objective = objectives.get(raw["objective"], file)
    if base is not None:
        if "base" in raw:
            raise _err(file, "base", raw["base"], "give a base file or a base document, not both")
        if base.kind != objective.kind:
            raise _err(
                file, "objective", objective.name, f"needs a {objective.kind!r} base, got {base.kind!r}"
            )
    elif "base" in raw:
        if not isinstance(raw["base"], str):
            raise _err(file, "base", raw["base"], "must be the path of a parameter file")
        base_path = Path(raw["base"])
        if not base_path.is_absolute() and root is not None:
            base_path = root / base_path
        if not base_path.is_file():
            raise _err(file, "base", raw["base"], f"no such parameter file ({base_path})")
        base = documents.load(base_path, kind=objective.kind)
    else:
        base = documents.defaults(objective.kind)
    trials = _count(file, raw, "trials", 1)
    if trials is None:
        raise _err(file, "trials", paramfile.NO_VALUE, "missing: the trials per point (an integer >= 1)")
    seed = _count(file, raw, "seed", 0, default=0, hi=2**32 - 1)  # a uint32 PRNG seed
    chunk = _count(file, raw, "chunk", 1)
    design_raw = raw.get("design", {"kind": "bounds" if "tune" in raw else "grid"})
    if not isinstance(design_raw, Mapping):
        raise _err(file, "design", design_raw, "must be a table with kind = grid | list | random | sobol")
    for key in design_raw:
        if key not in ("kind", "points"):
            raise _err(file, f"design.{key}", design_raw[key], "unknown key (valid keys: kind, points)")
    design = design_raw.get("kind", "grid")
    if design not in DESIGNS:
        raise _err(file, "design.kind", design, f"must be one of {list(DESIGNS[:4])}")
    n_points = _count(file, design_raw, "points", 1)
    if design in ("random", "sobol") and n_points is None:
        raise _err(file, "design.points", paramfile.NO_VALUE, f"a {design} design needs points (>= 1)")
    if design == "bounds" and "tune" not in raw:
        raise _err(file, "design.kind", design, "bounds (lo and hi only) is the design of a tuning spec")
    if design in ("grid", "list", "bounds") and n_points is not None:
        raise _err(file, "design.points", n_points, f"a {design} design takes its points from vary")
    vary_raw = raw.get("vary", {})
    if not isinstance(vary_raw, Mapping):
        raise _err(file, "vary", vary_raw, 'must be a table of "key.path" = {...}')
    leaves = documents.leaf_paths(base)
    vary = tuple(_vary(file, path, v, design, leaves) for path, v in vary_raw.items())
    for v in vary:
        if v.path in objective.fixed:
            rule = (
                f"is fixed by the {objective.name!r} objective's protocol: change it in the base file's kind"
            )
            raise _err(
                file, f"vary.{v.path}", paramfile.NO_VALUE, rule + " only with the protocol (not swept)"
            )
    if design in ("random", "sobol") and not vary:
        raise _err(file, "vary", {}, f"a {design} design needs at least one leaf to vary")
    if design == "list":
        lengths = {len(v.values) for v in vary}
        if len(lengths) > 1:
            raise _err(file, "vary", sorted(lengths), "a list design needs value lists of one length")
    tune = raw.get("tune", {})
    if not isinstance(tune, Mapping):
        raise _err(file, "tune", tune, "must be a table")
    spec = Spec(file, objective.name, base, vary, design, n_points, trials, seed, chunk, tune, raw)
    items = max(1, len(points(spec))) * trials
    if items > MAX_ITEMS:
        raise _err(file, "trials", trials, f"points x trials = {items} exceeds {MAX_ITEMS}")
    return spec


def load(path: str | Path) -> Spec:
    """Read and validate a spec file."""
    path = Path(path)
    return parse(paramfile.read_toml(path), str(path), path.parent)


def _grid_values(v: Vary) -> np.ndarray:
    if v.values is not None:
        return np.asarray(v.values, np.float64)
    if v.log:
        return np.geomspace(v.lo, v.hi, v.num)
    return np.linspace(v.lo, v.hi, v.num)


def points(spec: Spec) -> np.ndarray:
    """(P, V) float64: the design's points (one column per varied leaf; P = 1, V = 0 without vary)."""
    if not spec.vary:
        return np.zeros((1, 0))
    if spec.design == "bounds":  # a tuning spec: its one point is the base document
        return np.zeros((0, len(spec.vary)))
    if spec.design == "grid":
        grids = np.meshgrid(*[_grid_values(v) for v in spec.vary], indexing="ij")
        return np.stack([g.reshape(-1) for g in grids], axis=1)
    if spec.design == "list":
        return np.stack([np.asarray(v.values, np.float64) for v in spec.vary], axis=1)
    d, n = len(spec.vary), spec.n_points
    if spec.design == "random":
        unit = np.random.default_rng(spec.seed).random((n, d))
    else:
        from scipy.stats import qmc

        unit = qmc.Sobol(d, scramble=True, seed=spec.seed).random(n)
    lo = np.array([np.log(v.lo) if v.log else v.lo for v in spec.vary])
    hi = np.array([np.log(v.hi) if v.log else v.hi for v in spec.vary])
    x = lo + unit * (hi - lo)
    logs = np.array([v.log for v in spec.vary])
    return np.where(logs, np.exp(x), x)


def point_documents(spec: Spec, pts: np.ndarray) -> list[documents.Document]:
    """One validated document per point: the base with the varied leaves set (a named error otherwise)."""
    base = documents.to_mapping(spec.base)
    docs = []
    for i, row in enumerate(pts):
        mapping = json.loads(json.dumps(base))
        for v, value in zip(spec.vary, row, strict=True):
            documents.replace_leaf(mapping, v.path, float(value))
        docs.append(documents.from_mapping(mapping, f"{spec.file} (point {i})", spec.base.kind))
    return docs


def stack(docs: list[documents.Document]) -> Any:
    """The points' params as one pytree with a leading point axis (NumPy leaves)."""
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *[d.params for d in docs])


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """SHA-256 of bcijax's installed Python sources and the JAX/jaxlib versions: results computed by
    other code are not resumed into."""
    import jaxlib

    import bcijax

    h = hashlib.sha256(f"jax {jax.__version__} jaxlib {jaxlib.__version__}".encode())
    for path in sorted(Path(bcijax.__file__).parent.rglob("*.py")):
        h.update(path.as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def digest(spec: Spec, pts: np.ndarray, version: str) -> str:
    """SHA-256 of the spec as read, the base document, the points, the trials and seed, the package
    version and :func:`code_digest`: a results folder belongs to exactly one of these."""
    payload = {
        "spec": spec.raw,
        "base": documents.to_mapping(spec.base),
        "points": np.asarray(pts).tolist(),
        "trials": spec.trials,
        "seed": spec.seed,
        "chunk": spec.chunk,
        "version": version,
        "code": code_digest(),
    }
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()
