"""The WAM's 500 Hz joint torque servo: the IK's velocity command in, joint torques out, as a
:class:`hardware.driver.Driver` on top of a low-level CAN driver (:class:`hardware.wam.can_driver.WamCan`).

Each 2 ms period, with ``q`` the measured joint angles (model convention, rad) and ``qdot_cmd`` the
loop's joint-velocity command (rad/s, clipped here again to the model's velocity limits)::

    q_ref <- clip(q_ref + qdot_cmd dt, min(lower, q_ref), max(upper, q_ref))       (integrated reference)
    tau   =  clip(Kp (q_ref - q) + Kd (qdot_cmd - qdot_est), -tau_max, tau_max) + g(q)        (N m)

- ``q_ref`` starts at the ``q`` measured at :meth:`TorqueServo.open`. The clip keeps it in the model's
  joint range ``[lower, upper]``; where the arm starts outside it (libbarrett's home has J4 = 3.14 rad,
  the model's upper limit is 3.1) the reference never moves further out, and is not pulled in with a jump.
- ``Kp``, ``Kd``: libbarrett ``config/wam7w.conf``, ``joint_position_control`` (kp 900, 2500, 600, 500,
  50, 50, 8 N m/rad; kd 10, 20, 5, 2, 0.5, 0.5, 0.05 N m s/rad; its ki is not used), the same gains as
  the simulated WAM (:data:`bcijax.sim.physics.WAM_KP`, ``WAM_KD``).
- ``tau_max``: the model's torque limits (:func:`bcijax.robots.arm_limits` ``.torque_nm``: 25, 20, 15,
  15, 5, 5, 5 N m), which are libbarrett's ``control_signal_limit`` of the same controller. **The clip
  applies to the PD term, before g(q) is added**, as in libbarrett (its gravity compensation is summed
  onto the joint controller's limited output) and in :mod:`bcijax.sim.physics`'s WAM: the shoulder's
  gravity torque alone exceeds 20 N m over much of the workspace, so clipping the sum would drop the arm.
- ``g(q)``: :func:`bcijax.robots.gravity.gravity_torque` of the model, jitted once and compiled ahead of
  time at construction (:attr:`TorqueServo.gravity_compiled`): nothing is traced or compiled per period.
- ``qdot_est``: libbarrett's joint velocity filter (``wam7w.conf`` ``joint_velocity_filter``: a first
  order low-pass, ``omega_p`` = 180 rad/s) on the backward difference of the positions, discretised as
  libbarrett's ``math::FirstOrderFilter`` does (backward Euler, ``H(s) = w / (s + w)``), with ``dt`` the
  measured time between readings (a reading with the previous time stamp leaves it unchanged)::

      v = (q - q_prev) / dt;   qdot_est <- (qdot_est + w dt v) / (1 + w dt)

**Faults.** A fault of the low-level driver (``can.fault``), an exception from it, a reading of the wrong
shape, a non-finite angle, a timestamp earlier than the last, or a non-finite torque latches
``JointState.fault``: the servo calls ``can.idle()`` once and sends no torque again until
:meth:`TorqueServo.open` is called again. A malformed velocity command raises
:class:`~bcijax.errors.InvalidParameter` before anything is sent (the loop then calls :meth:`stop`).

**Open.** :meth:`TorqueServo.open` sends the first holding torque (``g(q)``) at once: ``WamCan.open``
leaves the pucks in torque mode at zero torque, and the arm would otherwise start to fall.

**Stop and idle.** :meth:`TorqueServo.stop` is a zero-velocity command: ``q_ref`` is set to the last
measured ``q`` and held with gravity compensation (it keeps holding for as long as the loop keeps
calling :meth:`command`). The WAM has no brakes: once idled (:meth:`close`, or a fault) its motors no
longer hold it against gravity, and libbarrett's examples move it to the home pose before
``wam.idle()`` for that reason. :meth:`close` idles the arm: park it first.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bcijax.errors import InvalidParameter, check_range
from bcijax.hardware.driver import DriverError, JointState
from bcijax.robots import arm_limits, load_model
from bcijax.robots.gravity import GravityModel, gravity_model, gravity_torque
from bcijax.sim.physics import WAM_KD, WAM_KP

#: libbarrett config/wam7w.conf, joint_velocity_filter: low-pass corner, rad/s (every joint).
WAM_VELOCITY_FILTER_OMEGA_RAD_S = 180.0
#: The servo period, s (libbarrett's 500 Hz control loop).
WAM_PERIOD_S = 0.002


class TorqueServo:
    """Joint-space PD + gravity compensation at 500 Hz on a :class:`WamCan`-like driver (module doc).

    ``can`` needs ``open(timeout_s=...) -> q_rad (7,)``, ``positions() -> (q_rad (7,), t_s)``,
    ``send_torques(tau_nm (7,))``, ``idle()``, ``fault: str | None`` and ``close()``.
    """

    name = "wam"

    def __init__(
        self,
        can,
        model: mujoco.MjModel | None = None,
        *,
        kp_nm_rad: object = WAM_KP,
        kd_nm_s_rad: object = WAM_KD,
        velocity_filter_omega_rad_s: float = WAM_VELOCITY_FILTER_OMEGA_RAD_S,
        period_s: float = WAM_PERIOD_S,
        open_timeout_s: float = 2.0,
        gravity: GravityModel | None = None,
    ):
        model = load_model("wam") if model is None else model
        limits = arm_limits(model)
        self.nv = len(limits.joint_names)
        self.kp_nm_rad = self._gains("kp_nm_rad", kp_nm_rad)
        self.kd_nm_s_rad = self._gains("kd_nm_s_rad", kd_nm_s_rad)
        self.omega_rad_s = float(
            check_range("velocity_filter_omega_rad_s", velocity_filter_omega_rad_s, 0.0, lo_open=True)
        )
        self.period_s = float(check_range("period_s", period_s, 0.0, 1.0, lo_open=True))
        self.open_timeout_s = float(check_range("open_timeout_s", open_timeout_s, 0.0, lo_open=True))
        self.lower_rad, self.upper_rad = limits.lower_rad.copy(), limits.upper_rad.copy()
        self.velocity_rad_s = limits.velocity_rad_s.copy()
        self.torque_nm = limits.torque_nm.copy()
        gravity = gravity_model(model) if gravity is None else gravity
        if gravity.kin.nv != self.nv:
            raise InvalidParameter("gravity", gravity.kin.nv, f"must be a model of {self.nv} joints")
        # float64 where JAX allows it (jax_enable_x64), else float32 (g to ~1e-7 relative)
        self.dtype = np.dtype(jnp.result_type(float))
        spec = jax.ShapeDtypeStruct((self.nv,), self.dtype)
        #: g(q) compiled once, here, for (nv,) angles of :attr:`dtype`: the loop only calls it.
        self.gravity_compiled = jax.jit(lambda q: gravity_torque(gravity, q)).lower(spec).compile()
        self._can = can
        self._opened = False
        self._reset(np.zeros(self.nv), 0.0)

    def _gains(self, name: str, value: object) -> np.ndarray:
        gains = check_range(name, value, 0.0)
        if gains.shape != (self.nv,):
            raise InvalidParameter(name, gains.tolist(), f"must be {self.nv} gains, one per joint")
        return gains.copy()

    def _reset(self, q_rad: np.ndarray, t_s: float) -> None:
        self.q_rad = q_rad.copy()  # last measured angles, rad
        self.t_s = t_s  # time of that reading, s
        self.qdot_est_rad_s = np.zeros(self.nv)  # filtered velocity estimate, rad/s
        self.q_ref_rad = q_rad.copy()  # integrated reference, rad
        self.tau_nm = np.zeros(self.nv)  # last torque sent, N m
        self.fault: str | None = None

    # --- the Driver protocol ---------------------------------------------------------------------

    def open(self) -> JointState:
        """Connect, read the first angles and hold them (``q_ref = q``); a new open clears a fault."""
        self._can.open(timeout_s=self.open_timeout_s)
        if self._can.fault is not None:
            self._idle()
            raise DriverError(f"WAM open: the driver reports a fault: {self._can.fault}")
        q, t = self._can.positions()
        q, t = np.asarray(q, np.float64), float(t)
        if self._can.fault is not None:
            self._idle()
            raise DriverError(f"WAM open: the first reading failed: {self._can.fault}")
        if q.shape != (self.nv,) or not np.all(np.isfinite(q)) or not np.isfinite(t):
            self._idle()
            raise DriverError(f"WAM open: the first reading {q!r} at {t!r} s is not {self.nv} finite angles")
        self._reset(q, t)
        self._opened = True
        self._send(np.zeros(self.nv))  # hold at once (tau = g(q)): the pucks are at zero torque, no brakes
        if self.fault is not None:
            raise DriverError(f"WAM open: {self.fault}")
        return JointState(self.t_s, self.q_rad.copy(), self.qdot_est_rad_s.copy(), None)

    def read(self) -> JointState:
        """The measured angles, the filtered velocity estimate and any fault (never raises)."""
        self._check_open()
        if self.fault is None:
            try:
                self._measure()
            except Exception as exc:  # any failure of the bus is a fault, not a crash
                self._trip(f"WAM read failed: {type(exc).__name__}: {exc}")
        return JointState(self.t_s, self.q_rad.copy(), self.qdot_est_rad_s.copy(), self.fault)

    def _measure(self) -> None:
        if self._can.fault is not None:
            self._trip(f"WAM driver fault: {self._can.fault}")
            return
        q, t = self._can.positions()
        q, t = np.asarray(q, np.float64), float(t)
        if self._can.fault is not None:  # set while reading: q is not a new measurement
            self._trip(f"WAM driver fault: {self._can.fault}")
            return
        if q.shape != (self.nv,) or not np.all(np.isfinite(q)):
            self._trip(f"WAM reading {q!r} is not {self.nv} finite angles (rad)")
            return
        if not np.isfinite(t) or t < self.t_s:
            self._trip(f"WAM reading time {t!r} s is before the previous one ({self.t_s!r} s)")
            return
        if t > self.t_s:  # a repeated reading (same time) carries no new velocity information
            dt = t - self.t_s
            wdt = self.omega_rad_s * dt
            v = (q - self.q_rad) / dt
            self.qdot_est_rad_s = (self.qdot_est_rad_s + wdt * v) / (1.0 + wdt)
        self.q_rad, self.t_s = q, t

    def command(self, qdot_rad_s: np.ndarray) -> None:
        """Integrate the velocity command into ``q_ref`` and send this period's torques (module doc)."""
        self._check_open()
        qdot = np.asarray(qdot_rad_s, np.float64)
        if qdot.shape != (self.nv,) or not np.all(np.isfinite(qdot)):
            raise InvalidParameter("qdot_rad_s", qdot_rad_s, f"must be {self.nv} finite velocities (rad/s)")
        if self.fault is not None:
            return
        qdot = np.clip(qdot, -self.velocity_rad_s, self.velocity_rad_s)
        q_ref = self.q_ref_rad + qdot * self.period_s
        self.q_ref_rad = np.clip(
            q_ref, np.minimum(self.lower_rad, self.q_ref_rad), np.maximum(self.upper_rad, self.q_ref_rad)
        )
        self._send(qdot)

    def _send(self, qdot_cmd: np.ndarray) -> None:
        try:
            pd = self.kp_nm_rad * (self.q_ref_rad - self.q_rad) + self.kd_nm_s_rad * (
                qdot_cmd - self.qdot_est_rad_s
            )
            tau = np.clip(pd, -self.torque_nm, self.torque_nm) + self.gravity(self.q_rad)
            if not np.all(np.isfinite(tau)):
                self._trip(f"WAM torque {tau!r} N m is not finite")
                return
            self._can.send_torques(tau)
            self.tau_nm = tau
        except Exception as exc:
            self._trip(f"WAM send failed: {type(exc).__name__}: {exc}")

    def stop(self) -> None:
        """Zero velocity: hold the last measured angles with gravity compensation (never raises)."""
        try:
            if not self._opened or self.fault is not None:
                return
            self.q_ref_rad = self.q_rad.copy()
            self._send(np.zeros(self.nv))
        except Exception as exc:
            self._trip(f"WAM stop failed: {type(exc).__name__}: {exc}")

    def close(self) -> None:
        """Idle the arm (no torque: it is not held, park it first) and close the bus."""
        if self._opened:
            self._idle()
        self._opened = False
        self._can.close()

    # --- helpers ------------------------------------------------------------------------------------

    def gravity(self, q_rad: np.ndarray) -> np.ndarray:
        """g(q) (nv,) N m from the compiled model (float64 NumPy out)."""
        return np.asarray(self.gravity_compiled(np.asarray(q_rad, self.dtype)), np.float64)

    def _check_open(self) -> None:
        if not self._opened:
            raise DriverError("WAM servo: call open() first")

    def _trip(self, why: str) -> None:
        if self.fault is None:
            self.fault = why
            self._idle()

    def _idle(self) -> None:
        try:
            self._can.idle()
        except Exception:  # idling is the last resort; a failure is already a fault
            pass
