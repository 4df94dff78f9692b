"""Real-time figures of the control loop, with the plant in a separate process.

The simulated chair (and the scripted joystick module) run in a child process, the
controller in this one, both paced by the wall clock, joined by an AF_UNIX socket pair that
carries CAN frames (``PipeBus`` below; no network). Measured in the controller:

- encoder-to-command latency: the age of the newest ``WheelEncoders`` frame (its send time)
  when the ``MotorCommand`` computed from it is sent; p50, p99, max;
- the period jitter of ``MotorCommand`` (deviation of each send interval from 10 ms);
- the CPU time (thread time) and the wall time of each control tick (drain, law, encode,
  send).

Each figure is given for the free-running tick and for ``--sensor-sync`` (the tick phased
to the encoder stream). The plant starts at a random phase (seeded) so the free-running
latency is whatever that phase gives, as on a real chair.

    python benchmarks/bench_realtime.py [--quick] [--seconds S] [--seed N]

``run(quick)`` returns the figures as a dict (``quick``: 10 s per mode; otherwise 300 s).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import random
import select
import socket
import statistics
import struct
import sys
import time
from pathlib import Path
from typing import Any

import can

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

# ---- a python-can bus over an AF_UNIX socket pair: two processes, one CAN segment, no
# network. Each frame carries its sender's wall-clock send time, used as the receive
# timestamp (loopback transit is microseconds), as SocketCAN's kernel timestamp would be.
_HEAD = struct.Struct("<IBBd")  # id, dlc, flags (1 = error frame), send time (s)


class PipeBus(can.BusABC):
    def __init__(self, sock: socket.socket, **kwargs: Any) -> None:
        self.sock = sock
        self.sock.setblocking(False)
        super().__init__(channel="pipe", **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        data = bytes(msg.data)
        head = _HEAD.pack(msg.arbitration_id, msg.dlc, int(msg.is_error_frame), time.time())
        try:
            self.sock.send(head + data)
        except BlockingIOError as e:
            raise can.CanOperationError("Failed to transmit: No buffer space available", 105) from e

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            raw = self.sock.recv(64)
        except BlockingIOError:
            if timeout == 0.0:
                return None, False
            r, _, _ = select.select([self.sock], [], [], timeout)
            if not r:
                return None, False
            raw = self.sock.recv(64)
        if not raw:
            return None, False
        can_id, dlc, flags, t = _HEAD.unpack_from(raw)
        msg = can.Message(
            arbitration_id=can_id,
            is_extended_id=False,
            data=raw[_HEAD.size : _HEAD.size + dlc],
            dlc=dlc,
            is_error_frame=bool(flags & 1),
            timestamp=t,
        )
        return msg, False

    def shutdown(self) -> None:
        super().shutdown()
        self.sock.close()


def pair() -> tuple[socket.socket, socket.socket]:
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    for s in (a, b):
        s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    return a, b


def _child(sock: socket.socket, seconds: float, phase_s: float, kind: str) -> None:
    from afc_embedded.config import ControllerConfig
    from afc_embedded.protocol.codec import WheelchairCodec
    from afc_embedded.runtime.clock import MonotonicClock
    from afc_embedded.runtime.scheduler import Executor
    from afc_embedded.runtime.supervisor_node import SupervisorNode, SupervisorScript
    from afc_embedded.runtime.trajectories import TrajectoryProvider
    from sim_plant import model
    from sim_plant.drives import build_plant
    from sim_plant.scenario import load_scenario

    time.sleep(phase_s)
    bus = PipeBus(sock)
    params = model.ChairParams()
    start = TrajectoryProvider(ControllerConfig()).default.start_pose
    faults = load_scenario("fault-free").fault_set(params)
    plant = build_plant(kind, bus, WheelchairCodec.from_dbc(), params, faults, initial_pose=start)
    sup = SupervisorNode(bus, WheelchairCodec.from_dbc(), SupervisorScript(arm_at_s=1.0))
    clock = MonotonicClock()
    Executor(clock, [plant.scheduler, sup.scheduler]).run(
        until_ns=clock.now_ns() + int(seconds * 1e9)
    )


def _pct(v: list[float], q: float) -> float:
    s = sorted(v)
    return s[min(len(s) - 1, int(q * len(s)))] if s else float("nan")


def one_mode(
    seconds: float, sensor_sync: bool, phase_s: float, kind: str = "afc"
) -> dict[str, Any]:
    from dataclasses import replace

    from afc_embedded.config import ControllerConfig
    from afc_embedded.drives.config import DriveConfig
    from afc_embedded.drives.factory import build_drive
    from afc_embedded.protocol.codec import WheelchairCodec
    from afc_embedded.runtime.clock import MonotonicClock
    from afc_embedded.runtime.controller_node import ControllerNode
    from afc_embedded.runtime.phase_lock import PhaseLock, chain_taps
    from afc_embedded.runtime.scheduler import Executor
    from afc_embedded.runtime.trajectories import TrajectoryProvider

    a, b = pair()
    ctx = mp.get_context("fork")
    child = ctx.Process(target=_child, args=(b, seconds + 0.5, phase_s, kind), daemon=True)
    child.start()
    b.close()
    bus = PipeBus(a)
    cfg = replace(ControllerConfig(), drive=DriveConfig(kind=kind)).validate()
    codec = WheelchairCodec.from_dbc()
    clock = MonotonicClock()
    drive = build_drive(cfg, codec)
    node = ControllerNode(bus, codec, cfg, clock, TrajectoryProvider(cfg), drive=drive)
    enc_ids = set(drive.feedback_ids())
    left = cfg.drive.resolved_node_ids()[0]
    cmd_id = {"afc": codec.frame_id("MotorCommand"), "odrive": (left << 5) | 0x0D,
              "cia402": 0x200 + left}[kind]  # fmt: skip
    newest = [0]
    latencies: list[float] = []
    sends: list[int] = []

    def enc_tap(msg: can.Message) -> None:
        if msg.arbitration_id in enc_ids and msg.timestamp:
            newest[0] = int(msg.timestamp * 1e9)

    inner_send = bus.send

    def send(msg: can.Message, timeout: float | None = None) -> None:
        inner_send(msg, timeout)
        if msg.arbitration_id == cmd_id:
            sends.append(time.perf_counter_ns())
            if newest[0]:
                latencies.append((time.time_ns() - newest[0]) / 1e6)

    bus.send = send  # type: ignore[method-assign]
    lock = None
    if sensor_sync:
        lock = PhaseLock(node.scheduler.task("control"), enc_ids, clock.now_ns)
    node.frame_tap = chain_taps(enc_tap, lock.tap if lock else None)
    task = node.scheduler.task("control")
    fn = task.fn
    cpu: list[float] = []
    wall: list[float] = []

    def timed(now_ns: int) -> None:
        c0, w0 = time.thread_time_ns(), time.perf_counter_ns()
        fn(now_ns)
        cpu.append((time.thread_time_ns() - c0) / 1e3)
        wall.append((time.perf_counter_ns() - w0) / 1e3)

    task.fn = timed
    try:
        Executor(clock, [node.scheduler]).run(until_ns=clock.now_ns() + int(seconds * 1e9))
    finally:
        node.shutdown()
        child.join(timeout=5)
        bus.shutdown()
    skip = 100  # the first second: start-up, and the phase lock's pull-in
    lat = latencies[skip:]
    periods = [(b2 - a2) / 1e3 for a2, b2 in zip(sends[skip:], sends[skip + 1 :], strict=False)]
    dev = [abs(p - 10_000.0) for p in periods]
    return {
        "commands": len(sends),
        "latency_p50_ms": _pct(lat, 0.50),
        "latency_p99_ms": _pct(lat, 0.99),
        "latency_max_ms": max(lat) if lat else float("nan"),
        "period_jitter_std_us": statistics.pstdev(periods) if len(periods) > 1 else float("nan"),
        "period_dev_p99_us": _pct(dev, 0.99),
        "period_dev_max_us": max(dev) if dev else float("nan"),
        "tick_cpu_median_us": _pct(cpu[skip:], 0.50),
        "tick_cpu_p99_us": _pct(cpu[skip:], 0.99),
        "tick_wall_median_us": _pct(wall[skip:], 0.50),
        "overruns": node.scheduler.overruns(),
        "e2e_errors": codec.e2e_error_count(),
        "final_state": node.lifecycle.state.name,
        "stop_reason": node.lifecycle.reason.name,
        "phase_lock_unlocked_ticks": lock.corrections if lock else 0,
    }


def run(
    quick: bool = True, seconds: float | None = None, seed: int = 1, drive: str = "afc"
) -> dict[str, Any]:
    secs = seconds or (10.0 if quick else 300.0)
    phase = random.Random(seed).uniform(0.0, 0.010)
    return {
        "seconds_per_mode": secs,
        "plant_start_phase_ms": phase * 1e3,
        "drive": drive,
        "free_running": one_mode(secs, False, phase, drive),
        "sensor_sync": one_mode(secs, True, phase, drive),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--quick", action="store_true", help="10 s per mode instead of 300 s")
    ap.add_argument("--seconds", type=float, default=None, help="seconds per mode")
    ap.add_argument("--seed", type=int, default=1, help="seed of the plant's start phase")
    ap.add_argument("--drive", choices=("afc", "odrive", "cia402"), default="afc",
                    help="drive protocol between controller and plant (default afc)")  # fmt: skip
    ap.add_argument("--json", action="store_true", help="print JSON")
    args = ap.parse_args()
    r = run(args.quick, args.seconds, args.seed, args.drive)
    if args.json:
        print(json.dumps(r, indent=2))
        return
    print(f"real-time loop, {r['drive']} drive, plant in a separate process, "
          f"{r['seconds_per_mode']:.0f} s per mode, "
          f"plant start phase {r['plant_start_phase_ms']:.2f} ms")  # fmt: skip
    for mode in ("free_running", "sensor_sync"):
        print(f"  {mode}:")
        for k, v in r[mode].items():
            print(f"    {k:26s} {v:.3f}" if isinstance(v, float) else f"    {k:26s} {v}")


if __name__ == "__main__":
    main()
