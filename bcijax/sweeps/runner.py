"""Running a sweep: (point, trial) pairs in fixed-size chunks through one compiled function, committed
chunk by chunk so that a killed sweep resumes exactly.

Work items are the P x T pairs in point-major order; chunk ``c`` holds items ``[c C, (c + 1) C)``, the
last padded by repeating its last item (one executable for every chunk). Trial ``t`` of every point uses
the key ``fold_in(PRNGKey(seed), t)``: common random numbers across points, so that differences between
points are not sampling noise.

Results folder::

    manifest.json        spec digest (spec, base document, points, version), sizes, status
    chunks/00000.parquet one file per committed chunk (written to a temporary name, then renamed)
    trials.parquet       one row per (point, trial): point, trial, every varied leaf, every metric
    points.parquet       one row per point: varied leaves, per metric mean, lo, hi (95% CI), n; per
                         censored time (Objective.censored) its Kaplan-Meier median and restricted
                         mean with their 95% CIs (:func:`censored_columns`)
    sweep.png            the figure (bcijax.sweeps.figures)

A chunk's rows depend only on its items (the same compiled function on one device), so an interrupted
and resumed sweep, or one run on a Dask cluster, gives tables equal bit for bit to an uninterrupted
local run. A folder made by another spec is refused (:class:`SweepMismatch`).
"""

from __future__ import annotations

import functools
import json
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from bcijax import documents, survival
from bcijax.errors import BcijaxError
from bcijax.stats import mean_ci
from bcijax.sweeps import objectives
from bcijax.sweeps import spec as specs

DEFAULT_CHUNK = 256


class SweepMismatch(BcijaxError):
    """The results folder belongs to another spec (or another bcijax version)."""


class ChunkTask(NamedTuple):
    """Everything one chunk needs, as plain data (picklable for a Dask worker)."""

    objective: str
    base: dict  # documents.to_mapping of the base document (its config is the static structure)
    params: Any  # the items' params pytree, NumPy leaves with a leading item axis (C, ...)
    point: np.ndarray  # (C,) int, the point of each item (padded)
    trial: np.ndarray  # (C,) int, the trial of each item (padded)
    seed: int
    valid: int  # the first `valid` items are real, the rest padding


@functools.lru_cache(maxsize=8)
def _compiled(objective: str, base_json: str) -> Callable:
    """``jit(vmap(trial))`` of an objective for one base config, kept per process (a worker compiles
    once per chunk shape)."""
    base = documents.from_mapping(json.loads(base_json), "<base>")
    obj = objectives.get(objective)
    trial = obj.build(base)
    return trial if obj.batched else jax.jit(jax.vmap(trial))


@jax.jit
def _fold(seed: jax.Array, trial: jax.Array) -> jax.Array:
    root = jax.random.PRNGKey(seed)
    return jax.vmap(lambda t: jax.random.fold_in(root, t))(trial)


def item_keys(seed: int, trial: np.ndarray) -> jax.Array:
    """(C, 2) uint32: the key of each item's trial, ``fold_in(PRNGKey(seed), t)``."""
    return _fold(jnp.asarray(seed, jnp.uint32), jnp.asarray(trial, jnp.uint32))


def compute_chunk(task: ChunkTask, device: jax.Device | None = None) -> dict[str, np.ndarray]:
    """The metrics of a chunk's items, ``{metric: (valid,) float64}`` (plus point and trial).

    Runs with 64-bit JAX types exactly when the base document is float64, whatever the process's
    ``jax_enable_x64`` says (a test process, a Dask worker), so that a chunk's rows do not depend on
    where it ran."""
    with jax.enable_x64(task.base["dtype"] == "float64"):
        fn = _compiled(task.objective, json.dumps(task.base, sort_keys=True))
        params, keys = task.params, item_keys(task.seed, task.trial)
        if device is not None:
            params, keys = jax.device_put((params, keys), device)
        out = jax.device_get(fn(params, keys))
    rows = {"point": task.point[: task.valid], "trial": task.trial[: task.valid]}
    rows.update({k: np.asarray(v, np.float64)[: task.valid] for k, v in sorted(out.items())})
    return rows


class Plan(NamedTuple):
    """A sweep's work, ready to run."""

    spec: specs.Spec
    digest: str
    points: np.ndarray  # (P, V) the design's values
    params: Any  # the points' params (P, ...)
    chunk: int
    n_chunks: int
    base: dict  # documents.to_mapping(spec.base), what each chunk task carries

    def task(self, c: int) -> ChunkTask:
        n = len(self.points) * self.spec.trials
        items = np.arange(c * self.chunk, min(n, (c + 1) * self.chunk))
        valid = len(items)
        items = np.concatenate([items, np.full(self.chunk - valid, items[-1])])
        point, trial = np.divmod(items, self.spec.trials)
        params = jax.tree.map(lambda a: a[point], self.params)  # only this chunk's items travel
        return ChunkTask(self.spec.objective, self.base, params, point, trial, self.spec.seed, valid)


def plan(spec: specs.Spec) -> Plan:
    """Validate every point of the spec's design (a named error for a point outside a rule) and size
    the chunks."""
    pts = specs.points(spec)
    n = len(pts) * spec.trials
    spec = spec._replace(chunk=min(spec.chunk or DEFAULT_CHUNK, n))  # no chunk larger than the work
    return plan_points(spec, pts, specs.point_documents(spec, pts))


def plan_points(spec: specs.Spec, pts: np.ndarray, docs: list[documents.Document]) -> Plan:
    """A plan for explicit points ``pts`` (P, V) and their validated documents. The chunk size is the
    spec's (a tuning run evaluates every generation with one executable)."""
    from bcijax import __version__

    n = len(pts) * spec.trials
    chunk = spec.chunk or min(DEFAULT_CHUNK, n)
    params = specs.stack(docs)
    base = documents.to_mapping(spec.base)
    return Plan(spec, specs.digest(spec, pts, __version__), pts, params, chunk, -(-n // chunk), base)


class Store:
    """The results folder: a manifest and one Parquet file per committed chunk."""

    def __init__(self, out: Path, p: Plan):
        self.out, self.plan = Path(out), p
        self.chunks = self.out / "chunks"

    def open(self) -> None:
        """Create the folder, or check that it belongs to this plan (:class:`SweepMismatch`)."""
        manifest = self.out / "manifest.json"
        if manifest.exists():
            found = json.loads(manifest.read_text())
            if found.get("digest") != self.plan.digest:
                raise SweepMismatch(
                    f"{self.out} holds a sweep of another spec (digest {found.get('digest', '?')[:12]}, "
                    f"spec {found.get('spec_file')!r}); this spec's digest is {self.plan.digest[:12]}: "
                    "use another --out, or delete the folder to start again"
                )
            return
        self.chunks.mkdir(parents=True, exist_ok=True)
        info = {
            "digest": self.plan.digest,
            "spec_file": self.plan.spec.file,
            "objective": self.plan.spec.objective,
            "points": len(self.plan.points),
            "trials": self.plan.spec.trials,
            "chunk": self.plan.chunk,
            "chunks": self.plan.n_chunks,
        }
        _atomic_write(manifest, json.dumps(info, indent=1).encode())

    def path(self, c: int) -> Path:
        return self.chunks / f"{c:05d}.parquet"

    def done(self) -> set[int]:
        return {c for c in range(self.plan.n_chunks) if self.path(c).exists()}

    def commit(self, c: int, rows: dict[str, np.ndarray]) -> None:
        """Write chunk ``c`` atomically (a temporary file, fsync, rename)."""
        frame = pd.DataFrame(rows)
        tmp = self.path(c).with_suffix(".tmp")
        frame.to_parquet(tmp, index=False)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        tmp.replace(self.path(c))

    def trials(self) -> pd.DataFrame:
        frames = [pd.read_parquet(self.path(c)) for c in range(self.plan.n_chunks)]
        return pd.concat(frames, ignore_index=True)


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


class LocalExecutor:
    """Chunks on this machine: one thread per JAX device (``bcijax.batch.use_cpu_cores``), each chunk
    on one device; the devices' first chunks (their compilations) one after the other."""

    name = "local"

    def __init__(self, devices: list | None = None):
        self.devices = list(devices or jax.local_devices())

    def run(self, p: Plan, pending: list[int], commit: Callable[[int, dict], None]) -> None:
        devices = self.devices
        # each device's first chunk (its compilation) runs on this thread, one after the other, so that
        # XLA never compiles from two threads at once; the rest run one thread per device
        first, rest = pending[: len(devices)], pending[len(devices) :]
        for i, c in enumerate(first):
            commit(c, compute_chunk(p.task(c), devices[i]))
        if not rest:
            return
        with ThreadPoolExecutor(len(devices)) as pool:
            futures = {
                c: pool.submit(compute_chunk, p.task(c), devices[i % len(devices)])
                for i, c in enumerate(rest)
            }
            for c in rest:
                commit(c, futures[c].result())

    def close(self) -> None:
        pass


def _progress_enabled() -> bool:
    return os.environ.get("BCIJAX_PROGRESS", "1") != "0"


class SweepResult(NamedTuple):
    out: Path
    trials: pd.DataFrame  # one row per (point, trial)
    points: pd.DataFrame  # one row per point
    resumed_chunks: int  # chunks found committed at the start
    seconds: float


def execute(p: Plan, out: Path, executor=None, progress: bool = True) -> tuple[pd.DataFrame, int]:
    """Run every chunk not yet committed in ``out``; returns the trials table and the count of chunks
    that were already committed."""
    store = Store(out, p)
    store.open()
    done = store.done()
    pending = [c for c in range(p.n_chunks) if c not in done]
    executor = executor or LocalExecutor()
    n_items = len(p.points) * p.spec.trials
    bar = tqdm(
        total=n_items,
        unit="trial",
        desc=f"sweep {p.spec.objective}",
        disable=not (progress and _progress_enabled()),
        initial=sum(min(p.chunk, n_items - c * p.chunk) for c in done),
    )
    points_done = set()

    def commit(c: int, rows: dict) -> None:
        store.commit(c, rows)
        bar.update(len(rows["point"]))
        points_done.update(np.unique(rows["point"]).tolist())
        bar.set_postfix_str(
            f"points {len(points_done)}/{len(p.points)}, chunks {len(store.done())}/{p.n_chunks}"
        )

    try:
        executor.run(p, pending, commit)
    finally:
        bar.close()
    return store.trials(), len(done)


def censored_columns(c: objectives.Censored, limit: float, group: pd.DataFrame) -> dict[str, float]:
    """One point's columns for the censored time ``c`` (its trials ``group``, censored at ``limit``),
    from :mod:`bcijax.survival`, each with ``.lo`` and ``.hi`` (95% CI):

    - ``NAME.restricted_mean``: the area under the Kaplan-Meier curve up to ``limit``. With every
      censoring at the limit it is the mean of ``c.time`` (a censored trial counts the limit); its CI
      comes from Greenwood's variance;
    - ``NAME.km_median``: the Kaplan-Meier median, with Brookmeyer and Crowley's CI; inf where the
      curve (or the CI's band) does not reach 0.5 within the limit (more than half the trials censored).

    The mean of ``c.name`` (over the trials with an event only, e.g. pick-place's ``time_s``) is biased
    low when many trials time out; these two count every trial.
    """
    times = group[c.time].to_numpy(np.float64)
    events = group[c.event].to_numpy(np.float64) > 0.5
    out: dict[str, float] = {}
    for stat, est in (
        ("restricted_mean", survival.restricted_mean(times, events, limit)),
        ("km_median", survival.median(times, events)),
    ):
        out[f"{c.name}.{stat}"] = est.value
        out[f"{c.name}.{stat}.lo"] = est.lo
        out[f"{c.name}.{stat}.hi"] = est.hi
    return out


def tables(p: Plan, raw: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The trials table with the varied leaves as columns, and the per-point table (mean, 95% CI; then
    the objective's censored times, :func:`censored_columns`)."""
    names = [v.path for v in p.spec.vary]
    metrics = [c for c in raw.columns if c not in ("point", "trial")]
    censored = [(c, c.limit(p.spec.base)) for c in objectives.get(p.spec.objective).censored]
    trials = raw.copy()
    for j, name in enumerate(names):
        trials.insert(2 + j, name, p.points[trials.point.to_numpy(), j])
    rows = []
    for point, group in trials.groupby("point", sort=True):
        row: dict[str, object] = {"point": int(point)}
        row.update({name: p.points[int(point), j] for j, name in enumerate(names)})
        row["n"] = len(group)
        for m in metrics:
            ci = mean_ci(group[m].to_numpy())
            row[m] = ci.mean
            row[f"{m}.lo"] = ci.lo
            row[f"{m}.hi"] = ci.hi
        for c, limit in censored:
            row.update(censored_columns(c, limit, group))
        rows.append(row)
    return trials, pd.DataFrame(rows)


def run_sweep(
    spec: specs.Spec, out: Path, executor=None, progress: bool = True, figure: bool = True
) -> SweepResult:
    """Plan, run (or resume) and tabulate a sweep; writes the tables and the figure into ``out``."""
    start = time.perf_counter()
    p = plan(spec)
    raw, resumed = execute(p, Path(out), executor, progress)
    trials, points = tables(p, raw)
    out = Path(out)
    trials.to_parquet(out / "trials.parquet", index=False)
    points.to_parquet(out / "points.parquet", index=False)
    if figure:
        from bcijax.sweeps import figures

        figures.sweep_figure(points, [v.path for v in spec.vary], out / "sweep.png", spec.objective)
    return SweepResult(out, trials, points, resumed, time.perf_counter() - start)


def metric_names(objective: str, base: documents.Document) -> Iterable[str]:
    """The metrics an objective returns (by tracing one trial abstractly)."""
    trial = objectives.get(objective).build(base)
    shapes = jax.eval_shape(trial, base.params, jax.random.PRNGKey(0))
    return sorted(shapes)
