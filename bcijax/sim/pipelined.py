"""Pipelined host stepping: the batch split into lanes, each lane's control step (JAX) overlapping the
other lanes' plant steps (MuJoCo C).

A jitted call returns before XLA has computed it (asynchronous dispatch); only reading its result
(``np.asarray``) waits. So with the trials split into lanes ``A, B`` (contiguous rows of the batch,
each with its own controllers and a view of the plant's rows, :func:`plant_parts`), one thread runs

::

    dispatch control A(0); dispatch control B(0)
    every control period t:
        complete A(t): wait for A's command, plant step of A's rows;  dispatch control A(t + 1)
        complete B(t): wait for B's command, plant step of B's rows;  dispatch control B(t + 1)

and the plant steps of one lane run (MuJoCo C's threads) while XLA computes the other lane's control
step. Each lane's own sequence (control, plant, control, ...) is the unsplit runner's, on its rows:
the trials' results do not depend on the split as long as the vmapped control step gives every trial
the same result in a batch of any size (``tests/test_host_pipeline.py`` checks it bit for bit in
float64), and as long as the plant's rows are independent (MuJoCo C steps each simulation on its own).
One lane is the unsplit runner itself.
"""

from __future__ import annotations

import itertools
from typing import Protocol

import numpy as np
from tqdm.auto import tqdm

from bcijax.errors import InvalidParameter

#: lanes by default: one (unsplit). On the 2-core machine it was measured on, two lanes were no faster
#: (MuJoCo C already keeps both cores busy; docs/physics.md has the figures)
DEFAULT_LANES = 1
#: the fewest trials in a lane: XLA compiles a batch of one without its batch axis, and the WAM reaching
#: step's velocities then differ in the last bit (4.4e-16 rad/s measured) from the same arm's in a batch
#: of 2 or more (equal among themselves: 2, 3, 4, 5 against 8)
MIN_LANE = 2


class Lane(Protocol):
    """One lane's half of a control period: ``dispatch(t)`` issues control step ``t`` (asynchronous,
    no wait); ``complete(t)`` waits for its command and steps the lane's plant rows with it."""

    def dispatch(self, t: int) -> None: ...

    def complete(self, t: int) -> None: ...


def check_lanes(lanes: object) -> int:
    """``lanes`` as an int >= 1, else :class:`InvalidParameter`."""
    if isinstance(lanes, bool) or not isinstance(lanes, int) or lanes < 1:
        raise InvalidParameter("lanes", lanes, "must be an integer >= 1 (1: the unsplit runner)")
    return lanes


def lane_rows(n: int, lanes: int) -> list[slice]:
    """The rows of ``min(lanes, n // MIN_LANE)`` lanes (at least one) of a batch of ``n``: contiguous,
    sizes differing by at most one (an odd ``n`` in two lanes compiles the control step for two batch
    sizes), none smaller than :data:`MIN_LANE` unless ``n`` is."""
    k = max(1, min(check_lanes(lanes), n // MIN_LANE))
    bounds = [n * i // k for i in range(k + 1)]
    return [slice(a, b) for a, b in itertools.pairwise(bounds)]


def plant_parts(plant, rows: list[slice]) -> list | None:
    """Views of ``plant``'s ``rows`` (its ``part(rows)``), one per lane; ``[plant]`` for one lane; None
    where the plant has no ``part`` (a driver): the caller then runs one lane."""
    if len(rows) == 1:
        return [plant]
    part = getattr(plant, "part", None)
    return None if part is None else [part(r) for r in rows]


def run(lanes: list[Lane], periods: int, per_tick: int = 1, progress: str | None = None, unit="tick"):
    """Every lane's ``periods`` control periods, interleaved as the module docstring shows; the progress
    bar (``progress``: its label) counts ``periods / per_tick`` ticks."""
    bar = tqdm(total=periods // per_tick, desc=progress, unit=unit, leave=False, disable=not progress)
    for lane in lanes:
        if periods:
            lane.dispatch(0)
    for t in range(periods):
        for lane in lanes:
            lane.complete(t)
            if t + 1 < periods:
                lane.dispatch(t + 1)
        if (t + 1) % per_tick == 0:
            bar.update()
    bar.close()


def check_latency(latency_periods: object) -> int:
    """``latency_periods`` as an int >= 0, else :class:`InvalidParameter`."""
    if isinstance(latency_periods, bool) or not isinstance(latency_periods, (int, np.integer)):
        raise InvalidParameter("latency_periods", latency_periods, "must be an integer >= 0 (periods)")
    if latency_periods < 0:
        raise InvalidParameter("latency_periods", latency_periods, "must be an integer >= 0 (periods)")
    return int(latency_periods)
