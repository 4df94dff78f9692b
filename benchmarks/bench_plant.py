"""Plant model timing: one RK4 sub-step, one 10 ms step, with and without a fault set.

Run: ``.venv/bin/python benchmarks/bench_plant.py``. Prints figures, asserts nothing
(timing belongs here, not in the unit tests). Record the figures with the machine in
docs/plant.md.
"""

from __future__ import annotations

import platform
import random
import time
from collections.abc import Callable

from sim_plant.faults import FaultSet, FaultSpec, FaultType, SensorState, Wheel
from sim_plant.model import (
    ChairParams,
    initial_state,
    nominal_effects,
    steady_state_wheel_speed,
    step,
    true_body_rates,
)


def best_of(fn: Callable[[], None], calls: int, repeats: int = 5) -> float:
    """Best mean time per call in seconds over ``repeats`` runs of ``calls`` calls."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main() -> None:
    p = ChairParams()
    nom = nominal_effects(p)
    state = initial_state()
    for _ in range(100):
        state = step(p, state, (18.0, 20.0), nom, 0.01)
    moving = state

    def sub() -> None:
        step(p, moving, (18.0, 20.0), nom, p.substep_s)

    def step10() -> None:
        step(p, moving, (18.0, 20.0), nom, 0.01)

    bump = FaultSet(p, (FaultSpec(type=FaultType.BUMP, wheel=Wheel.LEFT, amplitude=0.015),))

    def step10_bump() -> None:
        step(p, moving, (18.0, 20.0), bump.effects, 0.01)

    rng = random.Random(0)
    sensor = SensorState()

    def reads() -> None:
        bump.read_encoders(moving, sensor, rng)
        bump.read_gyro(moving, nom, sensor, rng)
        bump.frame_action(moving.t_s, "WheelEncoders")

    t_sub = best_of(sub, 20000)
    t_10 = best_of(step10, 3000)
    t_10b = best_of(step10_bump, 3000)
    t_reads = best_of(reads, 20000)

    s = initial_state()
    for _ in range(300):
        s = step(p, s, (24.0, 24.0), nom, 0.01)
    v, _ = true_body_rates(p, s, nom)

    print(f"machine: {cpu_name()}, {platform.machine()}, Python {platform.python_version()}")
    print(f"single RK4 sub-step (step with dt = substep):  {t_sub * 1e6:7.2f} us")
    print(f"step(10 ms) = 10 sub-steps, fixed effects:      {t_10 * 1e6:7.2f} us")
    print(f"  per sub-step:                                 {t_10 * 1e5:7.2f} us")
    print(f"step(10 ms), bump FaultSet.effects per sub-step: {t_10b * 1e6:7.2f} us")
    print(f"encoder + gyro read + frame action:             {t_reads * 1e6:7.2f} us")
    print(f"real-time factor at 100 Hz (fixed effects):     {0.01 / t_10:7.0f} x")
    w = steady_state_wheel_speed(p, 24.0)
    print(f"steady state at 24 V: {v:.4f} m/s simulated, {w * p.wheel_radius_m:.4f} m/s analytic")


if __name__ == "__main__":
    main()
