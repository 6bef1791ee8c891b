"""Replay of recorded classifier probabilities or ErrP decoder scores, as an input source of the loop.

Recordings (CSV, one row per sample):

* classifier: columns ``p_left, p_right, p_forward, p_backward`` (:data:`bcijax.hardware.replay.COLUMNS`,
  the :data:`bcijax.commands.CLASSES_4` order), optional ``time_s``;
* decoder: columns ``action, p_error`` (the executed action's index and the decoder's probability that
  it was an error), optional ``time_s``.

or arrays: (T, 4) probabilities, or (T, 2) rows ``[action_index, p_error]``, with optional ``times_s``.

Sample k is due at ``t0 + r_k``: ``r_k = time_s[k] - time_s[0]`` when the recording has times, else
``k / rate_hz``; ``t0`` is the ``now_s`` of the first poll after :meth:`ReplaySource.open`. With
``realtime=True``, ``poll(now_s)`` returns every sample due by ``now_s`` (stamped with its due time);
with ``realtime=False`` ("as fast as possible") every poll returns exactly the next sample, stamped
``now_s``, so that a loop on a simulated clock consumes one sample per filter period.

A recorded bad value (NaN, out of range, an unparsable cell, a duplicate action index) is delivered with
``valid = False`` and the error, as from a live stream; a file without the columns, or with times that
are not finite and non-decreasing, is refused at construction.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from bcijax.errors import InvalidParameter

from ..replay import COLUMNS as PROBABILITY_COLUMNS
from .base import (
    DEFAULT_PROB_TOL,
    InputError,
    Sample,
    Validator,
    check_kind,
    check_prob_tol,
    default_channels,
)

DECODER_COLUMNS = ("action", "p_error")
POSE_COLUMNS = ("x_m", "y_m", "z_m")
TIME_COLUMN = "time_s"
#: Float slack when comparing a due time with ``now_s`` (a clock stepping k / rate_hz exactly).
DUE_SLACK_S = 1e-9


def _read_csv(path: Path, kind: str) -> tuple[np.ndarray, np.ndarray | None]:
    columns = {"classifier": PROBABILITY_COLUMNS, "decoder": DECODER_COLUMNS, "pose": POSE_COLUMNS}[kind]
    try:
        table = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise InputError(f"replay file {path}", f"cannot be read as CSV ({exc})") from exc
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise InvalidParameter(
            f"{path} columns", list(table.columns), f"a {kind} recording must have {', '.join(columns)}"
        )
    extra = [
        c for c in table.columns if kind == "classifier" and str(c).startswith("p_") and c not in columns
    ]
    if extra:
        raise InvalidParameter(
            f"{path} columns", list(table.columns), f"a 4-class recording has exactly the columns {columns}"
        )
    values = table[list(columns)].apply(pd.to_numeric, errors="coerce").to_numpy(np.float64)
    times = None
    if TIME_COLUMN in table.columns:
        times = pd.to_numeric(table[TIME_COLUMN], errors="coerce").to_numpy(np.float64)
    return values, times


class ReplaySource:
    """Recorded samples delivered on the loop's clock (module docstring).

    ``source``: a CSV path or an array (T, n_channels). ``times_s``: per-sample times for an array
    (a CSV takes its ``time_s`` column). ``rate_hz``: the sample rate when there are no times.
    """

    def __init__(
        self,
        source: str | Path | np.ndarray,
        rate_hz: float = 16.0,
        realtime: bool = True,
        kind: str = "classifier",
        times_s: np.ndarray | None = None,
        prob_tol: float = DEFAULT_PROB_TOL,
    ):
        self.kind = check_kind(kind)
        self.n_channels = default_channels(self.kind)
        if isinstance(source, str | Path):
            if times_s is not None:
                raise InvalidParameter(
                    "times_s", "given", "a CSV recording takes its times from its time_s column"
                )
            values, times_s = _read_csv(Path(source), self.kind)
        else:
            values = np.asarray(source, dtype=np.float64)
        if values.ndim != 2 or values.shape[1] != self.n_channels or values.shape[0] == 0:
            raise InvalidParameter(
                "source", f"shape {values.shape}", f"a {self.kind} recording is (T >= 1, {self.n_channels})"
            )
        if not (isinstance(rate_hz, int | float) and np.isfinite(rate_hz) and rate_hz > 0):
            raise InvalidParameter("rate_hz", rate_hz, "must be a finite number > 0")
        if times_s is None:
            rel = np.arange(len(values)) / float(rate_hz)
        else:
            times = np.asarray(times_s, dtype=np.float64)
            if times.shape != (len(values),):
                raise InvalidParameter("times_s", f"shape {times.shape}", f"must have shape ({len(values)},)")
            bad = ~np.isfinite(times) | np.r_[False, np.diff(times) < 0]
            if bad.any():
                k = int(np.argmax(bad))
                raise InvalidParameter(
                    f"time_s[{k}]", float(times[k]), "times must be finite and non-decreasing"
                )
            rel = times - times[0]
        self.values, self.rel_s = values, rel
        self.rate_hz, self.realtime = float(rate_hz), bool(realtime)
        self.prob_tol = check_prob_tol(prob_tol)
        self._opened = False
        self._reset()

    def _reset(self) -> None:
        self._next = 0
        self._t0: float | None = None
        self._validate = Validator(self.kind, self.n_channels, self.prob_tol)

    def open(self, timeout_s: float = 0.0) -> None:
        """Start (or restart) the replay from the first sample; its clock starts at the next poll."""
        self._reset()
        self._opened = True

    @property
    def done(self) -> bool:
        """True once every recorded sample has been delivered."""
        return self._next >= len(self.values)

    def __len__(self) -> int:
        return len(self.values)

    def poll(self, now_s: float) -> list[Sample]:
        """The samples due by ``now_s`` (realtime), or exactly the next one (as fast as possible)."""
        if not self._opened:
            raise InputError("replay", "poll() before open()")
        if self.done:
            return []
        if not self.realtime:
            k = self._next
            self._next += 1
            return [self._validate(float(now_s), self.values[k])]
        if self._t0 is None:
            self._t0 = float(now_s)
        end = int(np.searchsorted(self.rel_s, float(now_s) - self._t0 + DUE_SLACK_S, side="right"))
        out = [self._validate(self._t0 + self.rel_s[k], self.values[k]) for k in range(self._next, end)]
        self._next = max(self._next, end)
        return out

    def close(self) -> None:
        """Stop the replay (a later open() starts again from the first sample)."""
        self._opened = False
