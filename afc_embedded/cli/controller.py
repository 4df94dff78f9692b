"""``afc-controller``: the controller node on a real or virtual CAN bus, in real time."""

from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import replace
from pathlib import Path

from afc_embedded import __version__
from afc_embedded.cli.common import (
    EXIT_RUNTIME,
    FrameLog,
    OneLineParser,
    StopFlag,
    fail,
    positive_float,
    setup_logging,
)
from afc_embedded.config import CONTROLLERS, ControllerConfig, RateConfig, load_config
from afc_embedded.errors import AfcError
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.bus import add_bus_arguments, bus_kwargs, describe, open_bus
from afc_embedded.runtime.clock import MonotonicClock
from afc_embedded.runtime.controller_node import CONSUMED, ControllerNode
from afc_embedded.runtime.lifecycle import NodeState
from afc_embedded.runtime.scheduler import Executor
from afc_embedded.runtime.trajectories import TrajectoryProvider

PROG = "afc-controller"
log = logging.getLogger("afc.controller")

EPILOG = """\
examples:
  afc-controller --bus vcan0                         SocketCAN vcan0, ANTIFRAGILE, ARTEMIC circuit
  afc-controller -i pcan -c PCAN_USBBUS1 -b 500000   a PEAK USB adapter at 500 kbit/s
  afc-controller --bus can0 --config chair.toml --log run.asc --duration 90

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
    r.add_argument(
        "--log",
        metavar="FILE",
        help="log every frame sent and accepted (can.Logger "
        "format by extension: .asc, .blf, .log, .csv, .trc, ...)",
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
    return replace(cfg, **changes).validate("command line") if changes else cfg.validate()  # type: ignore[arg-type]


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
        kw = bus_kwargs(args)
        frame_log = FrameLog(args.log) if args.log else None
    except (AfcError, ValueError, OSError) as e:
        fail(PROG, str(e))
    stop = StopFlag()
    stop.install()
    try:
        bus = open_bus(kw, codec.receive_filters(CONSUMED))
    except AfcError as e:
        fail(PROG, str(e), EXIT_RUNTIME)
    clock = MonotonicClock()
    node = ControllerNode(bus, codec, cfg, clock, provider)
    if frame_log:
        node.frame_tap = frame_log.tap()
    log.info(
        "%s on %s: %s, %s, %.0f Hz control / %.0f Hz outer",
        PROG,
        describe(kw),
        cfg.controller,
        cfg.trajectory,
        1 / cfg.rates.control_period_s,
        1 / cfg.rates.outer_period_s,
    )
    until = clock.now_ns() + int(args.duration * 1e9) if args.duration else None
    try:
        Executor(clock, [node.scheduler]).run(until_ns=until, should_stop=stop)
    finally:
        node.shutdown()
        if frame_log:
            frame_log.close()
        bus.shutdown()
    st = node.scheduler.task("control").stats
    print(
        f"{PROG}: {node.counters.ticks} ticks, mean period {st.period_mean_s * 1e3:.3f} ms, "
        f"overruns {node.scheduler.overruns()}, frames sent {node.counters.frames_sent}, "
        f"received {node.counters.frames_received}, E2E errors {codec.e2e_error_count()}, "
        f"final state {node.lifecycle.state.name} ({node.lifecycle.reason.name})",
        file=sys.stderr,
    )
    return 0 if node.lifecycle.state is not NodeState.FAULT else EXIT_RUNTIME


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
