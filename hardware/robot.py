"""``bcijax robot``: the two applications on the arms, real or simulated, and the recordings they replay.

    bcijax robot jaco2-pick-place [--params FILE] --input SOURCE [--objects SOURCE] [--sim] [options]
    bcijax robot wam-errp         [--params FILE] --input SOURCE [--start R,C] [--seed S] [--sim] [options]
    bcijax robot check jaco2|wam [--sim] [--params FILE] [--seconds S] [--sdk-path P] [--can CH]
    bcijax robot record jaco2-pick-place|wam-errp --out FILE [--params FILE] [--seed S]

SOURCE is ``lsl:NAME`` (an LSL stream of that name), ``openvibe:HOST:PORT`` (OpenViBE's TCP Writer) or
``replay:FILE`` (a recording, paced on the loop's clock). The classifier stream has 4 channels
(:data:`bcijax.commands.CLASSES_4` order), the decoder stream 2 (``action_index, p_error``), the
object-pose stream 3 (``x, y, z`` m, base frame); ``docs/inputs.md`` has the formats.

``--sim``: the simulated arm: the simulated Kinova SDK (``hardware/jaco2/sim_sdk.c``, MuJoCo C) or the
simulated WAM (the puck emulator in its own process on a socket-pair bus, MuJoCo C), as fast as
possible unless ``--realtime`` (a live input always runs on the wall clock). Without ``--sim`` the
real arm: the Kinova SDK library (``--sdk-path``, else searched) or the CAN bus (``--can``,
socketcan), always in real time, with SCHED_FIFO and locked memory where allowed. Both apps run the
pre-flight check first (``bcijax robot check``; ``--skip-preflight``). Every cycle is logged to
``--log`` (Parquet or CSV), the events next to it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
from pathlib import Path

import numpy as np

from bcijax.errors import BcijaxError, InvalidParameter
from bcijax.hardware.driver import DriverError

RECORDINGS = Path(__file__).with_name("recordings")
#: The shipped demo recordings (``bcijax robot record``; docs/hardware.md says how they were made).
DEMO = {
    "jaco2-pick-place": RECORDINGS / "pick_place_seed0.csv",
    "wam-errp": RECORDINGS / "wam_errp_seed0.csv",
}


def open_source(spec: str, kind: str, clock):
    """The input source of ``spec`` (module docstring) for a ``kind`` stream, opened."""
    from bcijax.hardware.inputs import LslInlet, OpenVibeTcpClient, ReplaySource

    scheme, _, rest = spec.partition(":")
    if scheme == "lsl" and rest:
        # OpenViBE's LSL Export stamps with scenario time (up to 2.x; 3.x with LSL_UseOVTimestamps),
        # not lsl_local_clock(): stamp on arrival
        src = LslInlet(
            name=rest, kind=kind, clock=clock.now, stamps="arrival" if kind != "decoder" else "sender"
        )
    elif scheme == "openvibe" and rest.count(":") == 1:
        host, port = rest.split(":")
        if not port.isdigit():
            raise InvalidParameter("--input", spec, "openvibe:HOST:PORT needs a numeric port")
        src = OpenVibeTcpClient(host, int(port), kind=kind)
    elif scheme == "replay" and rest:
        src = ReplaySource(Path(rest), kind=kind, realtime=True)
    else:
        raise InvalidParameter("--input", spec, "must be lsl:NAME, openvibe:HOST:PORT or replay:FILE")
    src.open(timeout_s=5.0)
    return src


def _document(path: Path | None, kind: str):
    from bcijax import documents

    return documents.defaults(kind) if path is None else documents.load(path, kind=kind)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bcijax robot", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="app", required=True)
    for name, kind in (("jaco2-pick-place", "pick-place"), ("wam-errp", "wam-reach")):
        p = sub.add_parser(name, help=f"the {name} loop")
        p.add_argument(
            "--params", type=Path, default=None, help=f"a {kind} parameter file (default: defaults)"
        )
        p.add_argument("--input", required=True, help="lsl:NAME | openvibe:HOST:PORT | replay:FILE")
        p.add_argument("--sim", action="store_true", help="the simulated arm instead of the real one")
        p.add_argument("--realtime", action="store_true", help="with --sim: pace at the wall clock")
        p.add_argument("--log", type=Path, default=None, help="per-cycle log (.parquet or .csv)")
        p.add_argument("--max-s", type=float, default=600.0, help="stop after this long (s, default 600)")
        p.add_argument("--stale-s", type=float, default=None, help="input watchdog limit (s)")
        p.add_argument("--accel", type=float, default=None, help="safety acceleration bound (rad/s^2)")
        p.add_argument(
            "--skip-preflight",
            action="store_true",
            help="enable the arm without the pre-flight check (loudly warned; not for a real arm)",
        )
    chk = sub.add_parser("check", help="the pre-flight check of an arm, a verdict per item")
    chk.add_argument("arm", choices=("jaco2", "wam"))
    chk.add_argument("--sim", action="store_true", help="the simulated arm")
    chk.add_argument("--params", type=Path, default=None, help="a parameter file: its start pose")
    chk.add_argument("--seconds", type=float, default=2.0, help="the zero-command run (s, default 2)")
    chk.add_argument("--can", default="can0", help="WAM: socketcan channel (default can0)")
    for p in (chk, sub.choices["jaco2-pick-place"]):
        p.add_argument(
            "--sdk-path",
            "--sdk",
            dest="sdk_path",
            type=Path,
            default=None,
            help="Jaco2: the Kinova SDK library, or a folder holding it (USBCommandLayerUbuntu.so or "
            "Kinova.API.USBCommandLayerUbuntu.so; default: searched)",
        )
    pp = sub.choices["jaco2-pick-place"]
    pp.add_argument("--objects", default=None, help="object-pose stream (default: the file's object_m)")
    wam = sub.choices["wam-errp"]
    wam.add_argument(
        "--start", default="3,1", help="start cell row,col 0-based (default 3,1: the seed's (4;2))"
    )
    wam.add_argument("--seed", type=int, default=0, help="the episode's random draws (default 0)")
    wam.add_argument("--can", default="can0", help="socketcan channel of the WAM (default can0)")
    rec = sub.add_parser("record", help="a recording made by the simulation, for replay")
    rec.add_argument("which", choices=sorted(DEMO))
    rec.add_argument("--out", type=Path, required=True)
    rec.add_argument("--params", type=Path, default=None)
    rec.add_argument("--seed", type=int, default=0)
    rec.add_argument(
        "--decoder", default=None, help="wam-errp: the synthetic decoder's TPR,TNR (default: the file's user)"
    )
    return parser


def _jaco2_driver(args, clock, q0_rad):
    """``(driver, simulator or None)``: the simulated SDK with ``--sim``, else the Kinova SDK found."""
    from bcijax.hardware.jaco2.driver import Jaco2Driver

    if args.sim:
        from bcijax.hardware.jaco2.sim import SimJaco2

        sim = SimJaco2(np.asarray(q0_rad, np.float64))
        return Jaco2Driver(sim.sdk, clock=clock.now), sim
    from bcijax.hardware.jaco2.sdk import KinovaSdk

    sdk = KinovaSdk.find(args.sdk_path)
    print(f"bcijax robot: {sdk.describe()}", file=sys.stderr)
    return Jaco2Driver(sdk, clock=clock.now), None


def _jaco2(args, clock):
    from bcijax.hardware.apps.jaco2_pick_place import PickPlaceApp
    from bcijax.sim import pick_place_setup

    config, params = pick_place_setup.from_document(_document(args.params, "pick-place"))
    source = open_source(args.input, "classifier", clock)
    poses = None if args.objects is None else open_source(args.objects, "pose", clock)
    app = PickPlaceApp(config, params, source, poses)
    driver, sim = _jaco2_driver(args, clock, params.q0_rad)
    return driver, app, "jaco2", sim


class _BusAndArm:
    """What a WAM run holds besides its driver: the bus (shared by the pre-flight's and the app's
    driver, so neither shuts it down) and, with ``--sim``, the emulator's process; :meth:`stop` ends both."""

    def __init__(self, bus, emulator=None):
        self.bus, self.emulator = bus, emulator

    def stop(self) -> None:
        try:
            self.bus.shutdown()
        finally:
            if self.emulator is not None:
                self.emulator.stop()


def _wam_driver(args, clock, q0_rad):
    """``(driver, _BusAndArm)``: the simulated WAM (the puck emulator in its own process, on a socket
    bus) with ``--sim``, else the WAM on socketcan ``--can``."""
    from bcijax.hardware.wam import TorqueServo, WamCan

    if args.sim:
        from bcijax.hardware.wam import start_sim_wam

        emulator, bus = start_sim_wam(np.asarray(q0_rad, np.float64))
        held = _BusAndArm(bus, emulator)
        try:  # a generous reply timeout: the emulator is a process that a loaded machine may stall
            return TorqueServo(WamCan(bus, reply_timeout_s=0.5)), held
        except BaseException:  # (building the servo compiles its gravity model: seconds)
            held.stop()
            raise
    import can

    try:
        bus = can.Bus(interface="socketcan", channel=args.can)
    except (OSError, can.CanError) as exc:
        raise DriverError(f"the WAM's CAN bus {args.can!r} could not be opened: {exc}") from exc
    held = _BusAndArm(bus)
    try:
        return TorqueServo(WamCan(bus)), held
    except BaseException:
        held.stop()
        raise


def _wam(args, clock):
    from bcijax.hardware.apps.wam_errp import WamErrPApp

    try:
        start = tuple(int(x) for x in args.start.split(","))
    except ValueError as exc:
        raise InvalidParameter("--start", args.start, "must be row,col (0-based integers)") from exc
    app = WamErrPApp(
        _document(args.params, "wam-reach"), open_source(args.input, "decoder", clock), start, args.seed
    )
    driver, held = _wam_driver(args, clock, app.q_start)
    return driver, app, "wam", held


class PreflightFailed(BcijaxError):
    """The pre-flight check failed: the arm is not enabled."""


def preflight(arm: str, driver, start_rad, start_name: str, args, seconds: float = 2.0, keep_open=False):
    """The pre-flight report of ``driver`` (printed, a line per item, on stderr); raises
    :class:`PreflightFailed` when it fails, unless ``args.skip_preflight`` (then a loud warning, and
    None). ``keep_open``: a passing check leaves the arm open and at rest for the app's loop."""
    from bcijax.hardware import preflight as pf

    if getattr(args, "skip_preflight", False):
        print(
            "bcijax robot: WARNING: --skip-preflight: the arm is enabled WITHOUT the pre-flight check "
            "(firmware, safety state, joints, round trip, a zero-command run)",
            file=sys.stderr,
        )
        return None
    bounds = pf.bounds(arm, seconds=seconds)
    if args.sim:  # a simulated arm's timing is this machine's load, not an arm's: judged loosely
        bounds = bounds._replace(round_trip_s=pf.SIM_ROUND_TRIP_S, max_missed=pf.SIM_MAX_MISSED)
    if arm == "jaco2":
        from bcijax.hardware import preflight_jaco2 as checks
    else:
        from bcijax.hardware import preflight_wam as checks
    realtime = not args.sim or bool(getattr(args, "realtime", False))
    report = checks.check(driver, start_rad, start_name, bounds, keep_open=keep_open, realtime=realtime)
    for line in report.lines():
        print(f"bcijax robot: {line}", file=sys.stderr)
    if not report.ok:
        failed = "; ".join(f"{i.name}: {i.detail}" for i in report.failures())
        raise PreflightFailed(f"pre-flight {arm} failed, the arm was not enabled ({failed})")
    return report


def _start_pose(args, arm: str):
    """The pose a check expects: the parameter file's start (``--params``), else the park pose."""
    from bcijax.robots import park_pose

    if args.params is None:
        return park_pose(arm), "park pose"
    if arm == "jaco2":
        from bcijax.sim import pick_place_setup

        _, params = pick_place_setup.from_document(_document(args.params, "pick-place"))
        return np.asarray(params.q0_rad, np.float64), f"start pose of {args.params}"
    from bcijax.sim import wam_reach

    reach = _document(args.params, "wam-reach").params.reach
    return np.asarray(wam_reach.start_configuration(reach), np.float64), f"start pose of {args.params}"


def _check(args) -> int:
    """``bcijax robot check``: the report, exit 0 when it passed, 1 when it failed."""
    from bcijax.hardware import loop

    if not (np.isfinite(args.seconds) and 0 < args.seconds <= 60):
        raise InvalidParameter("--seconds", args.seconds, "must be in (0, 60] s")
    start, name = _start_pose(args, args.arm)
    clock = loop.MonotonicClock()
    build = _jaco2_driver if args.arm == "jaco2" else _wam_driver
    try:
        driver, sim = build(args, clock, start)
    except BcijaxError as exc:  # no library, no bus: the connect item's failure, in its words
        print(f"bcijax robot: FAIL  connect  {exc}", file=sys.stderr)
        print(f"bcijax robot: pre-flight {args.arm}: FAILED (nothing else could be checked)", file=sys.stderr)
        return 1
    try:
        preflight(args.arm, driver, start, name, args, args.seconds)
    except PreflightFailed:
        return 1
    finally:
        if sim is not None and hasattr(sim, "stop"):
            sim.stop()
    return 0


def _record(args) -> int:
    from bcijax.hardware.apps import record

    if args.which == "jaco2-pick-place":
        table, result, seed = record.pick_place_recording(_document(args.params, "pick-place"), args.seed)
        note = f"seed {seed}: completed in {float(result.time_s):.2f} s"
    else:
        doc = _document(args.params, "wam-reach")
        if args.decoder is not None:
            try:
                tpr, tnr = (float(x) for x in args.decoder.split(","))
            except ValueError as exc:
                raise InvalidParameter("--decoder", args.decoder, "must be TPR,TNR (two numbers)") from exc
            from bcijax.users import errp_user

            user = errp_user.errp_user_params(tpr=tpr, tnr=tnr, dtype=np.asarray(doc.params.user.tpr).dtype)
            doc = doc._replace(params=doc.params._replace(user=user))
        table, result = record.errp_recording(doc, args.seed)
        note = f"seed {args.seed}: {int(result.n_actions)} actions, converged {bool(result.converged)}"
    record.save(table, args.out)
    print(f"{len(table)} samples -> {args.out} ({note})")
    return 0


LIVE_SCHEMES = ("lsl", "openvibe")


def live_inputs(args) -> list[str]:
    """The ``--input`` / ``--objects`` sources of ``args`` that are live streams (not replays)."""
    specs = [args.input, getattr(args, "objects", None)]
    return [s for s in specs if s and s.partition(":")[0] in LIVE_SCHEMES]


def run(args) -> dict[str, object]:
    """Build the app and the driver of ``args``, run the loop, return the summary (also printed)."""
    from bcijax.hardware import loop, safety

    if not args.sim and args.realtime is False:
        args.realtime = True  # a real arm always runs on the wall clock
    live = live_inputs(args)
    if live and not args.realtime:
        # a live stream's samples come on the wall clock: on simulated time the watchdog and the
        # filter periods would measure the wrong clock (a 5 s bound firing 9 s late, say)
        print(
            f"bcijax robot: {', '.join(live)} is a live stream: the simulated arm runs on the wall clock "
            "(as with --realtime)",
            file=sys.stderr,
        )
        args.realtime = True
    clock = loop.MonotonicClock() if args.realtime else loop.SimulatedClock()
    build = _jaco2 if args.app == "jaco2-pick-place" else _wam
    note = f"bcijax robot: {args.app}: compiling the app's steps (Ctrl-C stops cleanly)"
    print(note, file=sys.stderr, flush=True)
    with _sigint_noted() as interrupted:
        driver, app, arm, sim = build(args, clock)
    if interrupted:  # a SIGINT whose KeyboardInterrupt a callback from C swallowed (seen under load)
        if sim is not None and hasattr(sim, "stop"):
            sim.stop()
        raise KeyboardInterrupt
    try:
        start = None
        if not args.skip_preflight:
            start = app.q_start if arm == "wam" else np.asarray(app.params.q0_rad[0], np.float64)
        # the WAM stays open and held after a passing check (closing it idles the arm, and opening it
        # again would need a second Shift-activate); the Jaco2's API is opened afresh by the app
        held = arm == "wam"
        report = preflight(arm, driver, start, "app's start pose", args, keep_open=held)
    except BaseException:
        if sim is not None and hasattr(sim, "stop"):
            sim.stop()
        raise
    stale = args.stale_s if args.stale_s is not None else (0.5 if arm == "jaco2" else 5.0)
    try:
        result = loop.run(
            driver,
            app,
            safety.safety_limits(arm, args.accel),
            stale_s=stale,
            clock=clock,
            realtime=args.realtime,
            max_s=args.max_s,
            log_path=args.log,
            key_estop=args.realtime,
            opened=report is not None and held,  # the pre-flight left the WAM open, held at rest
        )
    finally:
        if sim is not None and hasattr(sim, "stop"):
            sim.stop()
    p50, p99, worst = result.compute_percentiles_s()
    summary = {
        "app": args.app,
        "arm": "simulated" if args.sim else "real",
        "stop": result.stop_reason,
        "cycles": result.cycles,
        "missed_deadlines": result.missed,
        "compute_ms_p50_p99_max": [round(1e3 * x, 3) for x in (p50, p99, worst)],
        "realtime": None if result.realtime is None else result.realtime.message,
        "app_latency_ms": round(1e3 * result.app_latency_s, 3),
        "late_steps": result.late_steps,
        **app.summary(),
    }
    print(json.dumps(summary, default=str))
    return summary


@contextlib.contextmanager
def _sigint_noted():
    """A list that records every SIGINT while the block runs (each still raises KeyboardInterrupt).

    Compiling calls back into Python from C (JAX's monitoring events, garbage collection); a
    KeyboardInterrupt raised inside such a callback is printed and dropped, and the start-up would
    go on as if Ctrl-C had not been pressed. The caller checks the list after the block."""
    noted: list[int] = []

    def handler(signum, frame):
        noted.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield noted
    finally:
        signal.signal(signal.SIGINT, previous)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        if args.app == "record":
            return _record(args)
        if args.app == "check":
            return _check(args)
        summary = run(args)
    except BcijaxError as exc:
        print(f"bcijax robot: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # SIGINT before the loop took over its signals (compiling, connecting): nothing was commanded
        # beyond the rest command that every way out of the loop sends
        print(
            "bcijax robot: interrupted (SIGINT) before the app's loop ran; any arm opened was sent a "
            "zero command and closed",
            file=sys.stderr,
        )
        return 130
    done = summary.get("completed", summary.get("converged"))  # the task done: placed, or a goal inferred
    return 0 if summary["stop"] == "done" and done else 1


if __name__ == "__main__":
    raise SystemExit(main())
