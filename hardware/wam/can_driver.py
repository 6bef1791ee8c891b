"""The WAM's low-level CAN driver: wake the pucks, read positions, send packed torques, go idle.

:class:`WamCan` speaks the puck protocol of :mod:`bcijax.hardware.wam.puck` over a python-can bus
(``can.Bus(interface="socketcan", channel="can0")`` on the robot, ``interface="virtual"`` against
:class:`~bcijax.hardware.wam.emulator.WamEmulator` in tests). One thread calls it, once per servo period:

    q = wam.open()                     wake, check firmware and the safety puck, read CTS/IPNM, TORQUE mode
    q, t = wam.positions()             one group GET of P, seven 22-bit replies -> joint angles
    wam.send_torques(tau_nm)           joint N m -> puck currents -> two packed torque frames
    wam.idle(); wam.close()            zero torque, MODE IDLE on every puck

Any malformed, truncated, unknown-ID, duplicate or unsolicited frame, a missing reply, or a safety
puck that leaves ACTIVE is logged (``logging``) and sets :attr:`WamCan.fault`; the driver then sends
zero torque at once and from then on only zero torque: no nonzero torque ever follows a fault.
"""

from __future__ import annotations

import logging
import time

import can
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.hardware.driver import DriverError
from bcijax.hardware.wam import puck
from bcijax.hardware.wam.puck import (
    Frame,
    MotorMode,
    MotorProp,
    PuckFrameError,
    SafetyMode,
    SafetyProp,
    Status,
)

log = logging.getLogger(__name__)


def to_frame(msg: can.Message) -> Frame:
    """The :class:`Frame` of a received message; extended, remote and error frames raise."""
    data = bytes(msg.data)
    if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
        raise PuckFrameError(msg.arbitration_id & 0x7FF, data, "not a standard 11-bit data frame")
    return Frame(msg.arbitration_id, data)


class WamCan:
    """Low-level driver of a 7-DOF WAM on ``bus`` (see the module docstring).

    ``reply_timeout_s``: the most one reply may take (a real WAM answers in well under 1 ms; the default
    leaves room for a loaded test machine). ``safety_poll_every``: read the safety puck's MODE every so
    many :meth:`positions` calls. ``wake_wait_s``: pause after waking pucks in RESET (libbarrett: 1 s).
    ``define_home_rad``: if the safety puck says the WAM is not zeroed, define the pucks' positions as
    these joint angles (the arm must be at them); without it an unzeroed WAM is refused.
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        j2mp: object = puck.WAM7W_J2MP,
        reply_timeout_s: float = 0.01,
        safety_poll_every: int = 25,
        wake_wait_s: float = puck.WAKE_UP_TIME_S,
        define_home_rad: object | None = None,
        owns_bus: bool = False,
    ):
        if not 0 < float(reply_timeout_s) <= 1.0:
            raise InvalidParameter("reply_timeout_s", reply_timeout_s, "must be in (0, 1] s")
        if (
            isinstance(safety_poll_every, bool)
            or not isinstance(safety_poll_every, int)
            or safety_poll_every < 1
        ):
            raise InvalidParameter("safety_poll_every", safety_poll_every, "must be an integer >= 1")
        if not 0 <= float(wake_wait_s) <= 5.0:
            raise InvalidParameter("wake_wait_s", wake_wait_s, "must be in [0, 5] s")
        self.bus, self.owns_bus = bus, owns_bus
        self.j2mp = np.asarray(j2mp, np.float64)
        puck.transmission(np.ones(7), np.ones(7), self.j2mp)  # validates j2mp now
        self.reply_timeout_s, self.safety_poll_every, self.wake_wait_s = (
            reply_timeout_s,
            safety_poll_every,
            wake_wait_s,
        )
        self.home_rad = (
            None if define_home_rad is None else puck._vector("define_home_rad", define_home_rad, 7)
        )
        self.fault: str | None = None
        self.tr: puck.Transmission | None = None
        self.saturated = np.zeros(7, bool)  # which pucks the last command saturated
        self._q_rad = np.full(7, np.nan)
        self._cycles = 0
        self._opened = self._closed = False

    # -- bus primitives ------------------------------------------------------------------------------
    def _send(self, frame: Frame) -> None:
        self.bus.send(can.Message(arbitration_id=frame.can_id, data=frame.data, is_extended_id=False))

    def _recv(self, deadline: float) -> Frame | None:
        msg = self.bus.recv(timeout=max(0.0, deadline - time.monotonic()))
        return None if msg is None else to_frame(msg)

    def _set_fault(self, why: str) -> None:
        if self.fault is None:
            self.fault = why
            log.error("WAM fault: %s", why)
            self._send_zero_torques()

    def _send_zero_torques(self) -> None:
        for group, ids in puck.TORQUE_GROUPS:
            try:
                self._send(Frame(group, puck.pack_torques([0] * len(ids))))
            except Exception as exc:  # the bus itself may be what failed
                log.error("could not send zero torque to group 0x%03x: %s", group, exc)

    def _drain(self) -> None:
        """Handle frames that arrived unasked (between cycles): a safety-puck MODE change, else a fault."""
        while True:
            try:
                msg = self.bus.recv(timeout=0.0)
                if msg is None:
                    return
                frame = to_frame(msg)
                mode = puck.parse_reply(frame, puck.SAFETY_PUCK_ID, SafetyProp.MODE)
            except PuckFrameError as exc:
                self._set_fault(f"unexpected frame between cycles: {exc}")
                return
            if mode != SafetyMode.ACTIVE:
                self._set_fault(f"safety puck reports MODE={mode} (not ACTIVE)")
                return

    def get(self, node: int, prop: int) -> int:
        """One property of one puck (blocking up to ``reply_timeout_s``); raises :class:`DriverError`."""
        self._send(puck.get_frame(node, prop))
        deadline = time.monotonic() + self.reply_timeout_s
        frame = self._recv(deadline)
        if frame is None:
            raise DriverError(
                f"puck {node} did not answer GET property {prop} within {self.reply_timeout_s} s"
            )
        return puck.parse_reply(frame, node, prop)

    def set(self, node: int, prop: int, value: int) -> None:
        """SET one property of one puck or group (no reply)."""
        self._send(puck.set_frame(node, prop, value))

    # -- the API the servo calls -----------------------------------------------------------------
    def open(self, timeout_s: float = 5.0) -> np.ndarray:
        """Wake the pucks, check firmware, zeroing and the safety puck (waits up to ``timeout_s`` for
        Shift-activate), read CTS and IPNM, put every puck in TORQUE mode at zero torque; return q_rad (7,).

        Raises :class:`DriverError` (the pucks are left idle) on any failure.
        """
        try:
            self._open(float(timeout_s))
        except Exception as exc:
            self._set_fault(f"open failed: {exc}")
            self.idle()
            raise exc if isinstance(exc, DriverError) else DriverError(f"open failed: {exc}") from exc
        return self._q_rad.copy()

    def _open(self, timeout_s: float) -> None:
        nodes = (*puck.WAM_PUCK_IDS, puck.SAFETY_PUCK_ID)
        asleep = [n for n in nodes if self.get(n, MotorProp.STAT) == Status.RESET]
        for n in asleep:  # libbarrett Puck::wake: SET STAT READY, one puck at a time
            self.set(n, MotorProp.STAT, Status.READY)
            time.sleep(0.002 if self.wake_wait_s else 0.0)
        if asleep:
            time.sleep(self.wake_wait_s)
        for n in nodes:
            stat = self.get(n, MotorProp.STAT)
            if stat != Status.READY:
                raise DriverError(f"puck {n} has STAT={stat} after waking (want READY={Status.READY:d})")
            vers = self.get(n, MotorProp.VERS)
            least = puck.MIN_SAFETY_VERS if n == puck.SAFETY_PUCK_ID else puck.MIN_MOTOR_VERS
            if vers < least:
                raise DriverError(
                    f"puck {n} has firmware VERS={vers}; this driver's property ids need >= {least}"
                )
        sm = puck.SAFETY_PUCK_ID
        if self.get(sm, SafetyProp.MODE) == SafetyMode.ESTOP:
            raise DriverError("the safety puck is in E-stop: release it, then Shift-idle")
        cts = [self.get(n, MotorProp.CTS) for n in puck.WAM_PUCK_IDS]
        ipnm = [self.get(n, MotorProp.IPNM) for n in puck.WAM_PUCK_IDS]
        try:
            self.tr = puck.transmission(cts, ipnm, self.j2mp)
        except InvalidParameter as exc:
            raise DriverError(f"bad CTS {cts} or IPNM {ipnm}: {exc}") from exc
        defined = self.get(sm, SafetyProp.ZERO) != 1
        if defined:
            if self.home_rad is None:
                raise DriverError("the WAM is not zeroed: pass define_home_rad with the arm at those angles")
            self.set(sm, SafetyProp.IFAULT, 8)  # libbarrett definePosition: ignore the jump in position
            for n, c in zip(puck.WAM_PUCK_IDS, puck.q_rad_to_counts(self.home_rad, self.tr), strict=True):
                self.set(n, MotorProp.P, int(c))
            self.set(sm, SafetyProp.ZERO, 1)
        deadline = time.monotonic() + timeout_s
        while (mode := self.get(sm, SafetyProp.MODE)) != SafetyMode.ACTIVE:
            if mode == SafetyMode.ESTOP or time.monotonic() > deadline:
                raise DriverError(f"the safety puck is in MODE={mode}, not ACTIVE: press Shift-activate")
            time.sleep(0.05)
        self._send_zero_torques()
        self.set(puck.GROUP_WAM, MotorProp.MODE, MotorMode.TORQUE)
        for n in puck.WAM_PUCK_IDS:
            if (mode := self.get(n, MotorProp.MODE)) != MotorMode.TORQUE:
                raise DriverError(f"puck {n} reports MODE={mode} after SET MODE TORQUE")
        self._opened = True
        self.positions()
        if self.fault is not None:
            raise DriverError(self.fault)
        if defined and np.any(np.abs(self._q_rad - self.home_rad) > 2 * np.abs(self.tr.p2jp).sum(axis=1)):
            raise DriverError(
                f"the pucks did not take the defined home: read {self._q_rad.round(5).tolist()}"
            )

    def positions(self) -> tuple[np.ndarray, float]:
        """``(q_rad (7,), t_s)``: one group GET of P, seven position replies, ``q = p2jp @ counts``.

        ``t_s`` is ``time.monotonic()`` when the request went out. After a fault (set here or before),
        returns the last good angles without bus traffic; check :attr:`fault`.
        """
        if not self._opened or self.tr is None:
            raise DriverError("positions() before open()")
        if self.fault is not None:
            return self._q_rad.copy(), time.monotonic()
        self._drain()
        if self.fault is not None:
            return self._q_rad.copy(), time.monotonic()
        poll = self._cycles % self.safety_poll_every == 0
        self._cycles += 1
        t_s = time.monotonic()
        self._send(puck.get_frame(puck.GROUP_WAM, MotorProp.P))
        if poll:
            self._send(puck.get_frame(puck.SAFETY_PUCK_ID, SafetyProp.MODE))
        counts: dict[int, int] = {}
        safety_mode: int | None = None
        deadline = t_s + self.reply_timeout_s
        while len(counts) < 7 or (poll and safety_mode is None):
            try:
                frame = self._recv(deadline)
                if frame is None:
                    missing = [n for n in puck.WAM_PUCK_IDS if n not in counts]
                    self._set_fault(f"no reply within {self.reply_timeout_s} s from pucks {missing or [10]}")
                    break
                node, to = puck.decode_bus_id(frame.can_id)
                if to == puck.FEEDBACK_POSITION and node in puck.WAM_PUCK_IDS:
                    if node in counts:
                        self._set_fault(
                            f"out of order: a second position reply from puck {node} in one cycle"
                        )
                        break
                    counts[node] = puck.parse_position(frame, node)
                elif node == puck.SAFETY_PUCK_ID:  # the polled MODE, or an unsolicited MODE report
                    mode = puck.parse_reply(frame, node, SafetyProp.MODE)
                    if poll and safety_mode is None:
                        safety_mode = mode
                    elif mode != SafetyMode.ACTIVE:
                        self._set_fault(f"safety puck reports MODE={mode} (not ACTIVE)")
                        break
                else:
                    raise PuckFrameError(
                        frame.can_id, frame.data, "unknown sender or not expected this cycle"
                    )
            except PuckFrameError as exc:
                self._set_fault(f"bad frame: {exc}")
                break
        if self.fault is None and safety_mode is not None and safety_mode != SafetyMode.ACTIVE:
            self._set_fault(f"safety puck reports MODE={safety_mode} (not ACTIVE)")
        if self.fault is None:
            self._q_rad = puck.counts_to_q_rad([counts[n] for n in puck.WAM_PUCK_IDS], self.tr)
        return self._q_rad.copy(), t_s

    def send_torques(self, tau_nm: np.ndarray) -> None:
        """Send (7,) joint torques (N m): ``floor(clip(j2pt @ tau, +/-8191))`` in the two packed groups.

        Non-finite or mis-shaped torques raise :class:`InvalidParameter` before anything is sent. After
        a fault only zero torque is sent.
        """
        tau = np.asarray(tau_nm, np.float64)
        if tau.shape != (7,) or not np.all(np.isfinite(tau)):
            raise InvalidParameter("tau_nm", tau_nm, "must be 7 finite joint torques (N m)")
        if not self._opened or self.tr is None:
            raise DriverError("send_torques() before open()")
        if self.fault is not None or self._closed:
            self._send_zero_torques()
            return
        currents, self.saturated = puck.joint_torque_to_currents(tau, self.tr)
        if self.saturated.any():
            log.warning(
                "puck currents saturated at +/-%d for pucks %s",
                puck.MAX_PUCK_CURRENT,
                [n for n, s in zip(puck.WAM_PUCK_IDS, self.saturated, strict=True) if s],
            )
        try:
            for group, ids in puck.TORQUE_GROUPS:
                self._send(Frame(group, puck.pack_torques([currents[n - 1] for n in ids])))
        except can.CanError as exc:
            self._set_fault(f"could not send torques: {exc}")

    def idle(self) -> None:
        """Zero torque, then SET MODE IDLE on every WAM puck. Never raises."""
        self._send_zero_torques()
        for n in puck.WAM_PUCK_IDS:
            try:
                self.set(n, MotorProp.MODE, MotorMode.IDLE)
            except Exception as exc:
                log.error("could not set puck %d to MODE IDLE: %s", n, exc)

    def close(self) -> None:
        """Idle the arm (if it was opened) and, if this driver owns the bus, shut the bus down."""
        if self._closed:
            return
        if self._opened:
            self.idle()
        self._closed = True
        if self.owns_bus:
            try:
                self.bus.shutdown()
            except Exception as exc:
                log.error("could not shut the CAN bus down: %s", exc)
