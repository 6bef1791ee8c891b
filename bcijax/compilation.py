"""What JAX spends on compilation while code runs: tracing, lowering to MLIR and XLA's backend
compilation, summed from :mod:`jax.monitoring`'s duration events.

A timed call's compilation can then be told apart without running the call twice, and a loop that
must not compile (a real-time loop, a benchmark's timed part) can be checked: ``clock.compilations``
counts XLA backend compilations. JAX times a program loaded from the persistent compilation cache
with the same backend-compile event (the load is inside it): such a load counts in ``clock.cache_hits``
and not in ``clock.compilations``, and its seconds (the load) in ``clock.seconds``.
"""

from __future__ import annotations

import threading
from typing import NamedTuple

#: the duration events summed into :attr:`CompileClock.seconds`
EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)
_BACKEND = "/jax/core/compile/backend_compile_duration"
_CACHE_HIT = "/jax/compilation_cache/cache_hits"


class Reading(NamedTuple):
    """A clock's totals at one moment; the difference of two is what ran between them."""

    seconds: float  # tracing + lowering + XLA backend compilation, s
    compilations: int  # XLA backend compilations (persistent-cache hits excluded)
    cache_hits: int  # programs loaded from the persistent compilation cache

    def __sub__(self, other: Reading) -> Reading:
        return Reading(
            self.seconds - other.seconds,
            self.compilations - other.compilations,
            self.cache_hits - other.cache_hits,
        )


class CompileClock:
    """Seconds of compilation (:data:`EVENTS`), the number of backend compilations and of persistent-cache
    hits, in every thread of the process, from construction on. Listeners cannot be removed from
    :mod:`jax.monitoring`: make one clock per process (:func:`process_clock`), not one per call."""

    def __init__(self):
        import jax.monitoring

        self.seconds = 0.0
        self.backend_events = 0  # backend-compile events: compilations and persistent-cache loads
        self.cache_hits = 0
        self._lock = threading.Lock()
        jax.monitoring.register_event_duration_secs_listener(self._on)
        jax.monitoring.register_event_listener(self._on_event)

    def _on(self, event: str, duration_secs: float, **_) -> None:
        if event in EVENTS:
            with self._lock:
                self.seconds += duration_secs
                self.backend_events += event == _BACKEND

    def _on_event(self, event: str, **_) -> None:
        if event == _CACHE_HIT:
            with self._lock:
                self.cache_hits += 1

    @property
    def compilations(self) -> int:
        """XLA backend compilations (programs loaded from the persistent cache excluded)."""
        return self.backend_events - self.cache_hits

    def read(self) -> Reading:
        """The totals now."""
        with self._lock:
            return Reading(self.seconds, self.backend_events - self.cache_hits, self.cache_hits)


_PROCESS_CLOCK: CompileClock | None = None


def process_clock() -> CompileClock:
    """The process's one :class:`CompileClock`, made on first use (a listener cannot be removed)."""
    global _PROCESS_CLOCK
    if _PROCESS_CLOCK is None:
        _PROCESS_CLOCK = CompileClock()
    return _PROCESS_CLOCK
