"""``afc-supervisor``: a scripted joystick/HMI module (SUPERVISOR node) for bring-up and tests.

It streams DriveCommand: run request inactive, then active after ``--arm-after`` seconds
(the edge the controller needs to arm), optionally released again after ``--release-after``.
"""

from __future__ import annotations

import argparse
import sys

from afc_embedded import __version__
from afc_embedded.cli.common import (
    EXIT_RUNTIME,
    OneLineParser,
    StopFlag,
    fail,
    nonneg_float,
    positive_float,
    setup_logging,
)
from afc_embedded.control.registry import CONTROLLERS
from afc_embedded.errors import AfcError
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.bus import add_bus_arguments, bus_kwargs, open_bus
from afc_embedded.runtime.heap import prepare_for_realtime
from afc_embedded.runtime.scheduler import Executor
from afc_embedded.runtime.supervisor_node import (
    TRAJECTORY_SELECT,
    SupervisorNode,
    SupervisorScript,
)
from afc_embedded.runtime.switching import parse_switch
from afc_embedded.runtime.time_scale import add_time_scale_argument, check_time_scale, clock_for

PROG = "afc-supervisor"


def switch_spec(text: str) -> tuple[float, int]:
    try:
        return parse_switch(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog=PROG,
        description="Scripted SUPERVISOR: streams DriveCommand (run/stop request, trajectory "
        "select) every 20 ms, as a joystick/HMI module would.",
        epilog="example: afc-supervisor --bus vcan0 --arm-after 1 --duration 75",
    )
    add_bus_arguments(p)
    p.add_argument(
        "--arm-after",
        type=nonneg_float,
        default=1.0,
        metavar="S",
        help="raise the run request after S seconds (default 1.0)",
    )
    p.add_argument(
        "--release-after",
        type=positive_float,
        metavar="S",
        help="release the run request after S seconds (default: keep it)",
    )
    p.add_argument(
        "--stop-after",
        type=positive_float,
        metavar="S",
        help="assert the stop request after S seconds",
    )
    p.add_argument(
        "--trajectory",
        choices=sorted(TRAJECTORY_SELECT),
        default="keep",
        help="trajectory to select (default: keep the controller's own)",
    )
    p.add_argument(
        "--switch-at",
        action="append",
        default=[],
        type=switch_spec,
        metavar="S:LAW",
        help="after S seconds, ask the controller to switch to LAW live (bumpless), one of "
        + ", ".join(CONTROLLERS)
        + "; repeatable, e.g. --switch-at 30:adaptive --switch-at 45:antifragile",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help="exit after S seconds (default: until Ctrl-C)",
    )
    p.add_argument(
        "--periodic",
        choices=("task", "kernel"),
        default="task",
        help="how DriveCommand is timed: 'task' (default) = this process's fixed-rate "
        "scheduler; 'kernel' = the SocketCAN broadcast manager sends the 16-frame E2E "
        "counter cycle. With 'kernel' a hung (not dead) process keeps a valid stream "
        "alive, so it is for bring-up and tests, never for a real HMI module",
    )
    add_time_scale_argument(p)
    p.add_argument("--dbc", metavar="FILE", help="DBC contract (default: the packaged one)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(1, args.quiet)
    try:
        codec = WheelchairCodec.from_dbc(args.dbc)
        kw = bus_kwargs(args)
        check_time_scale(args.time_scale, kw)
    except (AfcError, ValueError, OSError) as e:
        fail(PROG, str(e))
    script = SupervisorScript(
        args.arm_after,
        args.release_after,
        args.stop_after,
        TRAJECTORY_SELECT[args.trajectory],
        tuple(sorted(args.switch_at)),
    )
    stop = StopFlag()
    stop.install()
    try:
        bus = open_bus(kw, [])
    except AfcError as e:
        fail(PROG, str(e), EXIT_RUNTIME)
    clock = clock_for(args.time_scale)
    kernel = args.periodic == "kernel"
    node = SupervisorNode(bus, codec, script, kernel_periodic=kernel, time_scale=args.time_scale)
    until = clock.now_ns() + int(args.duration * 1e9) if args.duration else None
    gc_pauses = prepare_for_realtime()
    try:
        Executor(clock, [node.scheduler]).run(until_ns=until, should_stop=stop)
    finally:
        gc_pauses.stop()
        node.shutdown()
        bus.shutdown()
    if kernel:
        print(
            f"{PROG}: DriveCommand was timed by the kernel (broadcast manager), {gc_pauses.line()}",
            file=sys.stderr,
        )
    else:
        print(
            f"{PROG}: sent {node.frames_sent} DriveCommand frames, {gc_pauses.line()}",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
