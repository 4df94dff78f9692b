"""``afc-controller``: the controller node on a real or virtual CAN bus, in real time."""

from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import replace
from pathlib import Path
from typing import cast

import can

from afc_embedded import __version__
from afc_embedded.cli.check_args import CheckRequest, add_check_arguments, check_request
from afc_embedded.cli.common import (
    EXIT_RUNTIME,
    FrameLog,
    OneLineParser,
    StopFlag,
    fail,
    positive_float,
    setup_logging,
)
from afc_embedded.cli.drive_args import add_drive_arguments, apply_drive_arguments
from afc_embedded.config import CONTROLLERS, ControllerConfig, RateConfig, load_config
from afc_embedded.drives.base import DriveAdapter
from afc_embedded.drives.factory import build_drive, drive_filters
from afc_embedded.errors import AfcError
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.bringup import Verdict
from afc_embedded.runtime.bus import add_bus_arguments, bus_kwargs, describe, open_bus
from afc_embedded.runtime.clock import Clock
from afc_embedded.runtime.controller_node import CONSUMED, ControllerNode
from afc_embedded.runtime.heap import prepare_for_realtime
from afc_embedded.runtime.lifecycle import NodeState
from afc_embedded.runtime.listen_only import ListenOnlyBus
from afc_embedded.runtime.scheduler import Executor
from afc_embedded.runtime.time_scale import add_time_scale_argument, check_time_scale, clock_for
from afc_embedded.runtime.trajectories import TrajectoryProvider

PROG = "afc-controller"
log = logging.getLogger("afc.controller")

EPILOG = """\
examples:
  afc-controller --bus vcan0                         SocketCAN vcan0, ANTIFRAGILE, ARTEMIC circuit
  afc-controller -i pcan -c PCAN_USBBUS1 -b 500000   a PEAK USB adapter at 500 kbit/s
  afc-controller --bus can0 --config chair.toml --log run.asc --duration 90
  afc-controller --bus can0 --drive odrive --node-ids 3,4   ODrive axes over CANSimple
  afc-controller --bus can0 --drive cia402 --node-ids 1,2   CANopen CiA 402 drives

The node sends brake commands until a SUPERVISOR (joystick/HMI module, or afc-supervisor)
streams DriveCommand with the run request first inactive, then active. It stops (latched)
on a stop request, a lost DriveCommand stream, stale encoder or gyro frames, a non-finite
command or a bus error, and needs the run request released and pressed again to re-arm.
Ctrl-C sends brake commands and exits 0.
"""


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog=PROG,
        description="Fixed-rate trajectory-tracking controller node for a differential-drive "
        "powered wheelchair: reads WheelEncoders/ImuYawRate, writes MotorCommand (see dbc/).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_bus_arguments(p)
    add_drive_arguments(p)
    g = p.add_argument_group("control")
    g.add_argument(
        "--controller",
        choices=CONTROLLERS,
        default=None,
        help="tracking law (default: antifragile)",
    )
    g.add_argument(
        "--trajectory",
        default=None,
        help="artemic (default), figure-eight, or waypoints (with --waypoints)",
    )
    g.add_argument("--waypoints", metavar="FILE", help="waypoints file (CSV x,y,theta or TOML)")
    g.add_argument(
        "--scale",
        type=positive_float,
        default=None,
        help="scale factor for a built-in trajectory (default 1.0)",
    )
    g.add_argument(
        "--rate",
        type=positive_float,
        metavar="HZ",
        default=None,
        help="control (inner-loop) rate in Hz (default 100)",
    )
    g.add_argument(
        "--outer-rate",
        type=positive_float,
        metavar="HZ",
        default=None,
        help="outer-loop rate in Hz; the control rate must be a multiple (default 20)",
    )
    g.add_argument(
        "--fault-compensation",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="use the diagnosis bank's wheel radii and track in odometry and eq. 18, and the "
        "gyro for the heading (default: on; --no-fault-compensation: the paper's Table 1 "
        "conditions; see docs/diagnosis.md)",
    )
    g.add_argument(
        "--config", metavar="TOML", help="TOML configuration file (every key: examples/chair.toml)"
    )
    g.add_argument("--dbc", metavar="FILE", help="DBC contract (default: the packaged one)")
    r = p.add_argument_group("run")
    r.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help="exit after S seconds (default: run until Ctrl-C)",
    )
    add_time_scale_argument(r)
    r.add_argument(
        "--log",
        metavar="FILE",
        help="log every frame sent and accepted (can.Logger "
        "format by extension: .asc, .blf, .log, .csv, .trc, ...)",
    )
    r.add_argument(
        "--dry-run",
        action="store_true",
        help="listen-only: read, compute and log as usual, send nothing (a first look at a "
        "real chair; --log then also shows the frames it would have sent)",
    )
    r.add_argument(
        "--check",
        type=positive_float,
        nargs="?",
        const=3.0,
        default=None,
        metavar="S",
        help="listen-only bring-up report after S seconds (default 3): nodes answering, "
        "stream rates against their cycle times, E2E and drive heartbeat state; exit 1 if "
        "any item fails",
    )
    add_check_arguments(r)  # --jog, --yes: the encoder direction and scale (cli/check_args.py)
    r.add_argument(
        "--sdo-setup",
        action="store_true",
        help="with --drive cia402: write the drives' PDO mapping, mode (profile velocity) and "
        "heartbeat producer/consumer by SDO before the loop starts (see docs/drives.md)",
    )
    r.add_argument(
        "--sensor-sync",
        action="store_true",
        help="phase the control tick to the wheel feedback stream (run about 0.5 ms after "
        "each encoder frame arrives) instead of a free-running grid",
    )
    r.add_argument("-v", "--verbose", action="count", default=1, help="more log output")
    r.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    return p


def config_from_args(args: argparse.Namespace) -> ControllerConfig:
    cfg = load_config(args.config) if args.config else ControllerConfig()
    changes: dict[str, object] = {}
    if args.controller:
        changes["controller"] = args.controller
    if args.waypoints:
        if not Path(args.waypoints).is_file():
            raise AfcError(f"--waypoints {args.waypoints}: no such file")
        changes["waypoints_file"] = args.waypoints
        changes["trajectory"] = args.trajectory or "waypoints"
    elif args.trajectory:
        changes["trajectory"] = args.trajectory
    if args.scale:
        changes["trajectory_scale"] = args.scale
    if args.fault_compensation is not None:
        changes["fault_compensation"] = args.fault_compensation
    if args.rate or args.outer_rate:
        rates = cfg.rates
        rates = RateConfig(
            control_period_s=1.0 / args.rate if args.rate else rates.control_period_s,
            outer_period_s=1.0 / args.outer_rate if args.outer_rate else rates.outer_period_s,
        )
        changes["rates"] = rates
    cfg = replace(cfg, **changes).validate("command line") if changes else cfg.validate()  # type: ignore[arg-type]
    # --check [S] with --jog/--yes: one CheckRequest in args.check (main passes it to _check).
    args.check = check_request(args)
    return apply_drive_arguments(cfg, args)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose, args.quiet)
    # Everything that can be wrong with the input is checked before the bus is opened.
    try:
        cfg = config_from_args(args)
        codec = WheelchairCodec.from_dbc(
            args.dbc, max_delta_counter=cfg.safety.e2e_max_delta_counter
        )
        provider = TrajectoryProvider(cfg)
        drive = build_drive(cfg, codec)
        kw = bus_kwargs(args)
        check_time_scale(args.time_scale, kw)
        if args.time_scale != 1.0 and (args.sdo_setup or args.sensor_sync):
            raise AfcError(
                "--time-scale: not with --sdo-setup or --sensor-sync (real drives, real time only)"
            )
        frame_log = FrameLog(args.log) if args.log else None
        if args.sdo_setup and cfg.drive.kind != "cia402":
            raise AfcError("--sdo-setup: only for --drive cia402")
        if args.sdo_setup and (args.dry_run or args.check is not None):
            raise AfcError("--sdo-setup writes to the drives: not with --dry-run or --check")
    except (AfcError, ValueError, OSError) as e:
        fail(PROG, str(e))
    stop = StopFlag()
    stop.install()
    try:
        bus = open_bus(kw, codec.receive_filters(CONSUMED) + drive_filters(drive))
    except AfcError as e:
        fail(PROG, str(e), EXIT_RUNTIME)
    if args.sdo_setup:
        from afc_embedded.drives.cia402_setup import configure_drives

        try:
            for line in configure_drives(bus, cfg.drive.resolved_node_ids()):
                log.info("SDO setup: %s", line)
        except AfcError as e:
            bus.shutdown()
            fail(PROG, str(e), EXIT_RUNTIME)
    listen_only = args.dry_run or args.check is not None
    if listen_only:
        bus = cast(can.BusABC, ListenOnlyBus(bus))
    clock = clock_for(args.time_scale)
    if args.time_scale != 1.0:
        log.warning(
            "time scale %g: running %g times slower than real time (a testing aid, never "
            "for a real chair)",
            args.time_scale,
            args.time_scale,
        )
    node = ControllerNode(bus, codec, cfg, clock, provider, drive=drive)
    if frame_log:
        node.frame_tap = frame_log.tap()
    if args.sensor_sync:
        from afc_embedded.runtime.phase_lock import PhaseLock, chain_taps

        lock = PhaseLock(node.scheduler.task("control"), drive.feedback_ids(), clock.now_ns)
        node.frame_tap = chain_taps(lock.tap, node.frame_tap)
    if args.check is not None:
        return _check(node, bus, codec, drive, clock, args.check, stop, frame_log)
    log.info(
        "%s on %s: %s drive, %s, %s, %.0f Hz control / %.0f Hz outer, time scale %g",
        PROG,
        describe(kw),
        drive.kind,
        cfg.controller,
        cfg.trajectory,
        1 / cfg.rates.control_period_s,
        1 / cfg.rates.outer_period_s,
        args.time_scale,
    )
    if listen_only:
        log.warning("dry run: listen-only, nothing is sent on %s", describe(kw))
    until = clock.now_ns() + int(args.duration * 1e9) if args.duration else None
    gc_pauses = prepare_for_realtime()
    try:
        Executor(clock, [node.scheduler]).run(until_ns=until, should_stop=stop)
    finally:
        gc_pauses.stop()
        node.shutdown()
        if frame_log:
            frame_log.close()
        bus.shutdown()
    st = node.scheduler.task("control").stats
    print(
        f"{PROG}: {node.counters.ticks} ticks, mean period {st.period_mean_s * 1e3:.3f} ms, "
        f"overruns {node.scheduler.overruns()}, frames sent {node.counters.frames_sent}, "
        f"received {node.counters.frames_received}, E2E errors {codec.e2e_error_count()}, "
        f"final state {node.lifecycle.state.name} ({node.lifecycle.reason.name}), "
        f"time scale {args.time_scale:g}, longest period {(st.period_max_ns or 0) / 1e6:.1f} ms, "
        f"{gc_pauses.line()}",
        file=sys.stderr,
    )
    return 0 if node.lifecycle.state is not NodeState.FAULT else EXIT_RUNTIME


def _check(
    node: ControllerNode,
    bus: can.BusABC,
    codec: WheelchairCodec,
    drive: DriveAdapter,
    clock: Clock,
    request: CheckRequest | float,
    stop: StopFlag,
    frame_log: FrameLog | None,
) -> int:
    from afc_embedded.runtime.bringup import FrameCounter, report

    req = request if isinstance(request, CheckRequest) else CheckRequest(float(request))
    duration_s = req.seconds
    counter = FrameCounter()
    logger_tap = node.frame_tap

    def tap(msg: can.Message) -> None:
        counter(msg)
        if logger_tap is not None:
            logger_tap(msg)

    node.frame_tap = tap
    print(f"{PROG} --check: listening {duration_s:.1f} s, sending nothing", file=sys.stderr)
    t0 = clock.now_ns()
    try:
        Executor(clock, [node.scheduler]).run(until_ns=t0 + int(duration_s * 1e9), should_stop=stop)
        elapsed = (clock.now_ns() - t0) / 1e9
        verdicts = report(codec, drive, counter, max(elapsed, 1e-3), clock.now_ns())
        for v in verdicts:
            print(v.line())
        if req.jog and not stop():
            listen_ok = all(v.ok for v in verdicts)
            verdicts += _jog(node, bus, codec, drive, clock, req, stop, listen_ok)
    finally:
        if frame_log:
            frame_log.close()
        bus.shutdown()
    bad = sum(not v.ok for v in verdicts)
    print(f"{PROG} --check: {'all items OK' if not bad else f'{bad} item(s) FAIL'}")
    return 0 if not bad else EXIT_RUNTIME


def _jog(
    node: ControllerNode,
    bus: can.BusABC,
    codec: WheelchairCodec,
    drive: DriveAdapter,
    clock: Clock,
    req: CheckRequest,
    stop: StopFlag,
    listen_ok: bool,
) -> list[Verdict]:
    """The confirmed jog after a clean listen-only report (runtime/jog.py)."""
    from afc_embedded.cli.check_args import confirm_jog
    from afc_embedded.runtime.jog import JogCheck, jog_volts_per_radps

    item = "encoder direction and scale (jog)"
    if not listen_ok:
        print(f"{PROG} --check: not jogging: fix the FAIL items above first", file=sys.stderr)
        return [Verdict(item, False, "not jogged: the listen-only report has FAIL items")]
    if not req.confirmed and not confirm_jog():
        print(f"{PROG} --check: not jogging (not confirmed)", file=sys.stderr)
        return [Verdict(item, False, "not jogged: not confirmed")]
    inner = cast(can.BusABC, getattr(bus, "inner", bus))  # the jog sends: past ListenOnlyBus
    jog = JogCheck(inner, codec, drive, node.cfg, clock, jog_volts_per_radps(node.cfg), stop)
    print(f"{PROG} --check: jogging each wheel in turn (Ctrl-C stops)", file=sys.stderr)
    try:
        Executor(clock, [jog.scheduler]).run(
            until_ns=clock.now_ns() + int(30e9), should_stop=lambda: jog.done
        )
    finally:
        jog.shutdown()
    out = jog.verdicts()
    for v in out:
        print(v.line())
    return out


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
