"""``afc-sim-plant``: the simulated plant-and-fault node on a real or virtual CAN bus."""

from __future__ import annotations

import argparse
import logging
import sys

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
from afc_embedded.cli.drive_args import add_drive_arguments
from afc_embedded.control.types import Pose
from afc_embedded.errors import AfcError
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.bus import add_bus_arguments, bus_kwargs, describe, open_bus
from afc_embedded.runtime.heap import prepare_for_realtime
from afc_embedded.runtime.scheduler import Executor
from afc_embedded.runtime.time_scale import add_time_scale_argument, check_time_scale, clock_for
from sim_plant import model
from sim_plant.drives import build_plant
from sim_plant.node import CONSUMED
from sim_plant.scenario import builtin_names, load_scenario

PROG = "afc-sim-plant"
log = logging.getLogger("afc.plant")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog=PROG,
        description="Simulated wheelchair (two DC motors with inductance, chair mass and yaw "
        "inertia, quantised encoders, a noisy gyro) and its fault injector, as a CAN node: "
        "receives MotorCommand/FaultInject, publishes WheelEncoders, ImuYawRate, PlantStatus "
        "and SimTruth at their DBC cycle times.",
        epilog="examples:\n  afc-sim-plant --bus vcan0\n"
        "  afc-sim-plant --bus vcan0 --scenario flat-left --seed 2\n"
        "  afc-sim-plant -i udp_multicast -c 239.74.163.2 --scenario cascade\n"
        "  afc-sim-plant --bus vcan0 --drive odrive --node-ids 3,4   two ODrive axes\n"
        "  afc-sim-plant --bus vcan0 --drive cia402 --node-ids 1,2   two CiA 402 drives\n\n"
        f"built-in scenarios: {', '.join(builtin_names())}\n"
        "Fault onsets count from the first drive command (the start of motion).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_bus_arguments(p)
    add_drive_arguments(p)
    p.add_argument(
        "--scenario",
        default="fault-free",
        help="built-in scenario name or TOML file (default fault-free)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed for sensor noise and bus faults (default: the scenario's, or 0)",
    )
    p.add_argument(
        "--command-timeout",
        type=positive_float,
        default=0.05,
        metavar="S",
        help="brake when no valid MotorCommand for S seconds (default 0.05); with --drive "
        "odrive the axis watchdog timeout, with --drive cia402 the heartbeat consumer time",
    )
    p.add_argument(
        "--substep",
        type=positive_float,
        default=None,
        metavar="S",
        help="RK4 integration sub-step in seconds (default 0.001; at most L/(2R) = 0.002 s, "
        "so the motors' electrical time constant stays resolved)",
    )
    p.add_argument(
        "--start",
        default="artemic",
        metavar="X,Y,PHI|NAME",
        help="initial pose: 'x,y,phi' in m and rad, or a trajectory name whose start "
        "pose to take (default artemic)",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help="exit after S seconds (default: until Ctrl-C)",
    )
    add_time_scale_argument(p)
    p.add_argument("--log", metavar="FILE", help="log every frame the node receives (can.Logger)")
    p.add_argument("--dbc", metavar="FILE", help="DBC contract (default: the packaged one)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    return p


def parse_start(text: str) -> Pose:
    parts = text.split(",")
    if len(parts) == 3:
        try:
            x, y, phi = (float(v) for v in parts)
        except ValueError:
            raise AfcError(f"--start {text}: expected x,y,phi numbers") from None
        return Pose(x, y, phi)
    from afc_embedded.planning import BUILTIN_NAMES, builtin

    if text not in BUILTIN_NAMES:
        raise AfcError(f"--start {text}: expected x,y,phi or one of {', '.join(BUILTIN_NAMES)}")
    return builtin(text).start_pose


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(1, args.quiet)
    try:
        codec = WheelchairCodec.from_dbc(args.dbc)
        scenario = load_scenario(args.scenario)
        params = model.ChairParams(substep_s=args.substep) if args.substep else model.ChairParams()
        params = scenario.chair_params(params)  # the scenario's true geometry ([chair])
        faults = scenario.fault_set(params)
        start = parse_start(args.start)
        kw = bus_kwargs(args)
        if args.node_ids is not None and (args.drive or "afc") == "afc":
            raise AfcError("--node-ids: the afc drive has no node ids; use --drive odrive|cia402")
        check_time_scale(args.time_scale, kw)
        frame_log = FrameLog(args.log) if args.log else None
    except (AfcError, ValueError, OSError) as e:
        fail(PROG, str(e))
    seed = args.seed if args.seed is not None else (scenario.seed or 0)
    stop = StopFlag()
    stop.install()
    try:
        # A simulated third-party drive reads its own protocol's ids: no kernel filter then.
        afc = (args.drive or "afc") == "afc"
        bus = open_bus(kw, codec.receive_filters(CONSUMED) if afc else None)
    except AfcError as e:
        fail(PROG, str(e), EXIT_RUNTIME)
    clock = clock_for(args.time_scale)
    node = build_plant(
        args.drive or "afc",
        bus,
        codec,
        params,
        faults,
        seed=seed,
        initial_pose=start,
        command_timeout_s=args.command_timeout,
        node_ids=args.node_ids,
    )
    if frame_log:
        node.frame_tap = frame_log.tap()
    log.info(
        "%s on %s: %s drive, scenario %s, seed %d, time scale %g",
        PROG,
        describe(kw),
        args.drive or "afc",
        args.scenario,
        seed,
        args.time_scale,
    )
    until = clock.now_ns() + int(args.duration * 1e9) if args.duration else None
    gc_pauses = prepare_for_realtime()
    try:
        Executor(clock, [node.scheduler]).run(until_ns=until, should_stop=stop)
    finally:
        gc_pauses.stop()
        if frame_log:
            frame_log.close()
        bus.shutdown()
    c = node.counters
    print(
        f"{PROG}: {c.ticks} ticks, frames sent {c.frames_sent}, received {c.frames_received}, "
        f"command timeouts {c.command_timeouts}, E2E errors {codec.e2e_error_count()}, "
        f"{gc_pauses.line()}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
