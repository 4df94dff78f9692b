"""Pick the socketcan tier's time scale K from what a node tick costs on this machine.

Inside the QEMU/TCG VM, Python is 13-16x slower than on the host, and much more when the host
is busy, so the nodes cannot always hold 100 Hz. Rather than widen the safety timing, the
tier runs every node K times slower (``--time-scale K``) and checks the default timing x K.

K comes from a measurement made where the nodes will run, just before they start: the real
node code, as two processes on the tier's SocketCAN channel, for a few seconds of driving.
Two forked children run the plant (``build_plant``, the tier's 2 ms sub-step) and the
controller with a supervisor that arms it, both on a ``ScaledClock(TRIAL_K)`` (the
controller with lenient watchdogs: this run measures, it tests nothing), each with its
start-up heap frozen as a node process freezes it (``afc_embedded/runtime/heap.py``), so
that the TESTER's large heap and its garbage collector stay out of the figures. Each
process's CPU time (user + system, ``os.times``) over the driving window, divided by the
control periods in it, is that node's cost per tick: the law, the codec, the syscalls, the
sleeps and wake-ups, and the two processes' contention for the vCPUs, as in the real run.
(A lock-step run in one process measured about half of that in the VM: one warm process
pays neither the wake-ups nor the switches.) ``drive`` picks the protocol (afc, odrive,
cia402): a CiA 402 controller (canopen) costs more per tick than the afc one. Then::

    K = max(1, max(cost per tick) / (BUDGET x 10 ms)), rounded up to a STEP

so that each node needs at most BUDGET (40 %) of a vCPU, leaving the rest for candump, the
TESTER and the emulator's own stalls; and K >= worst single activation / 10 ms, so that even
the slowest activation measured fits in its period (on a busy host the VM makes single
ticks 3-4x the mean, and a few of those in a row are the default overrun budget of 3),
counting only the node's own time: the session's stall witness (``stall_watch.py``) logs
when the whole VM stood still, and inside the guest such time shows as the running
thread's CPU time (a 143 ms "activation" in one calibration under a CPU hog, which chose
K = 14.5), so the witnessed stall time inside an activation is taken out;
and K >= K_FLOOR (6): the VM's rarer stalls, which a 2 s window does not see (K_FLOOR's
comment gives the runs it comes from).
``AFC_VCAN_TIME_SCALE=K`` overrides the choice (the
measurement is still printed).

Run by hand (needs the SocketCAN channel):
``python -m tests.socketcan.calibrate [vcan0 [afc|odrive|cia402]]``.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import can
from can.typechecking import CanFilter

from afc_embedded.config import ControllerConfig
from afc_embedded.drives.factory import build_drive, drive_filters
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.clock import ScaledClock
from afc_embedded.runtime.controller_node import CONSUMED as CONTROLLER_CONSUMED
from afc_embedded.runtime.controller_node import ControllerNode
from afc_embedded.runtime.heap import prepare_for_realtime
from afc_embedded.runtime.scheduler import Executor, FixedRateScheduler
from afc_embedded.runtime.supervisor_node import SupervisorNode, SupervisorScript
from afc_embedded.runtime.trajectories import TrajectoryProvider
from sim_plant.drives import build_plant
from sim_plant.model import ChairParams
from sim_plant.node import CONSUMED as PLANT_CONSUMED
from sim_plant.scenario import load_scenario
from tests.socketcan.vcan_runner import CONTROL_PERIOD_S, vm_stalls

BUDGET = 0.40  # share of one vCPU a node may need
STEP = 0.5  # K is rounded up to a multiple of this
PERIOD_S = CONTROL_PERIOD_S  # the control and plant period (DBC: MotorCommand, WheelEncoders)
PLANT_SUBSTEP_S = 0.002  # the plant's RK4 sub-step in the tier (afc-sim-plant --substep)
TRIAL_K = 8.0  # the time scale of the measurement run itself
# The least K, whatever the measurement says. The VM stalls now and then for longer than a
# 2 s measurement shows: tier runs with K = 3.5 and K = 5 (both chosen by the two measured
# terms) stopped on OVERRUN / ENCODER_STALE, i.e. stalls of at least 3 periods, 105 and
# 150 ms of wall time; every run at K >= 5.5 passed. At K = 6 a stall of 3 x 10 ms x 6 =
# 180 ms is tolerated by the default budget.
K_FLOOR = 6.0
ARM_S, WARMUP_S, DRIVE_S = 0.3, 0.3, 2.0  # node time: arm, settle, then measure
# A drive with its own protocol is configured and enabled first (SDO set-up, NMT start, the
# CiA 402 enable sequence; the ODrive closed-loop request): under a CPU hog one CiA 402
# measurement was not yet RUNNING 0.6 s after start (DISARMED/NONE). It settles for longer.
WARMUP_OWN_PROTOCOL_S = 1.0
# The plant process keeps running this long after its own window, so that a controller that
# started later never sees its feedback end inside the controller's window (one CiA 402
# measurement stopped on ENCODER_STALE at the end of its window).
PLANT_TAIL_S = 1.0
ENV = "AFC_VCAN_TIME_SCALE"
_DEFAULTS = ControllerConfig()
# The measurement run only (never the run under test): lenient watchdogs and overrun budget,
# so that a machine too slow for TRIAL_K still drives through the measurement window.
MEASUREMENT_CONFIG = replace(
    _DEFAULTS,
    safety=replace(
        _DEFAULTS.safety,
        encoder_timeout_s=0.5,
        gyro_timeout_s=0.5,
        drive_timeout_s=0.5,
        overrun_budget=100,
        e2e_max_delta_counter=14,
    ),
).validate("calibration")


@dataclass(frozen=True)
class Calibration:
    controller_ms: float  # CPU per control period while RUNNING (its whole process), ms
    plant_ms: float  # CPU per plant period (its whole process), ms
    worst_ms: float  # the most CPU one activation of either node took, ms
    periods: int  # control periods measured
    wall_s: float
    measured_k: float  # before the override
    k: float
    overridden: bool
    drive: str = "afc"
    worst_raw_ms: float = 0.0  # the same, with the witnessed VM stalls inside it counted

    def _worst(self) -> str:
        w = f"{self.worst_ms:.1f} ms"
        if self.worst_raw_ms > self.worst_ms + 0.05:
            w += f" ({self.worst_raw_ms:.1f} ms with the VM's witnessed stalls inside it)"
        return w

    def line(self) -> str:
        src = f"{ENV}={self.k:g} (measured {self.measured_k:g})" if self.overridden else "chosen"
        return (
            f"socketcan tier: time scale K = {self.k:g} ({src}) for the {self.drive} drive: "
            f"CPU per 10 ms tick here, two node processes in real time at K = {TRIAL_K:g}: "
            f"controller "
            f"{self.controller_ms:.2f} ms, plant {self.plant_ms:.2f} ms, worst single activation "
            f"{self._worst()} ({self.periods} ticks, {self.wall_s:.1f} s); K >= mean "
            f"cost / ({BUDGET:.0%} x {PERIOD_S * 1e3:.0f} ms) and K >= worst / "
            f"{PERIOD_S * 1e3:.0f} ms, in steps of {STEP:g}, and K >= {K_FLOOR:g}"
        )


def choose_k(cost_s: float, period_s: float = PERIOD_S) -> float:
    """The smallest multiple of STEP, at least 1, with cost_s <= BUDGET x K x period_s."""
    raw = cost_s / (BUDGET * period_s)
    return max(1.0, math.ceil(raw / STEP - 1e-9) * STEP)


Activation = tuple[float, float, float]  # CPU s, wall start and end (CLOCK_REALTIME, s)
WORST_KEPT = 20  # the costliest activations each child reports, with their wall times


def _timed(sched: FixedRateScheduler, costs: list[Activation]) -> None:
    """Wrap each task of ``sched`` to append (CPU s, wall start, wall end) per activation to
    ``costs``. Wall times, so that a witnessed stall of the VM can be taken out: inside the
    guest, time the whole VM stood still is counted as the running thread's CPU time."""
    for task in sched.tasks:
        fn = task.fn

        def run(now_ns: int, fn: Callable[[int], None] = fn) -> None:
            w0, c0 = time.time(), time.thread_time()
            fn(now_ns)
            costs.append((time.thread_time() - c0, w0, time.time()))

        task.fn = run


def stall_overlap_s(t0: float, t1: float, stalls: list[tuple[float, float]]) -> float:
    """Seconds of ``[t0, t1]`` during which a witnessed stall ``(end, length)`` held the VM."""
    return sum(max(0.0, min(t1, end) - max(t0, end - gap)) for end, gap in stalls)


def node_worst_s(activations: list[Activation], stalls: list[tuple[float, float]]) -> float:
    """The costliest activation's CPU s once the witnessed stalls inside it are taken out."""
    return max(
        (max(0.0, c - stall_overlap_s(t0, t1, stalls)) for c, t0, t1 in activations),
        default=0.0,
    )


def _cpu_s() -> float:
    t = os.times()
    return t.user + t.system


def _bus(channel: str, filters: list[CanFilter] | None) -> can.BusABC:
    return can.Bus(interface="socketcan", channel=channel, can_filters=filters)


def _cfg(drive: str) -> ControllerConfig:
    # Lenient drive timeouts too (measurement only): a drive pair that comes up slowly in
    # the VM must not end the window before it measured anything.
    lenient = replace(
        MEASUREMENT_CONFIG.drive, kind=drive, heartbeat_timeout_s=2.0, enable_timeout_s=2.0
    )
    return replace(MEASUREMENT_CONFIG, drive=lenient).validate("calibration")


def _settle_s(drive: str) -> float:
    return ARM_S + (WARMUP_S if drive == "afc" else WARMUP_OWN_PROTOCOL_S)


def _window(
    ex: Executor,
    sched: FixedRateScheduler,
    ticks: Callable[[], int],
    settle_s: float,
    tail_s: float = 0.0,
) -> dict[str, Any]:
    """Freeze the heap as a node process does before its loop, run the arming and settling
    time, then measure one driving window (CPU s, ticks and the worst activation's CPU s),
    then go on for ``tail_s`` unmeasured."""
    prepare_for_realtime().stop()
    t0 = ex.clock.now_ns()
    ex.run(until_ns=t0 + int(settle_s * 1e9))
    costs: list[Activation] = []
    _timed(sched, costs)
    c0, n0 = _cpu_s(), ticks()
    ex.run(until_ns=t0 + int((settle_s + DRIVE_S) * 1e9))
    out = {"cpu_s": _cpu_s() - c0, "ticks": ticks() - n0}
    worst = sorted(costs, reverse=True)[:WORST_KEPT]
    if tail_s > 0.0:  # its activations land in ``costs`` too late to count
        ex.run(until_ns=t0 + int((settle_s + DRIVE_S + tail_s) * 1e9))
    return {**out, "worst": worst}


def _plant_child(channel: str, drive: str, wfd: int) -> None:
    """A forked child: the plant (behind ``drive``'s protocol) for the whole window."""
    codec = WheelchairCodec.from_dbc()
    # A simulated third-party drive reads its own protocol's ids: no kernel filter then.
    filters = codec.receive_filters(PLANT_CONSUMED) if drive == "afc" else None
    bus = _bus(channel, filters)
    params = ChairParams(substep_s=PLANT_SUBSTEP_S)
    pose = TrajectoryProvider(ControllerConfig()).default.start_pose
    faults = load_scenario("fault-free").fault_set(params)
    plant = build_plant(drive, bus, codec, params, faults, initial_pose=pose)
    ex = Executor(ScaledClock(TRIAL_K), [plant.scheduler])
    out = _window(ex, plant.scheduler, lambda: plant.counters.ticks, _settle_s(drive), PLANT_TAIL_S)
    bus.shutdown()
    os.write(wfd, json.dumps(out).encode())


def _controller_child(channel: str, drive_kind: str, wfd: int) -> None:
    """A forked child: the controller (and a supervisor that arms it) for the window."""
    cfg = _cfg(drive_kind)
    codec = WheelchairCodec.from_dbc()
    drive = build_drive(cfg, codec)
    bus = _bus(channel, codec.receive_filters(CONTROLLER_CONSUMED) + drive_filters(drive))
    sup_codec = WheelchairCodec.from_dbc()
    sup_bus = _bus(channel, sup_codec.receive_filters(()))
    clock = ScaledClock(TRIAL_K)
    ctl = ControllerNode(bus, codec, cfg, clock, TrajectoryProvider(cfg), drive=drive)
    sup = SupervisorNode(sup_bus, sup_codec, SupervisorScript(ARM_S))
    ex = Executor(clock, [sup.scheduler, ctl.scheduler])
    out = _window(ex, ctl.scheduler, lambda: ctl.counters.ticks, _settle_s(drive_kind))
    out["state"] = f"{ctl.lifecycle.state.name}/{ctl.lifecycle.reason.name}"
    ctl.shutdown()
    bus.shutdown()
    sup.shutdown()
    sup_bus.shutdown()
    os.write(wfd, json.dumps(out).encode())


def _fork(target: Callable[[str, str, int], None], channel: str, drive: str) -> tuple[int, int]:
    """Run ``target(channel, drive, wfd)`` in a forked child: (pid, read end of its pipe)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child never returns into the caller's code
        code = 1
        try:
            os.close(r)
            target(channel, drive, w)
            code = 0
        finally:
            os._exit(code)
    os.close(w)
    return pid, r


def _result(pid: int, rfd: int, what: str) -> dict[str, Any]:
    with os.fdopen(rfd, "rb") as f:
        data = f.read().decode()
    _, status = os.waitpid(pid, 0)
    out: dict[str, Any] = json.loads(data or "{}")
    if status != 0 or "cpu_s" not in out:
        raise RuntimeError(f"calibration: the {what} process failed (wait status {status})")
    return out


def measure(channel: str, drive: str = "afc") -> tuple[float, float, float, float, int, float]:
    """(controller s, plant s) CPU per period while the chair drives, the worst single
    activation's CPU s of either node (without, then with, the witnessed stalls of the VM
    inside it), periods, wall s. Each node is its own forked process with its start-up heap
    frozen, as the node processes are (``runtime/heap.py``): the TESTER's own heap and
    collector stay out of the figures."""
    w0 = time.monotonic()
    plant = _fork(_plant_child, channel, drive)
    ctl = _fork(_controller_child, channel, drive)
    c = _result(*ctl, "controller")
    p = _result(*plant, "plant")
    if c.get("state") != "RUNNING/NONE":
        raise MeasurementStoppedError(
            f"calibration: the {drive} controller stopped while measured ({c.get('state')})"
        )
    plant_s = p["cpu_s"] / max(int(p["ticks"]), 1)
    acts = [(float(a), float(b), float(e)) for a, b, e in [*c["worst"], *p["worst"]]]
    raw = max((a[0] for a in acts), default=0.0)
    worst = node_worst_s(acts, vm_stalls())  # none when no witness runs (by hand)
    ticks = int(c["ticks"])
    return c["cpu_s"] / max(ticks, 1), plant_s, worst, raw, ticks, time.monotonic() - w0


class MeasurementStoppedError(RuntimeError):
    """The measured controller left RUNNING inside the window: the window measured a stop."""


# Measurement runs per calibration at most. A run whose controller stopped measured nothing
# useful and is repeated: under a CPU hog one CiA 402 measurement run (lenient watchdogs,
# the default plausibility check) stopped on ENCODER_IMPLAUSIBLE once in five sessions.
MEASURE_ATTEMPTS = 3


def calibrate(channel: str, drive: str = "afc") -> Calibration:
    for n_try in range(1, MEASURE_ATTEMPTS + 1):
        try:
            ctl_s, plant_s, worst_s, raw_s, n, wall = measure(channel, drive)
            break
        except MeasurementStoppedError as e:
            if n_try == MEASURE_ATTEMPTS:
                raise
            print(f"\nsocketcan tier: {e}; measuring again (run {n_try + 1})", flush=True)
    measured = max(choose_k(max(ctl_s, plant_s)), choose_k(worst_s, PERIOD_S / BUDGET), K_FLOOR)
    override = os.environ.get(ENV)
    k = measured
    if override:
        k = float(override)
        if not (math.isfinite(k) and k >= 1.0):
            raise ValueError(f"{ENV}={override!r}: expected a number >= 1")
    return Calibration(
        ctl_s * 1e3,
        plant_s * 1e3,
        worst_s * 1e3,
        n,
        wall,
        measured,
        k,
        bool(override),
        drive,
        raw_s * 1e3,
    )


if __name__ == "__main__":  # pragma: no cover
    import sys

    args = sys.argv[1:]
    print(calibrate(args[0] if args else "vcan0", args[1] if len(args) > 1 else "afc").line())
