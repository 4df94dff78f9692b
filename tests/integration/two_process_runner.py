"""Closed loop across OS processes on python-can's ``udp_multicast`` bus, in real time.

Run INSIDE a loopback-only network namespace (see ``tests/integration/netns.py``); it refuses
to run if any interface other than ``lo`` exists, so no test frame can leave the machine::

    python -m tests.integration.two_process_runner [--interrupt-after-armed S]

It starts ``afc-sim-plant``, ``afc-controller`` and (once the controller reports DISARMED on
the bus) ``afc-supervisor`` as separate processes with ``-i udp_multicast -c GROUP``. This
process is the TESTER: it scores the run from the bus alone with ``TruthScorer`` (SimTruth
against the controller's ReferenceState) on its own udp_multicast bus, polled on a
``MonotonicClock``, until ControllerStatus shows DISARMED/TRAJECTORY_DONE (or a timeout, or
``--interrupt-after-armed`` seconds of RUNNING). Then it sends SIGINT to the controller,
waits for it, then to the plant and the supervisor, and prints one JSON line on stdout.
With ``--rt-priority N`` each node is moved to SCHED_FIFO (where permitted) once its first
frame is on the bus, never while it is still importing.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import itertools
import json
import math
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, cast

import can

from afc_embedded.protocol.codec import FrameClass, WheelchairCodec
from afc_embedded.protocol.e2e import MAX_DELTA_LIMIT
from afc_embedded.runtime.clock import MonotonicClock
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from afc_embedded.runtime.scheduler import Executor
from afc_embedded.runtime.scorer import TruthScorer
from tests.cli_helpers import script_argv

DEFAULT_GROUP = "239.74.163.2"  # python-can's UdpMulticastBus.DEFAULT_GROUP_IPv4
PR_SET_PDEATHSIG = 1
NETNS_CONFIG = Path(__file__).with_name("netns-controller.toml")
PROBE_ID = 0x7FE  # not in the DBC; only sent before any node is started


# --------------------------------------------------------------------------- bus capture
@dataclass
class Capture:
    """What the TESTER saw, besides what TruthScorer keeps: arrival times and raw frames."""

    ids: dict[int, str]
    stamps: dict[str, list[float]] = field(default_factory=dict)
    frames: dict[str, list[can.Message]] = field(default_factory=dict)
    # Monotonic time of the SIGINT to the controller; frames after it are tallied apart.
    sigint_mono: float | None = None
    after_sigint: dict[str, int] = field(default_factory=dict)

    def add(self, msg: can.Message) -> None:
        name = self.ids.get(msg.arbitration_id)
        if name is None:
            return
        # python-can stamps udp_multicast frames with the kernel receive time (SO_TIMESTAMPNS).
        self.frames.setdefault(name, []).append(msg)
        if self.sigint_mono is None:
            self.stamps.setdefault(name, []).append(msg.timestamp)
        else:
            self.after_sigint[name] = self.after_sigint.get(name, 0) + 1


class RecordingBus:
    """The scorer's bus, with every received frame also handed to a Capture."""

    def __init__(self, bus: can.BusABC, capture: Capture) -> None:
        self._bus = bus
        self._capture = capture

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg: can.Message | None = self._bus.recv(timeout=timeout)
        if msg is not None:
            self._capture.add(msg)
        return msg

    def shutdown(self) -> None:
        self._bus.shutdown()


def big_gaps(stamps: list[float], nominal_s: float, t0: float) -> list[list[float]]:
    """Gaps over twice the nominal period: [end of the gap in s after t0, gap in ms]."""
    return [
        [round(b - t0, 3), round((b - a) * 1e3, 2)]
        for a, b in itertools.pairwise(stamps)
        if b - a > 2.0 * nominal_s
    ]


def period_stats(stamps: list[float], nominal_s: float) -> dict[str, Any]:
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    if len(gaps) < 2:
        return {"frames": len(stamps)}
    s = sorted(gaps)
    return {
        "frames": len(stamps),
        "mean_ms": statistics.fmean(gaps) * 1e3,
        "std_ms": statistics.pstdev(gaps) * 1e3,
        "min_ms": s[0] * 1e3,
        "p99_ms": s[min(len(s) - 1, int(0.99 * len(s)))] * 1e3,
        "worst_gap_ms": s[-1] * 1e3,
        "gaps_over_1_5x": sum(1 for g in gaps if g > 1.5 * nominal_s),
        "gaps_over_2x": sum(1 for g in gaps if g > 2.0 * nominal_s),
    }


# --------------------------------------------------------------------------- processes
def _die_with_parent() -> None:
    """In the child: SIGTERM (a clean stop through StopFlag) if the runner dies."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def sched_name(pid: int) -> str:
    try:
        policy = os.sched_getscheduler(pid)
        prio = os.sched_getparam(pid).sched_priority
    except OSError as e:
        return f"unknown ({e})"
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    return f"{names.get(policy, str(policy))}:{prio}"


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a live process, from /proc (None once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@dataclass
class Node:
    name: str
    argv: list[str]
    proc: subprocess.Popen[bytes]
    stderr: IO[bytes]
    started_mono: float
    # SCHED_FIFO priority to move to once the node is up (0: never), and the frame that
    # shows it is up. A node is never started real-time: its imports (CPU-bound for a
    # second or more) would starve every node below it, here or in a parallel run.
    rt_priority: int
    ready_frame: str
    scheduling: str = "SCHED_OTHER:0"
    promote_error: str = ""
    exit_code: int | None = None
    killed: bool = False
    cpu_s: float | None = None

    def alive(self) -> bool:
        return self.proc.poll() is None

    def interrupt(self) -> None:
        if self.alive():
            self.proc.send_signal(signal.SIGINT)

    def wait(self, timeout_s: float) -> int:
        try:
            self.exit_code = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.killed = True
            self.proc.kill()
            self.exit_code = self.proc.wait()
        return self.exit_code

    def stderr_text(self) -> str:
        self.stderr.seek(0)
        return self.stderr.read().decode(errors="replace")

    def close(self) -> None:
        self.stderr.close()

    def promote(self) -> None:
        """Move to SCHED_FIFO (once); where not permitted, record why and stay ordinary."""
        if self.rt_priority <= 0 or self.promote_error or self.scheduling.startswith("SCHED_F"):
            return
        try:
            os.sched_setscheduler(self.proc.pid, os.SCHED_FIFO, os.sched_param(self.rt_priority))
        except OSError as e:
            self.promote_error = str(e)
        self.scheduling = sched_name(self.proc.pid)


def start(name: str, args: list[str], ready_frame: str, rt_priority: int = 0) -> Node:
    argv = [*script_argv(name), *args]
    # Closed with the Node (read back at the end); a file, not a pipe: a chatty node can
    # never block on a full pipe while the runner is busy polling the bus.
    err = tempfile.TemporaryFile()  # noqa: SIM115
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    # preexec_fn is safe here: the runner starts no threads.
    proc = subprocess.Popen(
        argv,
        stdin=subprocess.DEVNULL,
        stdout=err,
        stderr=err,
        env=env,
        preexec_fn=_die_with_parent,  # noqa: PLW1509
    )
    return Node(name, argv, proc, err, time.monotonic(), rt_priority, ready_frame)


def summary_line(node: Node) -> str:
    lines = [ln for ln in node.stderr_text().splitlines() if ln.startswith(f"{node.name}:")]
    return lines[-1] if lines else ""


# --------------------------------------------------------------------------- checks
def only_loopback() -> list[str]:
    names = [n for _, n in socket.if_nameindex()]
    return names if names == ["lo"] else []


def probe_own_frames(bus_kw: dict[str, Any]) -> dict[str, Any]:
    """Does a udp_multicast bus get its own frames back? Does a second bus get them?"""
    a = can.Bus(**bus_kw)
    b = can.Bus(**bus_kw)
    try:
        a.send(can.Message(arbitration_id=PROBE_ID, data=b"\xa5" * 8, is_extended_id=False))
        own = a.recv(timeout=0.5)
        other = b.recv(timeout=0.5)
        try:
            can.Bus(**bus_kw, receive_own_messages=True).shutdown()
            rom = "accepted"
        except Exception as e:  # python-can 4.x: CanInterfaceNotImplementedError
            rom = f"{type(e).__name__}: {e}"
        return {
            "sender_receives_own_frame": own is not None and own.arbitration_id == PROBE_ID,
            "own_frame_is_rx": bool(own.is_rx) if own is not None else None,
            "second_bus_receives_it": other is not None and other.arbitration_id == PROBE_ID,
            "receive_own_messages_true": rom,
        }
    finally:
        a.shutdown()
        b.shutdown()


def motor_modes(codec: WheelchairCodec, frames: list[can.Message]) -> list[int]:
    modes: list[int] = []
    for m in frames:
        d = codec.decode(m)
        modes.append(int(d.signals["Mode"]) if d.accepted else -1)
    return modes


def controller_status(codec: WheelchairCodec, frames: list[can.Message]) -> dict[str, Any]:
    e2e = over = 0
    cyc = 0.0
    n = 0
    for m in frames:
        d = codec.decode(m)
        if not d.accepted:
            continue
        n += 1
        e2e = max(e2e, int(d.signals["E2EErrors"]))
        over = max(over, int(d.signals["Overruns"]))
        cyc = max(cyc, float(d.signals["LastCycleTime"]))
    return {"frames": n, "max_e2e_errors": e2e, "max_overruns": over, "max_last_cycle_time_ms": cyc}


# --------------------------------------------------------------------------- the run
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--channel", default=DEFAULT_GROUP, help="IPv4 multicast group (239.x)")
    p.add_argument(
        "--timeout",
        type=float,
        default=120.0,
        help="give up this many seconds after the supervisor starts",
    )
    p.add_argument(
        "--startup-timeout",
        type=float,
        default=30.0,
        help="seconds to wait for ControllerStatus DISARMED before arming",
    )
    p.add_argument(
        "--arm-after",
        type=float,
        default=1.0,
        help="the supervisor raises the run request after S seconds",
    )
    p.add_argument(
        "--interrupt-after-armed",
        type=float,
        default=None,
        metavar="S",
        help="SIGINT the controller S seconds after it reports RUNNING",
    )
    p.add_argument("--controller", default=None, help="passed to afc-controller --controller")
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        metavar="N",
        help="move each node to SCHED_FIFO, where permitted, once its first frame is on the "
        "bus: the controller at N, the plant (the hardware) at N+10, the supervisor at N-10 "
        "(default 0: ordinary scheduling)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.channel.startswith("239."):
        print("two_process_runner: use an administratively scoped 239.x group", file=sys.stderr)
        return 2
    if not 0 <= args.rt_priority <= 89:
        print("two_process_runner: --rt-priority must be in 0..89", file=sys.stderr)
        return 2
    ifaces = only_loopback()
    if not ifaces:
        print(
            f"two_process_runner: refusing to run: interfaces {socket.if_nameindex()} "
            "(run inside a loopback-only netns, see tests/integration/netns.py)",
            file=sys.stderr,
        )
        return 2

    t_begin = time.monotonic()
    t_begin_wall = time.time()
    load_start = os.getloadavg()
    bus_kw: dict[str, Any] = {"interface": "udp_multicast", "channel": args.channel}
    node_bus = ["-i", "udp_multicast", "-c", args.channel]
    probe = probe_own_frames(bus_kw)

    # The plant's sensor counters follow its 10 ms grid, so a plant stalled for 30 ms skips
    # counter values exactly like lost frames. The TESTER tolerates the widest window Profile
    # 2 allows, so those count as OK_SOME_LOST (reported below) and only corrupt, repeated
    # or reordered frames are errors.
    codec = WheelchairCodec.from_dbc(max_delta_counter=MAX_DELTA_LIMIT)
    names = ("WheelEncoders", "MotorCommand", "ControllerStatus", "DriveCommand")
    capture = Capture({codec.frame_id(n): n for n in names})
    raw_bus = can.Bus(**bus_kw)  # opened before any node: the scorer misses nothing
    # TruthScorer only calls recv(timeout=0.0): the wrapper stands in for the BusABC.
    scorer = TruthScorer(cast(can.BusABC, RecordingBus(raw_bus, capture)), codec)
    clock = MonotonicClock()
    executor = Executor(clock, [scorer.scheduler])
    nodes: dict[str, Node] = {}
    result: dict[str, Any] = {"interfaces": ifaces, "channel": args.channel, "udp_multicast": probe}
    marks: dict[str, float] = {}
    wall: dict[str, float] = {}  # time.time() of the same marks, the frames' time base

    def states() -> list[tuple[float, int, int]]:
        return scorer.controller_states

    def seen(state: NodeState, reason: StopReason | None = None) -> bool:
        return any(s == state and (reason is None or r == reason) for _, s, r in states())

    def run_until(pred: Callable[[], bool], timeout_s: float, on_death: bool = True) -> bool:
        """Poll the scorer on its 10 ms grid until pred(), a node dies (if on_death) or
        the timeout."""
        until = clock.now_ns() + int(timeout_s * 1e9)
        hit = [False]

        def stop() -> bool:
            for n in nodes.values():
                if n.rt_priority and n.ready_frame in capture.frames:
                    n.promote()
            if pred():
                hit[0] = True
                return True
            return on_death and any(not n.alive() for n in nodes.values() if n.exit_code is None)

        executor.run(until_ns=until, should_stop=stop)
        return hit[0]

    try:
        # Distinct priorities: a node that is still importing (CPU-bound for ~1 s) can never
        # starve the plant, whose frames are the controller's deadline.
        rt = args.rt_priority
        rt_plant, rt_sup = (rt + 10, max(1, rt - 10)) if rt > 0 else (0, 0)
        nodes["afc-sim-plant"] = start(
            "afc-sim-plant",
            [*node_bus, "--scenario", "fault-free", "--command-timeout", "0.3"],
            "WheelEncoders",
            rt_plant,
        )
        ctl_args = [*node_bus, "--trajectory", "artemic", "--config", str(NETNS_CONFIG)]
        if args.controller:
            ctl_args += ["--controller", args.controller]
        nodes["afc-controller"] = start("afc-controller", ctl_args, "ControllerStatus", rt)
        # The supervisor starts only once the controller is up (DISARMED on the bus), so its
        # "run request inactive, then active" edge is never lost to the controller's start-up.
        up = run_until(lambda: seen(NodeState.DISARMED), args.startup_timeout)
        marks["controller_disarmed_s"] = time.monotonic() - t_begin
        if up:
            nodes["afc-supervisor"] = start(
                "afc-supervisor",
                [*node_bus, "--arm-after", str(args.arm_after)],
                "DriveCommand",
                rt_sup,
            )
            run_until(lambda: seen(NodeState.RUNNING), args.startup_timeout)
            marks["controller_running_s"] = time.monotonic() - t_begin
            wall["running"] = time.time()
            if seen(NodeState.RUNNING):
                if args.interrupt_after_armed is not None:
                    run_until(lambda: False, args.interrupt_after_armed)
                else:
                    # Done, or a latched stop that no amount of waiting will clear.
                    run_until(
                        lambda: (
                            seen(NodeState.DISARMED, StopReason.TRAJECTORY_DONE)
                            or seen(NodeState.SAFE_STOP)
                            or seen(NodeState.FAULT)
                        ),
                        args.timeout,
                    )
                marks["done_s"] = time.monotonic() - t_begin
                wall["done"] = time.time()
        # SIGINT: the controller first (it must brake while the scorer and the plant listen),
        # then the supervisor and the plant. Keep polling so the brake frames are captured.
        for n in nodes.values():
            n.cpu_s = cpu_seconds(n.proc.pid)
        load_end = os.getloadavg()
        capture.sigint_mono = time.monotonic()
        ctl = nodes["afc-controller"]
        ctl.interrupt()
        run_until(lambda: not ctl.alive(), 10.0, on_death=False)
        ctl.wait(5.0)
        for name in ("afc-supervisor", "afc-sim-plant"):
            if name in nodes:
                nodes[name].interrupt()
        run_until(lambda: all(not n.alive() for n in nodes.values()), 10.0, on_death=False)
        for n in nodes.values():
            n.wait(5.0)
        run_until(lambda: False, 0.3, on_death=False)  # drain what is still in flight
    finally:
        for n in nodes.values():
            if n.alive():
                n.proc.kill()
                n.killed = True
                n.exit_code = n.proc.wait()
        raw_bus.shutdown()

    rmse = scorer.log.rmse()
    verify = WheelchairCodec.from_dbc()  # a fresh receiver state for the post-hoc decode
    motor = capture.frames.get("MotorCommand", [])
    modes = motor_modes(verify, motor)
    st_list = states()
    result.update(
        {
            "ok_to_score": math.isfinite(rmse["rmse_position_m"]),
            **rmse,
            "samples_scored": len(scorer.log.errors),
            "scorer_frames_received": scorer.frames_received,
            "scorer_e2e_errors": codec.e2e_error_count(),
            "scorer_frames_after_a_gap": {
                name: n
                for (name, cls), n in codec.counters.items()
                if cls is FrameClass.OK_SOME_LOST
            },
            "scorer_overruns": scorer.scheduler.overruns(),
            "armed": seen(NodeState.RUNNING),
            "trajectory_done": seen(NodeState.DISARMED, StopReason.TRAJECTORY_DONE),
            "final_controller_state": (
                [NodeState(st_list[-1][1]).name, StopReason(st_list[-1][2]).name]
                if st_list
                else None
            ),
            "states_seen": sorted({NodeState(s).name for _, s, _ in st_list}),
            "reasons_seen": sorted({StopReason(r).name for _, _, r in st_list}),
            "controller_status": controller_status(
                verify, capture.frames.get("ControllerStatus", [])
            ),
            # Whole run (each sender's first frame to the SIGINT), and the tracking window alone
            # (RUNNING seen to DISARMED seen), which excludes the other nodes' start-up load.
            "periods": {
                name: period_stats(capture.stamps.get(name, []), codec.cycle_time_s(name))
                for name in ("WheelEncoders", "MotorCommand")
            },
            "periods_tracking": {
                name: period_stats(
                    [
                        t
                        for t in capture.stamps.get(name, [])
                        if wall.get("running", math.inf) <= t <= wall.get("done", 0.0)
                    ],
                    codec.cycle_time_s(name),
                )
                for name in ("WheelEncoders", "MotorCommand")
            },
            "sigint": {
                "motor_commands_after_sigint": capture.after_sigint.get("MotorCommand", 0),
                "modes_after_sigint": modes[
                    len(modes) - capture.after_sigint.get("MotorCommand", 0) :
                ],
                "last_motor_modes": modes[-5:],
                "modes_before_sigint_tail": modes[
                    : len(modes) - capture.after_sigint.get("MotorCommand", 0)
                ][-3:],
            },
            "exit_codes": {n.name: n.exit_code for n in nodes.values()},
            "killed": [n.name for n in nodes.values() if n.killed],
            "summaries": {n.name: summary_line(n) for n in nodes.values()},
            "stderr_tail": {n.name: n.stderr_text().splitlines()[-12:] for n in nodes.values()},
            "marks_s": marks,
            "big_gaps": {
                name: big_gaps(
                    capture.stamps.get(name, []),
                    codec.cycle_time_s(name),
                    wall.get("running", t_begin_wall),
                )
                for name in ("WheelEncoders", "MotorCommand")
            },
            "scheduling": {
                n.name: n.scheduling + (f" ({n.promote_error})" if n.promote_error else "")
                for n in nodes.values()
            },
            "cpu_s": {n.name: n.cpu_s for n in nodes.values()},
            "runner_cpu_s": time.process_time(),
            "loadavg_start": load_start,
            "loadavg_end": load_end,
            "cpus": os.cpu_count(),
            "wall_time_s": time.monotonic() - t_begin,
        }
    )
    for n in nodes.values():
        n.close()
    print(json.dumps(result, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
