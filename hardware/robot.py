"""``bcijax robot``: the two applications on the arms, real or simulated, and the recordings they replay.

    bcijax robot jaco2-pick-place [--params FILE] --input SOURCE [--objects SOURCE] [--sim] [options]
    bcijax robot wam-errp         [--params FILE] --input SOURCE [--start R,C] [--seed S] [--sim] [options]
    bcijax robot record jaco2-pick-place|wam-errp --out FILE [--params FILE] [--seed S]

SOURCE is ``lsl:NAME`` (an LSL stream of that name), ``openvibe:HOST:PORT`` (OpenViBE's TCP Writer) or
``replay:FILE`` (a recording, paced on the loop's clock). The classifier stream has 4 channels
(:data:`bcijax.commands.CLASSES_4` order), the decoder stream 2 (``action_index, p_error``), the
object-pose stream 3 (``x, y, z`` m, base frame); ``docs/inputs.md`` has the formats.

``--sim``: the simulated arm: the simulated Kinova SDK (``hardware/jaco2/sim_sdk.c``, MuJoCo C) or the
simulated WAM (puck emulator on a python-can virtual bus, MuJoCo C), as fast as possible unless
``--realtime``. Without ``--sim`` the real arm: the Kinova SDK library (``--sdk``) or the CAN bus
(``--can``, socketcan), always in real time, with SCHED_FIFO and locked memory where allowed.
Every cycle is logged to ``--log`` (Parquet or CSV), the events next to it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from bcijax.errors import BcijaxError, InvalidParameter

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
        # OpenViBE's LSL export stamps with scenario time, not lsl_local_clock(): stamp on arrival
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
    pp = sub.choices["jaco2-pick-place"]
    pp.add_argument("--objects", default=None, help="object-pose stream (default: the file's object_m)")
    pp.add_argument("--sdk", type=Path, default=None, help="Kinova.API.USBCommandLayerUbuntu.so path")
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


def _jaco2(args, clock):
    from bcijax.hardware.apps.jaco2_pick_place import PickPlaceApp
    from bcijax.hardware.jaco2.driver import Jaco2Driver
    from bcijax.sim import pick_place_setup

    config, params = pick_place_setup.from_document(_document(args.params, "pick-place"))
    source = open_source(args.input, "classifier", clock)
    poses = None if args.objects is None else open_source(args.objects, "pose", clock)
    app = PickPlaceApp(config, params, source, poses)
    if args.sim:
        from bcijax.hardware.jaco2.sim import SimJaco2

        sim = SimJaco2(np.asarray(params.q0_rad, np.float64))
        return Jaco2Driver(sim.sdk, clock=clock.now), app, "jaco2", sim
    from bcijax.hardware.jaco2.sdk import KINOVA_USB_LIBRARY, KinovaSdk

    return Jaco2Driver(KinovaSdk.load(args.sdk or KINOVA_USB_LIBRARY), clock=clock.now), app, "jaco2", None


def _wam(args, clock):
    import can

    from bcijax.hardware.apps.wam_errp import WamErrPApp
    from bcijax.hardware.wam import TorqueServo, WamCan

    try:
        start = tuple(int(x) for x in args.start.split(","))
    except ValueError as exc:
        raise InvalidParameter("--start", args.start, "must be row,col (0-based integers)") from exc
    app = WamErrPApp(
        _document(args.params, "wam-reach"), open_source(args.input, "decoder", clock), start, args.seed
    )
    if args.sim:
        from bcijax.hardware.wam import WamEmulator

        channel = "bcijax-sim-wam"
        emu = WamEmulator(channel, q0_rad=app.q_start).start()
        bus = can.Bus(interface="virtual", channel=channel)
        return TorqueServo(WamCan(bus, reply_timeout_s=0.05, wake_wait_s=0.0, owns_bus=True)), app, "wam", emu
    bus = can.Bus(interface="socketcan", channel=args.can)
    return TorqueServo(WamCan(bus, owns_bus=True)), app, "wam", None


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


def run(args) -> dict[str, object]:
    """Build the app and the driver of ``args``, run the loop, return the summary (also printed)."""
    from bcijax.hardware import loop, safety

    if not args.sim and args.realtime is False:
        args.realtime = True  # a real arm always runs on the wall clock
    clock = loop.MonotonicClock() if args.realtime else loop.SimulatedClock()
    build = _jaco2 if args.app == "jaco2-pick-place" else _wam
    driver, app, arm, sim = build(args, clock)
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
        **app.summary(),
    }
    print(json.dumps(summary, default=str))
    return summary


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        if args.app == "record":
            return _record(args)
        summary = run(args)
    except BcijaxError as exc:
        print(f"bcijax robot: error: {exc}", file=sys.stderr)
        return 2
    done = summary.get("completed", summary.get("converged"))  # the task done: placed, or a goal inferred
    return 0 if summary["stop"] == "done" and done else 1


if __name__ == "__main__":
    raise SystemExit(main())
