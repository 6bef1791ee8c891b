"""The WAM's bring-up and bus rules against libbarrett, fact by fact (docs/wam-can.md, "Checked").

Each test pins one libbarrett fact and fails on the value or behaviour bcijax had before (noted in
each docstring). The reference is libbarrett's source as read and cited in docs/wam-can.md; the frames
the driver sends are read back from the emulator's log of host frames, not from the driver.
"""

import logging
import time

import can
import numpy as np
import pytest
from test_wam_can import Q0, Rig, wait_for

from bcijax.hardware.driver import DriverError
from bcijax.hardware.wam import firmware_problems, puck
from bcijax.hardware.wam.frames import Frame
from bcijax.hardware.wam.properties import MotorMode, MotorProp, Role, SafetyMode, SafetyProp
from bcijax.hardware.wam.safety_puck import limit_problems, torque_limits, velocity_limits

SM = puck.SAFETY_PUCK_ID


def host_frames(emu, to=None, prop=None):
    """(time, to, prop, value) of every SET and GET the host sent (value None for a GET)."""
    out = []
    for t, frame in list(emu.host_log):
        if len(frame.data) == 8:
            continue  # packed torques
        dst, p, is_set, value = puck.parse_host_frame(frame)
        if (to is None or dst == to) and (prop is None or p == prop):
            out.append((t, dst, p, value if is_set else None))
    return out


def test_libbarrett_constants():
    """puck.h TURN_OFF_TIME 0.01 (was 0.002 here), WAKE_UP_TIME 1.0; safety_module.h
    VELOCITY_FAULT_HISTORY_BUFFER_SIZE 5 (was 8); bus_manager.cpp drops bus id 1344."""
    assert puck.TURN_OFF_TIME_S == 0.01 and puck.WAKE_UP_TIME_S == 1.0
    assert puck.VELOCITY_FAULT_HISTORY == 5
    assert puck.SAFETY_BROADCAST_ID == 1344 == 0x540 == puck.encode_bus_id(10, 0x400)
    assert puck.MIN_MOTOR_VERS == 65 and puck.MIN_SAFETY_VERS == 61


def test_wake_waits_turn_off_time_between_pucks():
    """Puck::wake: SET STAT READY one puck at a time, TURN_OFF_TIME apart, WAKE_UP_TIME after."""
    r = Rig(asleep=True, turn_off_s=0.009, wake_s=0.2, online_s=0.05)  # real turn-off, short boot
    try:
        r.wam.turn_off_wait_s, r.wam.wake_wait_s = 0.01, 0.25
        r.wam.open()
        wakes = [(t, n) for t, n, _, v in host_frames(r.emu, prop=MotorProp.STAT) if v == puck.Status.READY]
        assert [n for _, n in wakes] == [SM, 1, 2, 3, 4, 5, 6, 7]
        motor = [t for t, n in wakes if n != SM]
        assert min(np.diff(motor)) >= 0.01
        assert r.emu.bus_off_events == [] and r.wam.versions == {**dict.fromkeys(range(1, 8), 175), SM: 200}
    finally:
        r.close()


@pytest.mark.parametrize(
    "turn_off_s, wake_s, match",
    [
        (0.002, 0.25, "bus-off"),
        (0.01, 0.03, "failed to wake puck 10: no answer|bus-off"),
        (0.01, 0.1, "bus-off"),
    ],
)
def test_a_too_short_wake_wait_fails_as_the_bus_does(turn_off_s, wake_s, match, caplog):
    """2 ms between wakes (bcijax's old wait) talks while a transceiver goes off: bus-off. A wake wait
    shorter than the pucks' boot talks to them while they are off the bus (no answer) or while their
    transceivers come back (bus-off)."""
    r = Rig(asleep=True, turn_off_s=0.009, wake_s=0.2, online_s=0.1)  # coming back on from 0.1 s to 0.2 s
    try:
        r.wam.turn_off_wait_s, r.wam.wake_wait_s = turn_off_s, wake_s
        with caplog.at_level(logging.ERROR), pytest.raises(DriverError, match=match):
            r.wam.open(timeout_s=0.2)
        if match == "bus-off":  # (the middle case may end bus-off too, on a loaded machine)
            assert r.emu.bus_off_events and r.emu.frames_lost >= 1
    finally:
        r.close()


def test_wake_with_libbarrett_timings():
    """libbarrett's own waits (10 ms, 1 s) against pucks that need 5 ms and 0.9 s (about 1.1 s). The
    emulated pucks' timers run on an emulator thread, which a loaded 2-core machine can delay by a
    millisecond or more: with a 9 ms puck this bused off once in a full suite run (2026-12-25)."""
    r = Rig(asleep=tuple(range(1, 8)), turn_off_s=0.005, wake_s=0.9, online_s=0.05, monitor_vers=9)
    try:
        r.wam.turn_off_wait_s, r.wam.wake_wait_s = puck.TURN_OFF_TIME_S, puck.WAKE_UP_TIME_S
        r.wam.open()
        assert r.emu.bus_off_events == []
        assert set(r.wam.versions.values()) == {175, 200}  # VERS read again once awake, not the monitor's 9
    finally:
        r.close()


def test_bring_up_order_and_values():
    """SafetyModule(): DEF/LOAD of VL1, VL2, TL1, TL2, each a blocking SET; LowLevelWam(): MODE IDLE to
    the WAM group, IFAULT = 5 (was 8, and only when zeroing) even on a zeroed WAM; the host never sets
    MODE TORQUE (it did): the safety system does on Shift-activate."""
    r = Rig(limits={"vl2": 0, "tl2": 8000})  # what an earlier program left in RAM
    try:
        assert {"VL2=0: the safety puck never faults on velocity"} <= set(r.wam.safety_state().problems)
        r.wam.open()
        sm = [(p, v) for _, _, p, v in host_frames(r.emu, to=SM)]
        limits = [(p, v) for p, v in sm if p in (SafetyProp.DEF, SafetyProp.LOAD, SafetyProp.STAT)]
        expected = []
        for prop in (45, 46, 47, 48):  # VL1, VL2, TL1, TL2
            expected += [(SafetyProp.DEF, prop), (SafetyProp.LOAD, prop), (SafetyProp.STAT, None)]
        i = next(k for k, x in enumerate(limits) if x[0] == SafetyProp.DEF)
        assert limits[i : i + 12] == expected
        state = r.wam.safety_state()
        assert (state.vl1, state.vl2, state.tl1, state.tl2) == (2048, 4096, 4731, 5204)  # the saved values
        assert state.problems == [] and state.mode == "ACTIVE" and state.zeroed
        assert [v for p, v in sm if p == SafetyProp.IFAULT] == [5]
        sets = [(to, p, v) for _, to, p, v in host_frames(r.emu) if v is not None]
        assert (puck.GROUP_WAM, MotorProp.MODE, MotorMode.IDLE) in sets
        assert not [x for x in sets if x[1] == MotorProp.MODE and x[0] != SM and x[2] != MotorMode.IDLE]
        assert all(r.emu.props[n][MotorProp.MODE] == MotorMode.TORQUE for n in puck.WAM_PUCK_IDS)
    finally:
        r.close()


def test_define_position_order():
    """LowLevelWam::definePosition: IFAULT = 5, SET P = floor(j2pp home) per puck, ZERO = 1; then the
    constructor's IFAULT = 5 again."""
    home = Q0 + 0.05
    r = Rig(zeroed=False, driver_kw={"define_home_rad": home})
    try:
        r.wam.open()
        seq = [(to, p, v) for _, to, p, v in host_frames(r.emu) if v is not None]
        seq = [
            x
            for x in seq
            if x[1] in (SafetyProp.IFAULT, SafetyProp.ZERO, MotorProp.P) and x[0] != puck.GROUP_WAM
        ]
        counts = np.floor(r.wam.tr.j2pp @ home).astype(int)
        assert seq == [
            (SM, SafetyProp.IFAULT, 5),
            *[(n, MotorProp.P, int(c)) for n, c in zip(puck.WAM_PUCK_IDS, counts, strict=True)],
            (SM, SafetyProp.ZERO, 1),
            (SM, SafetyProp.IFAULT, 5),
        ]
    finally:
        r.close()


def test_ifault_covers_the_jump_of_a_redefined_position():
    """Why IFAULT: the safety puck's velocity comes from counts; a redefined position jumps them."""
    for ifault, faults in ((0, True), (5, False)):
        r = Rig(driver_kw={"safety_poll_every": 1})
        try:
            r.wam.open()
            r.emu.props[SM][SafetyProp.IFAULT] = 0
            r.wam.set(SM, SafetyProp.IFAULT, ifault)
            r.wam.set(3, MotorProp.P, int(r.emu.position_counts()[2]) + 20000)  # a jump of 20000 counts
            for _ in range(8):
                r.wam.positions()
                r.wam.send_torques(r.wam.tr.pt2j @ np.zeros(7))
            assert (r.emu.safety_fault is not None) == faults
        finally:
            r.close()


class InjectingBus(can.BusABC):
    """The driver's bus, with a safety-board broadcast (0x540) and a host frame put before every
    frame it receives: they arrive between cycles and inside positions()."""

    def __init__(self, bus):
        self.inner, self.queue = bus, []
        super().__init__(channel="injecting")

    def send(self, msg, timeout=None):
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        if not self.queue:
            msg = self.inner.recv(timeout)
            if msg is None:
                return None, False
            broadcast = can.Message(arbitration_id=0x540, data=b"\x00\x02", is_extended_id=False)
            host = can.Message(arbitration_id=puck.encode_bus_id(0, 3), data=b"\x30", is_extended_id=False)
            self.queue = [broadcast, host, msg]
        return self.queue.pop(0), False


def test_broadcast_and_host_frames_are_discarded_everywhere():
    """bus_manager.cpp drops 0x540 (bcijax faulted on it between cycles and in positions());
    can_socket-linux.cpp filters out frames from a host."""
    r = Rig(wrap_bus=InjectingBus, broadcast_period_s=0.0005, driver_kw={"safety_poll_every": 3})
    try:
        r.wam.open()
        for _ in range(50):
            r.wam.positions()
            r.wam.send_torques(np.zeros(7) + r.wam.tr.pt2j @ np.zeros(7))
            r.emu.send_raw(0x540, b"\x00\x02")  # between cycles, from the emulator itself
        assert r.wam.fault is None, r.wam.fault
        assert r.wam.broadcasts_discarded > 100 and r.wam.link.host_frames_discarded > 100
    finally:
        r.close()


def test_error_frame_is_a_fault():
    """CANSocket::receiveRaw fails on CAN_ERR_FLAG: an error frame (bus-off) is a fault."""
    r = Rig()
    try:
        r.wam.open()
        r.emu._bus.send([can.Message(arbitration_id=puck.CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8))])
        time.sleep(0.01)
        r.wam.positions()
        assert r.wam.fault is not None and "bus-off" in r.wam.fault
    finally:
        r.close()


def test_firmware_range_from_the_property_tables():
    """property_list.cpp: the ids used are those of PL_Motor rows 11-20 (VERS >= 65) and PL_Safety
    row 8 (VERS >= 61); bcijax refused motor VERS < 175 before."""
    ok = {**dict.fromkeys(range(1, 8), 65), SM: 61}
    assert firmware_problems(ok) == []
    problems = firmware_problems({**ok, 3: 64, SM: 60})
    assert (
        len(problems) == 2 and "puck 3" in problems[0] and "VERS=64" in problems[0] and ">= 65" in problems[0]
    )
    assert "puck 10" in problems[1] and "VERS=60" in problems[1] and ">= 61" in problems[1]
    assert firmware_problems({1: 200}) and "reported no VERS" in firmware_problems({1: 200})[0]
    r = Rig(vers={3: 100})  # refused before (< 175), supported now
    try:
        r.wam.open()
        assert r.wam.read_versions()[3] == 100 and r.wam.fault is None
    finally:
        r.close()
    r = Rig(vers={3: 40})
    try:
        with pytest.raises(DriverError, match=r"puck 3 .*VERS=40"):
            r.wam.open(timeout_s=0.2)
    finally:
        r.close()


@pytest.mark.parametrize(
    "node, prop, value, match",
    [(4, MotorProp.ROLE, Role.SAFETY, "puck 4 has ROLE"), (7, MotorProp.POLES, 8, "puck 7 has POLES=8")],
)
def test_roles_and_the_wrist_are_checked(node, prop, value, match):
    """SpecialPuck::setPuck: a puck of the wrong type (ROLE & 0x1F) is refused. ProductManager picks
    wam7w.conf (whose j2mp is the default) when puck 7 has POLES 6; with gimbals (8) it is refused."""
    r = Rig()
    try:
        r.emu.props[node][prop] = value
        with pytest.raises(DriverError, match=match):
            r.wam.open(timeout_s=0.2)
    finally:
        r.close()


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"safety_mode": SafetyMode.ACTIVE}, "Shift-idle first"),
        ({"safety_mode": SafetyMode.ESTOP}, "release the E-stop"),
        ({"operator": False}, "press Shift-activate"),
    ],
)
def test_waits_for_shift_idle_then_shift_activate(kw, match):
    """ProductManager::waitForWam waits for Shift-idle, getWam7 for Shift-activate (50 ms polls)."""
    r = Rig(**kw)
    try:
        t0 = time.monotonic()
        with pytest.raises(DriverError, match=match):
            r.wam.open(timeout_s=0.15)
        assert time.monotonic() - t0 >= 0.1
        assert all(r.emu.props[n][MotorProp.MODE] == MotorMode.IDLE for n in puck.WAM_PUCK_IDS)
    finally:
        r.close()


def test_preflight_interface():
    """read_versions, firmware_problems, safety_state, round_trip_s and the emulator's failure hooks."""
    r = Rig(asleep=True, vers={5: 50}, zeroed=False)
    try:
        versions = r.wam.read_versions()  # wakes them first
        assert versions == {1: 175, 2: 175, 3: 175, 4: 175, 5: 50, 6: 175, 7: 175, SM: 200}
        assert len(firmware_problems(versions)) == 1
        state = r.wam.safety_state()
        assert state.mode == "IDLE" and not state.zeroed and state.problems == []
        r.emu.silence(6)
        assert 6 not in r.wam.read_versions()
        r.emu.set_safety_mode(SafetyMode.ESTOP)
        assert r.wam.safety_state().mode == "ESTOP"
        rt = r.wam.round_trip_s(10, node=SM)
        assert rt.shape == (10,) and np.all(rt > 0)
        r.emu.set_reply_delay(0.004)
        assert np.median(r.wam.round_trip_s(5, node=SM)) >= 0.004
    finally:
        r.close()


def test_frame_log_sanity():
    """The host log the tests read is the frames the driver sent, in order."""
    r = Rig()
    try:
        r.wam.get(SM, SafetyProp.MODE)
        assert wait_for(lambda: len(r.emu.host_log) >= 1)
        assert r.emu.host_log[-1][1] == Frame(0x00A, bytes([SafetyProp.MODE]))
    finally:
        r.close()


def test_limit_units_and_problems():
    """SafetyModule::setTorqueLimit: TL2 = int(fault * ipnm), TL1 = int(0.9 fault * ipnm);
    setVelocityLimit: VL2 = int(fault * 0x1000), VL1 likewise; VL2 = 0 never faults."""
    assert torque_limits(3.0) == (8100, 7290) and torque_limits(1.0, 0.5, ipnm=3000) == (3000, 1500)
    assert velocity_limits(1.5) == (6144, 5529) and velocity_limits(0.0) == (0, 0)
    ok = {"vl1": 2048, "vl2": 4096, "tl1": 4731, "tl2": 5204}
    assert limit_problems(ok) == [] and limit_problems(ok, loaded=ok) == []
    bad = limit_problems({"vl1": 5000, "vl2": 4096, "tl1": 9000, "tl2": 8500}, loaded=ok)
    assert any("VL1=5000 is above VL2" in p for p in bad) and any("TL2=8500 is above" in p for p in bad)
    assert sum("loaded at open" in p for p in bad) == 3
