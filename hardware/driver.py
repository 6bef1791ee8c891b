"""The interface every arm driver gives the real-time loop (:mod:`hardware.loop`), real or simulated.

A driver is called from one thread, once per ``period_s`` (its command period: 2 ms for the WAM's
500 Hz torque servo, 10 ms for the Jaco2's 100 Hz angular-velocity points):

    state = driver.open()              connect, enable, read the first joint state
    every period:
        state = driver.read()          the measured joints (model convention, rad) and any fault
        driver.command(qdot_rad_s)     the joint-velocity command for this period (already limited)
    driver.stop()                      a zero command: the arm at rest (never raises)
    driver.close()

Joint angles are in the *model's* convention (``bcijax/robots/*.xml``): drivers convert from the
robot's own (the Kinova API's degrees and joint-1 sign, the WAM's puck counts and transmission).
A driver reports a fault (the robot's, or its own: a lost bus, a malformed reply) in
``JointState.fault`` instead of raising from ``read``; the loop then stops.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from bcijax.errors import BcijaxError


class DriverError(BcijaxError):
    """A driver could not connect, enable, or talk to its robot."""


class JointState(NamedTuple):
    """One reading of the arm."""

    t_s: float  # monotonic time of the reading, s
    q_rad: np.ndarray  # (7,) joint angles, model convention, rad
    qdot_rad_s: np.ndarray  # (7,) joint velocities (measured or estimated), rad/s
    fault: str | None = None  # None when healthy; otherwise what went wrong, in words


class Driver(Protocol):
    """What :mod:`hardware.loop` calls (see the module docstring)."""

    name: str
    period_s: float

    def open(self) -> JointState: ...

    def read(self) -> JointState: ...

    def command(self, qdot_rad_s: np.ndarray) -> None: ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


class KinematicDriver:
    """A perfect arm: ``q <- q + qdot period`` (float64), the kinematic plant of the simulations
    (:class:`bcijax.sim.host_physics.KinematicPhysics`) behind the driver interface. For tests that
    compare the loop with a batched simulation, and for dry runs without physics."""

    name = "kinematic"

    def __init__(self, q0_rad, period_s: float, clock=None):
        from bcijax.errors import InvalidParameter

        q0 = np.asarray(q0_rad, np.float64)
        if q0.shape != (7,) or not np.all(np.isfinite(q0)):
            raise InvalidParameter("q0_rad", q0_rad, "must be 7 finite joint angles (rad)")
        if not (np.isfinite(period_s) and period_s > 0):
            raise InvalidParameter("period_s", period_s, "must be finite and > 0 (s)")
        self.q0, self.period_s, self.clock = q0, float(period_s), clock
        self.q, self.qdot = q0.copy(), np.zeros(7)
        self.commands: list[np.ndarray] = []
        self.stopped = self.closed = False

    def _state(self) -> JointState:
        t = 0.0 if self.clock is None else self.clock.now()
        return JointState(t, self.q.copy(), self.qdot.copy(), None)

    def open(self) -> JointState:
        self.q, self.qdot = self.q0.copy(), np.zeros(7)
        return self._state()

    def read(self) -> JointState:
        return self._state()

    def command(self, qdot_rad_s: np.ndarray) -> None:
        self.qdot = np.asarray(qdot_rad_s, np.float64).copy()
        self.commands.append(self.qdot)
        self.q = self.q + self.qdot * self.period_s

    def stop(self) -> None:
        self.qdot = np.zeros(7)
        self.stopped = True
        self.commands.append(self.qdot)

    def close(self) -> None:
        self.closed = True
