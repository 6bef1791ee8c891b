"""The real-time loop: one cycle per driver period, on a monotonic clock with deadlines.

::

    state = driver.open(); app.begin(state)              (the app compiled every step before this)
    gc.freeze(); gc.disable(); SCHED_FIFO + mlockall when allowed
    every period k, deadline t0 + (k + 1) T:
        state = driver.read()                            a fault -> E-stop
        app.poll(now)                                    the input streams, validated
        stale = watchdog.update(now, app.newest_valid_s)
        qdot  = app.cycle(now, state, hold=stale)        the jitted steps when their period is due
        qdot, flags = safety.limit_command(...)          independent of the app (hardware/safety.py)
        driver.command(qdot)
        log the cycle; wait for the deadline (sleep, then spin the last spin_s)
    finally: driver.stop() (a zero command, whatever raised), driver.close(), the log written

A cycle that ends after its deadline is a missed deadline: the next cycle starts at once and the
schedule keeps its phase (no burst of catch-up cycles). :class:`SimulatedClock` runs the same loop as
fast as possible on simulated time (tests, ``--sim`` without ``--realtime``).

The per-cycle log (:class:`CycleLog`) is preallocated in blocks and written at the end as Parquet
(``.parquet``) or CSV (any other suffix): time, compute time, jitter, missed deadline, safety flags,
measured joints, the app's and the sent command, and the app's own columns (inputs, filter state,
mode, references).
"""

from __future__ import annotations

import ctypes
import gc
import os
import time
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.hardware import safety
from bcijax.hardware.driver import Driver, JointState


class MonotonicClock:
    """``time.monotonic`` with the hybrid wait: sleep until ``spin_s`` before the deadline, then spin
    (measured on this VM: sleeping alone misses about 1% of 2 ms deadlines; spinning alone triggers the
    kernel's real-time throttling under SCHED_FIFO)."""

    simulated = False

    def __init__(self, spin_s: float = 3e-4):
        self.spin_s = spin_s

    def now(self) -> float:
        return time.monotonic()

    def wait_until(self, t_s: float) -> None:
        ahead = t_s - time.monotonic() - self.spin_s
        if ahead > 0:
            time.sleep(ahead)
        while time.monotonic() < t_s:
            pass


class SimulatedClock:
    """Simulated time: :meth:`wait_until` jumps to the deadline (as fast as possible)."""

    simulated = True

    def __init__(self, t0_s: float = 0.0):
        self.t_s = float(t0_s)

    def now(self) -> float:
        return self.t_s

    def wait_until(self, t_s: float) -> None:
        self.t_s = max(self.t_s, t_s)


class RealtimeStatus(NamedTuple):
    fifo: bool  # SCHED_FIFO was set on the loop's thread
    locked: bool  # mlockall(MCL_CURRENT | MCL_FUTURE) succeeded
    message: str


def enter_realtime(priority: int = 50) -> RealtimeStatus:
    """SCHED_FIFO at ``priority`` for the calling thread and locked memory, where the process may;
    says what it could not do (never raises)."""
    notes, fifo, locked = [], False, False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        fifo = True
    except (PermissionError, OSError, AttributeError) as exc:
        notes.append(f"SCHED_FIFO not allowed ({exc}); normal scheduling")
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        locked = libc.mlockall(1 | 2) == 0  # MCL_CURRENT | MCL_FUTURE
        if not locked:
            notes.append(f"mlockall failed ({os.strerror(ctypes.get_errno())}); memory may page")
    except (OSError, AttributeError) as exc:
        notes.append(f"mlockall unavailable ({exc})")
    if fifo:
        notes.insert(0, f"SCHED_FIFO priority {priority}")
    if locked:
        notes.append("memory locked")
    return RealtimeStatus(fifo, locked, "; ".join(notes))


def leave_realtime(status: RealtimeStatus) -> None:
    if status.fifo:
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass
    if status.locked:
        try:
            ctypes.CDLL(None).munlockall()
        except OSError:
            pass


class CycleLog:
    """Per-cycle columns (name -> width), preallocated ``block`` rows at a time."""

    def __init__(self, columns: dict[str, int], block: int = 1 << 14):
        self.columns = dict(columns)
        self.block = block
        self.n = 0
        self.data = {k: np.zeros((block, w)) for k, w in self.columns.items()}
        self.events: list[tuple[float, str]] = []

    def next_row(self) -> int:
        """The index of a fresh row (a new block is allocated every ``block`` rows)."""
        i = self.n
        if i == len(next(iter(self.data.values()))):
            for k, a in self.data.items():
                self.data[k] = np.concatenate([a, np.zeros((self.block, a.shape[1]))])
        self.n += 1
        return i

    def table(self):
        import pandas as pd

        cols = {}
        for k, a in self.data.items():
            a = a[: self.n]
            if a.shape[1] == 1:
                cols[k] = a[:, 0]
            else:
                for j in range(a.shape[1]):
                    cols[f"{k}_{j}"] = a[:, j]
        return pd.DataFrame(cols)

    def write(self, path: Path) -> Path:
        """The log at ``path`` (Parquet for ``.parquet``, else CSV) and its events next to it
        (``<stem>.events.csv``)."""
        import pandas as pd

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        table = self.table()
        if path.suffix == ".parquet":
            table.to_parquet(path, index=False)
        else:
            table.to_csv(path, index=False)
        pd.DataFrame(self.events, columns=["t_s", "event"]).to_csv(
            path.with_name(path.stem + ".events.csv"), index=False
        )
        return path


class App(Protocol):
    """What the loop runs (``hardware/apps/``): the jitted steps of a task, compiled at construction."""

    period_s: float  # the control step's period (a multiple of nothing: it runs when due)
    done: bool
    newest_valid_s: float | None  # loop time of the newest valid input sample
    log_columns: dict[str, int]

    def begin(self, state: JointState, now_s: float) -> None: ...

    def poll(self, now_s: float) -> None: ...

    def cycle(self, now_s: float, state: JointState, hold: bool) -> np.ndarray: ...

    def log(self, row: int, data: dict[str, np.ndarray]) -> None: ...


COMMON_COLUMNS = {
    "t_s": 1,
    "compute_s": 1,
    "jitter_s": 1,
    "missed": 1,
    "stale": 1,
    "flags": 1,
    "q_rad": 7,
    "qdot_meas_rad_s": 7,
    "qdot_app_rad_s": 7,
    "qdot_sent_rad_s": 7,
}


class LoopResult(NamedTuple):
    cycles: int
    missed: int
    stop_reason: str  # "done", or what tripped the E-stop
    realtime: RealtimeStatus | None
    log: CycleLog

    def compute_percentiles_s(self) -> tuple[float, float, float]:
        c = self.log.data["compute_s"][: self.log.n, 0]
        return tuple(float(x) for x in np.percentile(c, [50, 99, 100])) if len(c) else (0.0, 0.0, 0.0)


def run(
    driver: Driver,
    app: App,
    limits: safety.SafetyLimits,
    *,
    stale_s: float,
    clock=None,
    estop: safety.EStop | None = None,
    realtime: bool = False,
    max_s: float | None = None,
    log_path: Path | None = None,
    key_estop: bool = False,
) -> LoopResult:
    """Run ``app`` on ``driver`` until it is done, ``max_s`` passed, or the E-stop trips (see the
    module docstring). ``stale_s``: the watchdog's limit on input age. Returns the :class:`LoopResult`;
    the arm is commanded to rest (``driver.stop()``) on every way out."""
    if max_s is not None and not (np.isfinite(max_s) and max_s > 0):
        raise InvalidParameter("max_s", max_s, "must be finite and > 0 (s)")
    clock = clock or MonotonicClock()
    estop = estop or safety.EStop()
    watchdog = safety.Watchdog(stale_s)
    period = float(driver.period_s)
    log = CycleLog({**COMMON_COLUMNS, **app.log_columns})
    status, missed, cycles, installed, gripped = None, 0, 0, False, False
    prev = np.zeros(len(limits.vmax_rad_s))
    try:
        state = driver.open()
        start = clock.now()
        app.begin(state, start)
        estop.install(key=key_estop)
        installed = True
        if realtime:
            status = enter_realtime()
            log.events.append((start, status.message))
        gc.collect()
        gc.freeze()
        gc.disable()
        deadline = start
        while True:
            scheduled = deadline
            deadline = scheduled + period
            now = clock.now()
            t_compute = time.perf_counter()
            state = driver.read()
            if state.fault is not None:
                estop.trip(f"driver fault: {state.fault}")
            if estop.tripped:
                break
            app.poll(now)
            stale = watchdog.update(now, app.newest_valid_s, start)
            qdot_app = app.cycle(now, state, hold=stale)
            qdot, flags = safety.limit_command(limits, state.q_rad, qdot_app, prev, period)
            if stale:
                qdot, flags = np.zeros_like(qdot), flags | safety.Flags.STALE_INPUT
            driver.command(qdot)
            prev = qdot
            grip = getattr(app, "grip", None)
            if grip is not None and grip != gripped and hasattr(driver, "grip"):
                driver.grip(grip)
                gripped = grip
                log.events.append((now, f"gripper {'closed' if grip else 'open'}"))
            if flags & safety.Flags.NONFINITE:
                estop.trip("non-finite command or joint reading: zero sent")
            row = log.next_row()
            d = log.data
            d["t_s"][row, 0] = now - start
            d["jitter_s"][row, 0] = now - scheduled
            d["stale"][row, 0] = stale
            d["flags"][row, 0] = int(flags)
            d["q_rad"][row] = state.q_rad
            d["qdot_meas_rad_s"][row] = state.qdot_rad_s
            d["qdot_app_rad_s"][row] = np.where(np.isfinite(qdot_app), qdot_app, np.nan)
            d["qdot_sent_rad_s"][row] = qdot
            app.log(row, d)
            cycles += 1
            d["compute_s"][row, 0] = time.perf_counter() - t_compute
            late = clock.now() > deadline
            d["missed"][row, 0] = late
            missed += late
            if app.done:
                break
            if max_s is not None and now - start >= max_s:
                estop.trip(f"max_s = {max_s} s reached")
                break
            if late and not clock.simulated:  # keep the phase: skip the slots already gone
                deadline += period * np.floor((clock.now() - deadline) / period)
            clock.wait_until(deadline)
    finally:
        try:
            driver.stop()
        finally:
            gc.enable()
            gc.unfreeze()
            if status is not None:
                leave_realtime(status)
            if installed:
                estop.uninstall()
            driver.close()
            log.events.extend(watchdog.events)
            reason = "done" if app.done and not estop.tripped else (estop.reason or "exception")
            log.events.append((clock.now(), f"stopped: {reason}; zero command sent"))
            if log_path is not None:
                log.write(log_path)
    return LoopResult(cycles, missed, reason, status, log)
