"""A simulated WAM on a python-can virtual bus: seven motor pucks and the safety puck over MuJoCo C.

:class:`WamEmulator` answers the frames of :mod:`bcijax.hardware.wam.puck` as the pucks would: GET and
SET of stored properties (replies to feedback group 6), position GETs with 22-bit counts computed
from the simulated joint angles through ``j2pp`` (to group 3), group GETs and SETs (groups 0 and 4),
and packed torque frames (groups 1 and 2). When both torque groups of a command have arrived it
converts the currents back to joint torques (``pt2j``), applies them through ``qfrc_applied`` to the
project's WAM model (actuators disabled) and advances the physics by one ``dt_s``: simulated time
moves per command, not with the wall clock, so a run is deterministic.

Its safety puck, like the real one, faults on torque (any puck current beyond TL2) and on velocity
(here: any joint speed beyond ``vel_limit_rad_s``; the real one limits m/s at the elbow and end
point), unless in TORQUE mode and ACTIVE. On a fault it goes to E-stop, idles every puck, ignores
torques from then on (the arm moves under gravity alone) and sends an unsolicited MODE reply.

Test hooks: :meth:`silence` a puck, :meth:`corrupt_next_positions` (truncated / unknown-ID / duplicate
/ malformed reply), :meth:`send_raw`; :attr:`torque_log`, :attr:`frames_rejected`, :attr:`q_rad`.
"""

from __future__ import annotations

import logging
import threading

import can
import mujoco
import numpy as np

from bcijax.errors import InvalidParameter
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
from bcijax.robots import load_model

log = logging.getLogger(__name__)

CORRUPTIONS = ("truncate", "unknown_id", "duplicate", "bad_reply")


class WamEmulator:
    """The simulated WAM (see the module docstring). Use as a context manager or start()/stop()."""

    def __init__(
        self,
        channel: str,
        dt_s: float = 0.002,
        q0_rad: object = None,
        *,
        cts: object = (4096,) * 7,
        ipnm: object = (2700,) * 7,
        tl2_counts: int = 3000,
        vel_limit_rad_s: float = 3.0,
        safety_mode: SafetyMode = SafetyMode.ACTIVE,
        zeroed: bool = True,
        asleep: bool = False,
        motor_vers: int = puck.MIN_MOTOR_VERS,
        safety_vers: int = puck.MIN_SAFETY_VERS,
    ):
        if not 0 < float(dt_s) <= 0.01:
            raise InvalidParameter("dt_s", dt_s, "must be in (0, 0.01] s")
        self.tr = puck.transmission(cts, ipnm)
        self.model = load_model("wam")
        self.model.opt.timestep = float(dt_s)
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ACTUATION
        self.data = mujoco.MjData(self.model)
        q0 = np.zeros(7) if q0_rad is None else puck._vector("q0_rad", q0_rad, 7)
        self.data.qpos[:7] = q0
        mujoco.mj_forward(self.model, self.data)
        self.vel_limit_rad_s, self.dt_s = float(vel_limit_rad_s), float(dt_s)
        stat = Status.RESET if asleep else Status.READY
        self.props: dict[int, dict[int, int]] = {}
        for i, n in enumerate(puck.WAM_PUCK_IDS):
            self.props[n] = {
                MotorProp.VERS: motor_vers,
                MotorProp.ROLE: 0,
                MotorProp.STAT: stat,
                MotorProp.MODE: MotorMode.IDLE,
                MotorProp.T: 0,
                MotorProp.MECH: 0,
                MotorProp.CTS: int(np.asarray(cts)[i]),
                MotorProp.IPNM: int(np.asarray(ipnm)[i]),
            }
        self.props[puck.SAFETY_PUCK_ID] = {
            SafetyProp.VERS: safety_vers,
            SafetyProp.ROLE: 2,
            SafetyProp.STAT: stat,
            SafetyProp.MODE: safety_mode,
            SafetyProp.ZERO: int(zeroed),
            SafetyProp.PEN: 0,
            SafetyProp.SAFE: 0,
            SafetyProp.VL1: 0,
            SafetyProp.VL2: 0,
            SafetyProp.TL1: int(0.9 * tl2_counts),
            SafetyProp.TL2: int(tl2_counts),
            SafetyProp.IFAULT: 0,
        }
        self.offset_counts = np.zeros(7, np.int64)  # P = floor(j2pp q) + offset (SET P redefines it)
        self.torque_log: list[tuple[int, tuple[int, ...]]] = []  # (group id, currents) of every torque frame
        self.applied_log: list[np.ndarray] = []  # (7,) joint torques applied at each physics step
        self.last_currents = np.zeros(7, np.int64)
        self.last_tau_nm = np.zeros(7)
        self.frames_rejected, self.rejections = 0, []  # count and reasons of frames refused
        self.safety_fault: str | None = None
        self.steps = 0
        self._pending: dict[int, tuple[int, ...]] = {}
        self._silent: set[int] = set()
        self._corrupt: tuple[str, int] | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self._thread = threading.Thread(target=self._run, name=f"wam-emulator-{channel}", daemon=True)

    # -- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> WamEmulator:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._bus.shutdown()

    def __enter__(self) -> WamEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- state, read by tests --------------------------------------------------------------------
    @property
    def q_rad(self) -> np.ndarray:
        with self._lock:
            return self.data.qpos[:7].copy()

    @property
    def qdot_rad_s(self) -> np.ndarray:
        with self._lock:
            return self.data.qvel[:7].copy()

    def position_counts(self) -> np.ndarray:
        """(7,) the counts the pucks would report now."""
        with self._lock:
            return self._counts()

    def _counts(self) -> np.ndarray:
        return np.floor(self.tr.j2pp @ self.data.qpos[:7]).astype(np.int64) + self.offset_counts

    # -- test hooks --------------------------------------------------------------------------------
    def silence(self, node: int, silent: bool = True) -> None:
        """Make puck ``node`` stop (or resume) answering."""
        (self._silent.add if silent else self._silent.discard)(node)

    def corrupt_next_positions(self, kind: str, node: int = 3) -> None:
        """Corrupt ``node``'s next position reply: one of :data:`CORRUPTIONS`."""
        if kind not in CORRUPTIONS:
            raise InvalidParameter("kind", kind, f"must be one of {CORRUPTIONS}")
        self._corrupt = (kind, node)

    def send_raw(self, can_id: int, data: bytes) -> None:
        """Put any standard frame on the bus (as if a puck sent it)."""
        self._tx(Frame(can_id, bytes(data)))

    def set_safety_mode(self, mode: SafetyMode) -> None:
        """The pendant: E-stop, Shift-idle or Shift-activate."""
        with self._lock:
            self.props[puck.SAFETY_PUCK_ID][SafetyProp.MODE] = SafetyMode(mode)

    # -- the bus side ----------------------------------------------------------------------------
    def _tx(self, frame: Frame) -> None:
        self._bus.send(can.Message(arbitration_id=frame.can_id, data=frame.data, is_extended_id=False))

    def _reject(self, frame: Frame, why: str) -> None:
        self.frames_rejected += 1
        self.rejections.append(why)
        log.error("emulator rejected frame id=0x%03x data=%s: %s", frame.can_id, frame.data.hex(), why)

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self._bus.recv(timeout=0.02)
            if msg is None:
                continue
            frame = Frame(msg.arbitration_id, bytes(msg.data))
            if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
                self._reject(frame, "not a standard data frame")
                continue
            try:
                with self._lock:
                    self._handle(frame)
            except PuckFrameError as exc:
                self._reject(frame, exc.rule)

    def _handle(self, frame: Frame) -> None:
        from_id, to = puck.decode_bus_id(frame.can_id)
        if from_id != puck.HOST_ID:
            return  # another node's frame (or one of ours, echoed): pucks ignore it
        group_ids = dict(puck.TORQUE_GROUPS)
        if to in group_ids and len(frame.data) == 8:
            self._torques(frame, to)
            return
        if to in group_ids:
            raise PuckFrameError(frame.can_id, frame.data, "a packed torque frame has 8 bytes")
        to, prop, is_set, value = puck.parse_host_frame(frame)
        if to in (puck.GROUP_WAM, puck.GROUP_WHOLE_BUS):
            nodes = puck.WAM_PUCK_IDS
        elif to in self.props:
            nodes = (to,)
        else:
            return  # addressed to a node that is not on this bus
        for n in nodes:
            if n in self._silent:
                continue
            if is_set:
                self._set(n, prop, int(value))  # type: ignore[arg-type]
            elif (
                n != puck.SAFETY_PUCK_ID
                and prop == MotorProp.P
                and self.props[n][MotorProp.STAT] == Status.READY
            ):
                self._position_reply(n)
            elif prop in self.props[n]:
                self._tx(puck.reply_frame(n, prop, self._get(n, prop)))
            else:
                raise PuckFrameError(frame.can_id, frame.data, f"puck {n} has no property {prop}")

    def _get(self, n: int, prop: int) -> int:
        return int(self.props[n][prop])

    def _set(self, n: int, prop: int, value: int) -> None:
        p = self.props[n]
        if n != puck.SAFETY_PUCK_ID and prop == MotorProp.P:
            self.offset_counts[n - 1] += value - self._counts()[n - 1]
            return
        if prop not in p:
            raise PuckFrameError(puck.encode_bus_id(0, n), b"", f"puck {n} has no property {prop}")
        if n == puck.SAFETY_PUCK_ID and prop == SafetyProp.MODE:
            if value > p[prop]:  # the safety puck refuses ESTOP -> IDLE and IDLE -> ACTIVE from the host
                return
        elif (
            n != puck.SAFETY_PUCK_ID
            and prop == MotorProp.MODE
            and self.safety_fault
            and value != MotorMode.IDLE
        ):
            return  # after a safety fault the pucks stay idle
        p[prop] = value

    def _position_reply(self, n: int) -> None:
        frame = puck.position_frame(n, int(self._counts()[n - 1]))
        if self._corrupt is not None and self._corrupt[1] == n:
            kind, self._corrupt = self._corrupt[0], None
            if kind == "truncate":
                frame = Frame(frame.can_id, frame.data[:2])
            elif kind == "unknown_id":
                frame = Frame(puck.encode_bus_id(20, puck.FEEDBACK_POSITION), frame.data)
            elif kind == "bad_reply":
                frame = Frame(frame.can_id, frame.data + b"\x00")  # 4 bytes: no valid position length
            elif kind == "duplicate":
                self._tx(frame)
        self._tx(frame)

    def _torques(self, frame: Frame, group: int) -> None:
        prop, values = puck.unpack_torques(frame.can_id, frame.data)
        if prop != MotorProp.T:
            raise PuckFrameError(frame.can_id, frame.data, f"packed frame for property {prop}, not T")
        ids = dict(puck.TORQUE_GROUPS)[group]
        self.torque_log.append((group, values[: len(ids)]))
        self._pending[group] = values[: len(ids)]
        if len(self._pending) == len(puck.TORQUE_GROUPS):
            currents = np.array([c for g, _ in puck.TORQUE_GROUPS for c in self._pending[g]], np.int64)
            self._pending.clear()
            self._step(currents)

    def _step(self, currents: np.ndarray) -> None:
        sp = self.props[puck.SAFETY_PUCK_ID]
        over = np.abs(currents) > sp[SafetyProp.TL2]
        if self.safety_fault is None and over.any():
            self._fault(
                f"torque fault: puck currents {currents[over].tolist()} beyond TL2={sp[SafetyProp.TL2]}"
            )
        live = self.safety_fault is None and sp[SafetyProp.MODE] == SafetyMode.ACTIVE
        torque_mode = np.array([self.props[n][MotorProp.MODE] == MotorMode.TORQUE for n in puck.WAM_PUCK_IDS])
        applied = np.where(live & torque_mode, currents, 0)
        self.last_currents = applied
        self.last_tau_nm = puck.currents_to_joint_torque(applied, self.tr)
        self.applied_log.append(self.last_tau_nm.copy())
        self.data.qfrc_applied[:7] = self.last_tau_nm
        mujoco.mj_step(self.model, self.data)
        self.steps += 1
        speed = np.abs(self.data.qvel[:7])
        if self.safety_fault is None and np.any(speed > self.vel_limit_rad_s):
            if sp[SafetyProp.IFAULT] > 0:
                sp[SafetyProp.IFAULT] -= 1
            else:
                self._fault(f"velocity fault: joint speeds {np.round(speed, 3).tolist()} rad/s")

    def _fault(self, why: str) -> None:
        self.safety_fault = why
        log.error("emulated safety puck: %s", why)
        self.props[puck.SAFETY_PUCK_ID][SafetyProp.MODE] = SafetyMode.ESTOP
        for n in puck.WAM_PUCK_IDS:
            self.props[n][MotorProp.MODE] = MotorMode.IDLE
        self._tx(puck.reply_frame(puck.SAFETY_PUCK_ID, SafetyProp.MODE, SafetyMode.ESTOP))
