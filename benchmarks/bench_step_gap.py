"""What one compiled control step costs when it is called back to back, and when it is called once per
period with a gap before it (as in the real-time loop).

    python benchmarks/bench_step_gap.py [--calls 200]

The step is the WAM app's reach step (``hardware/apps/wam_errp.py``: the parabolic move and the
set-based IK, ahead-of-time compiled for a batch of one), called through the app's ``cycle``. Before
each timed call the script does nothing (back to back), spins for 1 ms or 8 ms on the clock, sleeps
8 ms, or calls a trivial compiled function for 8 ms (which keeps XLA's runtime threads busy). p50 and
p99 of the timed calls, in ms.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--calls", type=int, default=200)
    args = parser.parse_args(argv)

    from bcijax import documents
    from bcijax.hardware.apps.wam_errp import WamErrPApp
    from bcijax.hardware.driver import JointState

    app = WamErrPApp(documents.defaults("wam-reach"), None)

    class Quiet:
        def poll(self, now_s):
            return []

    app.source = Quiet()
    state = JointState(0.0, app.q_start.copy(), np.zeros(7))
    app.begin(state, 0.0)

    def step():
        app.next_s, app._k = None, 3  # a reach step is due
        app.cycle(0.0, state, False)

    def spin(seconds):
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            pass

    trivial = jax.jit(lambda x: x + 1).lower(np.float32(1)).compile()

    def trivial_calls():
        end = time.perf_counter() + 0.008
        while time.perf_counter() < end:
            trivial(np.float32(1)).block_until_ready()

    gaps = {
        "back to back": lambda: None,
        "after a 1 ms spin": lambda: spin(0.001),
        "after an 8 ms spin": lambda: spin(0.008),
        "after an 8 ms sleep": lambda: time.sleep(0.008),
        "after 8 ms of trivial jitted calls": trivial_calls,
    }
    for _ in range(50):
        step()
    for name, gap in gaps.items():
        times = []
        for _ in range(args.calls):
            gap()
            t = time.perf_counter()
            step()
            times.append(time.perf_counter() - t)
        p50, p99 = np.percentile(times, [50, 99]) * 1e3
        print(f"reach step {name}: p50 {p50:.3f} ms, p99 {p99:.3f} ms", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
