"""Replay recorded classifier output through a filter, one sample per classifier period.

A filter-only replay (the robot loop, :mod:`bcijax.hardware.robot`, runs the whole task):
:class:`FilterLoop` compiles a filter's ``step`` once, when it is built, and calls it per sample, holding
the state between calls (no retrace, fixed shapes and dtype). A recorded file is validated as a whole
before replay (:func:`load_probabilities`); a live sample that is not a probability vector gives no
command and ``invalid = True``, as inside every filter.

    bcijax replay recording.csv [--filter cascade|argmax|smoothing] [--params FILE] [--realtime]
                                [--out f.csv]

``--params`` takes the filter's parameters from a parameter file (:mod:`bcijax.documents`): a
``filters`` file (cascade, argmax or smoothing) or a ``pick-place`` file (cascade or argmax), e.g. the
``best.toml`` a tuning run exported; default: the library's defaults.

The CSV holds one row per classifier output with columns ``p_left, p_right, p_forward, p_backward``
(the :data:`bcijax.commands.CLASSES_4` order).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np
import pandas as pd

from bcijax.commands import Command
from bcijax.errors import InvalidParameter, InvalidProbability, check_probabilities
from bcijax.filters import (
    Filter,
    argmax_filter,
    argmax_params,
    cascade_filter,
    cascade_params,
    smoothing_filter,
    smoothing_params,
)
from bcijax.protocols import CLASSIFIER_RATE_HZ

COLUMNS = ("p_left", "p_right", "p_forward", "p_backward")

FILTERS = {
    "cascade": (cascade_filter, cascade_params),
    "argmax": (argmax_filter, argmax_params),
    "smoothing": (smoothing_filter, lambda: smoothing_params(4)),
}


class FilterLoop:
    """A filter driven one sample at a time: ``push(x) -> output`` (NumPy), state kept inside.

    ``n_classes``: the length every sample must have (4 for the cascade and this tool's recordings).
    """

    def __init__(self, filt: Filter, params: Any, n_classes: int = len(COLUMNS)):
        self.params = params
        self.n_classes = n_classes
        self._step = jax.jit(filt.step)
        self._state = filt.init(params)
        floats = [leaf.dtype for leaf in jax.tree.leaves(params) if np.issubdtype(leaf.dtype, np.floating)]
        self._dtype = np.dtype(floats[0])  # the samples take the parameters' float dtype: no retrace
        # compile now, on a sample of the right shape and dtype (its output is discarded), so that the
        # first real sample does not wait for the compiler and a paced replay does not start late
        jax.block_until_ready(
            self._step(self.params, self._state, np.full(n_classes, 1 / n_classes, self._dtype))
        )

    def push(self, x: np.ndarray) -> Any:
        """Filter one classifier output ``x`` (n_classes,); returns the step output with NumPy leaves.

        A sample of another shape raises :class:`~bcijax.errors.InvalidProbability` before the step is
        called (no retrace); a wrong value (NaN, out of range) gives ``invalid = True`` and no command.
        """
        x = np.asarray(x, self._dtype)
        if x.shape != (self.n_classes,):
            raise InvalidProbability(
                "x", f"shape {x.shape}", f"each sample must have shape ({self.n_classes},)"
            )
        self._state, out = self._step(self.params, self._state, x)
        return jax.tree.map(np.asarray, out)

    def compilations(self) -> int:
        """How many times the step was compiled (1 after the first push: no retrace per cycle)."""
        return self._step._cache_size()


def load_probabilities(path: Path) -> np.ndarray:
    """Read and validate a recording: (T, 4) probabilities; raises naming the bad value and rule.

    The probability columns (``p_*``) must be exactly :data:`COLUMNS` (a 3- or 5-class recording is
    refused, :class:`~bcijax.errors.InvalidProbability`); other columns (e.g. a time stamp) are ignored.
    """
    table = pd.read_csv(path)
    missing = [c for c in COLUMNS if c not in table.columns]
    if missing:
        raise InvalidParameter("columns", list(table.columns), f"must include {', '.join(COLUMNS)}")
    extra = [c for c in table.columns if str(c).startswith("p_") and c not in COLUMNS]
    if extra:
        raise InvalidProbability(
            "columns",
            list(table.columns),
            f"a 4-class recording has exactly the probability columns {COLUMNS}",
        )
    return check_probabilities(str(path), table[list(COLUMNS)].to_numpy(np.float64))


def replay(
    probs: np.ndarray,
    loop: FilterLoop,
    rate_hz: float | None = None,
    clock=time.perf_counter,
    sleep=time.sleep,
) -> pd.DataFrame:
    """Push every row of ``probs`` through ``loop``; one output row per sample.

    With ``rate_hz``, sample k is pushed no earlier than ``t0 + k / rate_hz`` (``t0``: the call's start
    on ``clock``): after each push the loop sleeps until the next tick, or not at all if the push ran
    late, so that delays do not accumulate. ``clock`` and ``sleep`` are injectable for tests.
    """
    period = None if rate_hz is None else 1.0 / rate_hz
    next_tick = clock()
    rows = []
    for t, x in enumerate(probs):
        out = loop.push(x)
        rows.append(
            {
                "time_s": t / CLASSIFIER_RATE_HZ,
                "command": Command(int(out.command)).name,
                "invalid": bool(out.invalid),
            }
        )
        if period is not None:
            next_tick += period
            sleep(max(0.0, next_tick - clock()))
    return pd.DataFrame(rows)


def filter_params(path: Path, name: str) -> Any:
    """The ``name`` filter's parameters from a ``filters`` or ``pick-place`` parameter file, validated
    (:class:`~bcijax.paramfile.ParamFileError` for a bad file or one without that filter)."""
    from bcijax import documents, paramfile

    doc = documents.load(path)
    if doc.kind not in ("filters", "pick-place") or not hasattr(doc.params, name):
        raise paramfile.ParamFileError(
            str(path), "kind", doc.kind, f"has no {name!r} filter (replay takes filters or pick-place files)"
        )
    return getattr(doc.params, name)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bcijax replay", description=__doc__.split("\n")[0])
    parser.add_argument("recording", type=Path)
    parser.add_argument("--filter", choices=sorted(FILTERS), default="cascade")
    parser.add_argument("--realtime", action="store_true", help=f"pace at {CLASSIFIER_RATE_HZ:g} Hz")
    parser.add_argument("--out", type=Path, default=None, help="write the commands as CSV here")
    parser.add_argument("--params", type=Path, default=None, help="a filters or pick-place parameter file")
    args = parser.parse_args(argv)
    filt, make_params = FILTERS[args.filter]
    params = make_params() if args.params is None else filter_params(args.params, args.filter)
    table = replay(
        load_probabilities(args.recording),
        FilterLoop(filt, params),
        CLASSIFIER_RATE_HZ if args.realtime else None,
    )
    if args.out:
        table.to_csv(args.out, index=False)
    counts = table["command"].value_counts().to_dict()
    print(f"{len(table)} samples through {args.filter}: {counts}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
