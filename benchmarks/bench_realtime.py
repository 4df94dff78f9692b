"""Real-time figures of the control loop, with the plant in a separate process.

The simulated chair (and the scripted joystick module) run in other processes, the
controller in this one, all paced by the wall clock. Two transports:

- ``--transport pipe`` (default; what ``python -m benchmarks`` runs): the plant and the
  joystick module in a forked child, joined by an AF_UNIX socket pair that carries CAN frames
  (``PipeBus`` below; no network);
- ``--transport netns``: ``afc-sim-plant`` and ``afc-supervisor`` as separate processes on
  python-can's ``udp_multicast`` bus, in a fresh network namespace whose only interface is
  ``lo`` (nothing can leave the machine; ``tests/integration/netns.py``), with the
  cross-process test's tolerant watchdogs (``tests/integration/netns-controller.toml``).

Measured in the controller:

- encoder-to-command latency: the age of the newest ``WheelEncoders`` frame (its arrival
  time: the send time on the pipe, the kernel's receive time on udp_multicast) when the
  ``MotorCommand`` computed from it is sent; p50, p99, max;
- the period jitter of ``MotorCommand`` (deviation of each send interval from 10 ms);
- the CPU time (thread time) and the wall time of each control tick (drain, law, encode,
  send), also split into the ticks while the law runs (RUNNING, the first ~64 s: the
  circuit) and the others.

Each figure is given for the free-running tick and for ``--sensor-sync`` (the tick phased
to the encoder stream), one run of ``--seconds`` each (default 300 s: the jitter over 5
minutes). On the pipe the plant starts at a random phase (seeded) so the free-running
latency is whatever that phase gives, as on a real chair; in the namespace, whatever the
processes' start gives.

    python benchmarks/bench_realtime.py [--transport pipe|netns] [--quick] [--seconds S]
                                        [--seed N] [--drive KIND] [--json]

``run(quick)`` returns the pipe figures as a dict (``quick``: 10 s per mode; otherwise
300 s), ``run_netns(seconds)`` the namespace figures.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import random
import select
import signal
import socket
import statistics
import struct
import subprocess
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
    """One mode over the AF_UNIX pipe: the plant and joystick module in a forked child."""
    a, b = pair()
    ctx = mp.get_context("fork")
    child = ctx.Process(target=_child, args=(b, seconds + 0.5, phase_s, kind), daemon=True)
    child.start()
    b.close()
    bus = PipeBus(a)
    try:
        return measure(bus, seconds, sensor_sync, kind)
    finally:
        child.join(timeout=5)
        bus.shutdown()


def measure(
    bus: can.BusABC,
    seconds: float,
    sensor_sync: bool,
    kind: str = "afc",
    config: str | None = None,
) -> dict[str, Any]:
    """Run the controller node on ``bus`` for ``seconds`` in real time and measure it.

    The bus's receive timestamps must be the frames' arrival times on the wall clock
    (``time.time`` base): the pipe stamps the send time (microseconds before arrival), the
    udp_multicast bus the kernel's receive time.
    """
    from dataclasses import replace

    from afc_embedded.config import ControllerConfig, load_config
    from afc_embedded.drives.config import DriveConfig
    from afc_embedded.drives.factory import build_drive
    from afc_embedded.protocol.codec import WheelchairCodec
    from afc_embedded.runtime.clock import MonotonicClock
    from afc_embedded.runtime.controller_node import ControllerNode
    from afc_embedded.runtime.lifecycle import NodeState
    from afc_embedded.runtime.phase_lock import PhaseLock, chain_taps
    from afc_embedded.runtime.scheduler import Executor
    from afc_embedded.runtime.trajectories import TrajectoryProvider

    base = load_config(config) if config else ControllerConfig()
    cfg = replace(base, drive=DriveConfig(kind=kind)).validate()
    codec = WheelchairCodec.from_dbc(max_delta_counter=cfg.safety.e2e_max_delta_counter)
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

    running: list[bool] = []
    left_running: list[str] = []  # the first stop, if the law stopped before the end

    def timed(now_ns: int) -> None:
        c0, w0 = time.thread_time_ns(), time.perf_counter_ns()
        fn(now_ns)
        cpu.append((time.thread_time_ns() - c0) / 1e3)
        wall.append((time.perf_counter_ns() - w0) / 1e3)
        now_running = node.lifecycle.state is NodeState.RUNNING
        if running and running[-1] and not now_running and not left_running:
            lc = node.lifecycle
            left_running.append(f"{lc.state.name} ({lc.reason.name}) after {len(running)} ticks")
        running.append(now_running)

    task.fn = timed
    t_end = clock.now_ns() + int(seconds * 1e9)
    t_next = [0.0]

    def progress() -> bool:  # a line a minute on stderr: a 300 s run shows it is alive
        now = time.monotonic()
        if now >= t_next[0]:
            if t_next[0]:
                left = (t_end - clock.now_ns()) / 1e9
                print(f"  ... {left:.0f} s left, {len(sends)} commands", file=sys.stderr)
            t_next[0] = now + 60.0
        return False

    try:
        Executor(clock, [node.scheduler]).run(until_ns=t_end, should_stop=progress)
    finally:
        node.shutdown()
    skip = 100  # the first second: start-up, and the phase lock's pull-in
    lat = latencies[skip:]
    periods = [(b2 - a2) / 1e3 for a2, b2 in zip(sends[skip:], sends[skip + 1 :], strict=False)]
    dev = [abs(p - 10_000.0) for p in periods]
    cpu_run = [c for c, r in zip(cpu, running, strict=True) if r]
    cpu_other = [c for c, r in zip(cpu[skip:], running[skip:], strict=True) if not r]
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
        # The law runs only while RUNNING (the circuit takes about 64 s); after it the tick
        # drains, supervises and sends brake commands.
        "running_ticks": len(cpu_run),
        "tick_cpu_running_median_us": _pct(cpu_run, 0.50),
        "tick_cpu_running_p99_us": _pct(cpu_run, 0.99),
        "tick_cpu_other_median_us": _pct(cpu_other, 0.50),
        "period_mean_us": statistics.fmean(periods) if periods else float("nan"),
        "overruns": node.scheduler.overruns(),
        "e2e_errors": codec.e2e_error_count(),
        "final_state": node.lifecycle.state.name,
        "stop_reason": node.lifecycle.reason.name,
        "phase_lock_unlocked_ticks": lock.corrections if lock else 0,
        "first_stop": left_running[0] if left_running else "none before the end",
    }


# ---- the same measurement with every node a separate OS process, on python-can's
# udp_multicast bus inside a fresh loopback-only network namespace (nothing can leave the
# machine: the namespace's only interface is lo; see tests/integration/netns.py). The plant
# and the joystick module are the real console scripts (afc-sim-plant, afc-supervisor); the
# controller is this project's node in the measuring process, as in the pipe transport.
GROUP = "239.74.163.2"  # python-can's UdpMulticastBus.DEFAULT_GROUP_IPv4, on lo only
REPO = Path(__file__).resolve().parent.parent
# The cross-process test's tolerant watchdogs (400 ms) and overrun budget: a shared 2-core
# host stalls processes for tens of ms, which the default 30 ms watchdogs rightly treat as a
# fault; these figures are about timing, not about that safe stop (tested elsewhere).
NETNS_CONFIG = REPO / "tests" / "integration" / "netns-controller.toml"


def run_netns(seconds: float, drive: str = "afc") -> dict[str, Any]:
    """Both modes in one fresh loopback-only namespace; the figures as a dict."""
    from tests.integration.netns import netns_argv, netns_support

    sup = netns_support()
    if not sup.usable:
        return {"skipped": f"no loopback-only network namespace: {sup.reason}"}
    inner = [sys.executable, "-m", "benchmarks.bench_realtime", "--inside-netns",
             "--seconds", str(seconds), "--drive", drive]  # fmt: skip
    r = subprocess.run(
        netns_argv(inner),
        cwd=REPO,
        stdout=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        timeout=2 * seconds + 180,
        check=False,
    )
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode != 0 or not lines:
        return {"error": f"inside the namespace: exit {r.returncode}", "stdout": r.stdout[-2000:]}
    out: dict[str, Any] = json.loads(lines[-1])
    return out


def _inside_netns(seconds: float, drive: str) -> dict[str, Any]:
    names = [n for _, n in socket.if_nameindex()]
    if names != ["lo"]:
        raise SystemExit(f"bench_realtime --inside-netns: interfaces {names}, not only lo")
    from tests.cli_helpers import script_argv

    node_bus = ["-i", "udp_multicast", "-c", GROUP]
    out: dict[str, Any] = {"transport": "udp_multicast in a loopback-only netns",
                           "seconds_per_mode": seconds, "drive": drive}  # fmt: skip
    for mode, sync in (("free_running", False), ("sensor_sync", True)):
        print(f"{mode}: {seconds:.0f} s", file=sys.stderr)
        keep = ["--duration", str(seconds + 30), "-q"]
        plant = subprocess.Popen(
            [*script_argv("afc-sim-plant"), *node_bus, "--drive", drive,
             "--command-timeout", "0.3", *keep],
            stdin=subprocess.DEVNULL,
        )  # fmt: skip
        bus = can.Bus(interface="udp_multicast", channel=GROUP)
        # The joystick module arms 3 s after its start: the controller is up by then.
        sup = subprocess.Popen(
            [*script_argv("afc-supervisor"), *node_bus, "--arm-after", "3.0", *keep],
            stdin=subprocess.DEVNULL,
        )
        try:
            out[mode] = measure(bus, seconds, sync, drive, str(NETNS_CONFIG))
        finally:
            for proc in (sup, plant):
                proc.send_signal(signal.SIGINT)
            for proc in (sup, plant):
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            bus.shutdown()
    return out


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
    ap.add_argument("--seconds", type=float, default=None,
                    help="seconds per mode (default 300: the jitter over 5 minutes)")  # fmt: skip
    ap.add_argument("--seed", type=int, default=1, help="seed of the plant's start phase (pipe)")
    ap.add_argument("--drive", choices=("afc", "odrive", "cia402"), default="afc",
                    help="drive protocol between controller and plant (default afc)")  # fmt: skip
    ap.add_argument(
        "--transport",
        choices=("pipe", "netns"),
        default="pipe",
        help="pipe: the plant in a forked child over an AF_UNIX socket pair (default); netns: "
        "afc-sim-plant and afc-supervisor as separate processes on udp_multicast in a fresh "
        "loopback-only network namespace (needs unshare --net and ip)",
    )
    ap.add_argument("--inside-netns", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json", action="store_true", help="print JSON")
    args = ap.parse_args()
    secs = args.seconds or (10.0 if args.quick else 300.0)
    if args.inside_netns:
        print(json.dumps(_inside_netns(secs, args.drive)))
        return
    if args.transport == "netns":
        r = run_netns(secs, args.drive)
        r.setdefault("plant_start_phase_ms", float("nan"))  # whatever process start gives
    else:
        r = run(args.quick, args.seconds, args.seed, args.drive)
        r["transport"] = "AF_UNIX socket pair"
    if args.json or "free_running" not in r:
        print(json.dumps(r, indent=2))
        return
    print(f"real-time loop, {r['drive']} drive, plant in a separate process "
          f"({r['transport']}), {r['seconds_per_mode']:.0f} s per mode, "
          f"load average {os.getloadavg()[0]:.2f}")  # fmt: skip
    for mode in ("free_running", "sensor_sync"):
        print(f"  {mode}:")
        for k, v in r[mode].items():
            print(f"    {k:28s} {v:.3f}" if isinstance(v, float) else f"    {k:28s} {v}")


if __name__ == "__main__":
    main()
