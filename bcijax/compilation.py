"""What JAX spends on compilation while code runs: tracing, lowering to MLIR and XLA's backend
compilation, summed from :mod:`jax.monitoring`'s duration events.

A timed call's compilation can then be told apart without running the call twice, and a loop that
must not compile (a real-time loop, a benchmark's timed part) can be checked: ``clock.compilations``
counts XLA backend compilations (a persistent-cache hit is not one).
"""

from __future__ import annotations

import threading

#: the duration events summed into :attr:`CompileClock.seconds`
EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)
_BACKEND = "/jax/core/compile/backend_compile_duration"


class CompileClock:
    """Seconds of compilation (:data:`EVENTS`) and the number of backend compilations, in every thread
    of the process, from construction on. Listeners cannot be removed from :mod:`jax.monitoring`:
    make one clock per process (a benchmark's), not one per call."""

    def __init__(self):
        import jax.monitoring

        self.seconds = 0.0
        self.compilations = 0
        self._lock = threading.Lock()
        jax.monitoring.register_event_duration_secs_listener(self._on)

    def _on(self, event: str, duration_secs: float, **_) -> None:
        if event in EVENTS:
            with self._lock:
                self.seconds += duration_secs
                self.compilations += event == _BACKEND
