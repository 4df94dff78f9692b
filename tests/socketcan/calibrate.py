"""Pick the socketcan tier's time scale K from what a node tick costs on this machine.

Inside the QEMU/TCG VM, Python is 13-16x slower than on the host and the host itself may be
busy, so the nodes cannot always hold 100 Hz. Rather than widen the safety timing, the tier
runs every node K times slower (``--time-scale K``) and checks the default timing x K.

K comes from a measurement made where the nodes will run, just before they start: a short
lock-step run of the real node code (plant, supervisor, controller on python-can's
``virtual`` bus, a ``SimulatedClock``) with the chair driving, timing each node's tasks in
CPU time (``time.thread_time_ns``), plus what lock-step leaves out: the CPU of one real-time
sleep, wake-up and empty SocketCAN read per period. Then::

    K = max(1, cost_per_control_period / (BUDGET x period)), rounded up to a STEP

so that each node needs at most BUDGET (40 %) of a vCPU in the real run, leaving the rest
for its sleeps and wake-ups, the recorder, the TESTER and the emulator's own stalls.
``AFC_VCAN_TIME_SCALE=K`` overrides the choice (the measurement is still printed).

Run by hand: ``python -m tests.socketcan.calibrate [vcan0]`` prints the figures and K.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

from afc_embedded.runtime.lifecycle import NodeState
from sim_plant.harness import ClosedLoop, LoopOptions
from sim_plant.model import ChairParams

BUDGET = 0.40  # share of one vCPU a node may need
STEP = 0.5  # K is rounded up to a multiple of this
PERIOD_S = 0.010  # the control and plant period (DBC: MotorCommand, WheelEncoders)
PLANT_SUBSTEP_S = 0.002  # the plant's RK4 sub-step in the tier (afc-sim-plant --substep)
ENV = "AFC_VCAN_TIME_SCALE"


@dataclass(frozen=True)
class Calibration:
    controller_ms: float  # CPU per control period while RUNNING (all its tasks), ms
    plant_ms: float  # CPU per plant period (physics and status), ms
    wakeup_ms: float  # of which: sleep, wake-up and an empty bus read, ms
    periods: int  # control periods measured
    wall_s: float
    measured_k: float  # before the override
    k: float
    overridden: bool

    def line(self) -> str:
        src = f"{ENV}={self.k:g} (measured {self.measured_k:g})" if self.overridden else "chosen"
        return (
            f"socketcan tier: time scale K = {self.k:g} ({src}): CPU per 10 ms tick in this "
            f"machine: controller {self.controller_ms:.2f} ms, plant {self.plant_ms:.2f} ms "
            f"(each with {self.wakeup_ms:.2f} ms of wake-up; {self.periods} ticks lock-step in "
            f"{self.wall_s:.1f} s); K >= max cost / "
            f"({BUDGET:.0%} x {PERIOD_S * 1e3:.0f} ms), in steps of {STEP:g}"
        )


def choose_k(cost_s: float, period_s: float = PERIOD_S) -> float:
    """The smallest multiple of STEP, at least 1, with cost_s <= BUDGET x K x period_s."""
    raw = cost_s / (BUDGET * period_s)
    return max(1.0, math.ceil(raw / STEP - 1e-9) * STEP)


def measure(running_s: float = 2.0) -> tuple[float, float, int, float]:
    """(controller s, plant s) CPU per period while the chair drives, periods, wall s."""
    arm_s = 0.3
    loop = ClosedLoop(
        LoopOptions(
            arm_at_s=arm_s,
            duration_s=arm_s + 0.2 + running_s,
            plant_params=ChairParams(substep_s=PLANT_SUBSTEP_S),
        )
    )
    cpu = {"controller": 0, "plant": 0}
    ticks = [0]

    def running() -> bool:
        return loop.controller.lifecycle.state is NodeState.RUNNING

    def timed(node: str, name: str, fn: Callable[[int], None]) -> Callable[[int], None]:
        def run(now_ns: int) -> None:
            c0 = time.thread_time_ns()
            fn(now_ns)
            if running():
                cpu[node] += time.thread_time_ns() - c0
                if node == "controller" and name == "control":
                    ticks[0] += 1

        return run

    for node, sched in (("controller", loop.controller.scheduler), ("plant", loop.plant.scheduler)):
        for task in sched.tasks:
            task.fn = timed(node, task.name, task.fn)
    w0 = time.monotonic()
    try:
        loop.run()
    finally:
        loop.close()
    wall = time.monotonic() - w0
    n = max(ticks[0], 1)
    return cpu["controller"] / 1e9 / n, cpu["plant"] / 1e9 / n, ticks[0], wall


def wakeup_cost(channel: str | None, periods: int = 100) -> float:
    """CPU per period of what lock-step leaves out: a real-time node's sleep until its next
    10 ms deadline, the wake-up and an empty read of its bus (SocketCAN on ``channel``)."""
    import can

    from afc_embedded.runtime.clock import MonotonicClock

    if channel is not None:
        bus = can.Bus(interface="socketcan", channel=channel)
    else:
        bus = can.Bus(interface="virtual", channel=f"afc-cal-{os.getpid()}")
    clock = MonotonicClock()
    try:
        t = clock.now_ns()
        c0 = time.thread_time_ns()
        for k in range(1, periods + 1):
            clock.sleep_until(t + k * round(PERIOD_S * 1e9))
            bus.recv(timeout=0.0)
        return (time.thread_time_ns() - c0) / 1e9 / periods
    finally:
        bus.shutdown()


def calibrate(channel: str | None = None) -> Calibration:
    ctl_s, plant_s, n, wall = measure()
    wake_s = wakeup_cost(channel)
    ctl_s, plant_s = ctl_s + wake_s, plant_s + wake_s
    measured = choose_k(max(ctl_s, plant_s))
    override = os.environ.get(ENV)
    k = measured
    if override:
        k = float(override)
        if not (math.isfinite(k) and k >= 1.0):
            raise ValueError(f"{ENV}={override!r}: expected a number >= 1")
    return Calibration(
        ctl_s * 1e3, plant_s * 1e3, wake_s * 1e3, n, wall, measured, k, bool(override)
    )


if __name__ == "__main__":  # pragma: no cover
    import sys

    print(calibrate(sys.argv[1] if len(sys.argv) > 1 else None).line())
