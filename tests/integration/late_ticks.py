"""Late control ticks in the lock-step loop: what a busy CPU does to a real controller.

A tick that comes one period late finds two periods of sensor frames queued: two
``WheelEncoders`` and two ``ImuYawRate`` frames in one drain, with no empty tick before
them. On the socketcan tier's VM this happens every few seconds (its stall witness logs
wake-ups up to about 1.4 control periods late at K = 6).
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

from afc_embedded.runtime.ports import Port
from sim_plant.harness import ClosedLoop


@dataclass
class LateTicks:
    """Which control ticks were late (by index), and every ``DiagnosisTask.tick`` call's
    ``(enc_periods, gyro_frames)`` by the index of the tick that made it."""

    late: list[int] = field(default_factory=list)
    calls: dict[int, tuple[int, int]] = field(default_factory=dict)


def make_ticks_late(loop: ClosedLoop, probability: float, seed: int) -> LateTicks:
    """With ``probability`` per tick, and never within 3 ticks of the last one (so that no
    stream goes stale: that would be a stop, not a late tick), a control tick does nothing
    and the next one drains what both would have read."""
    task = loop.controller.scheduler.task("control")
    diag = loop.controller.diagnosis
    run_tick, feed = task.fn, diag.tick
    rng = random.Random(seed)
    out = LateTicks()
    state = {"index": -1, "since": 1 << 30}

    def tick(now_ns: int) -> None:
        state["index"] += 1
        state["since"] += 1
        if state["since"] >= 3 and rng.random() < probability:
            state["since"] = 0
            out.late.append(state["index"])
            return
        run_tick(now_ns)

    def spy(
        now_ns: int, encoders: Port, gyro: Port, enc_periods: int = 1, gyro_frames: int = 1
    ) -> None:
        out.calls[state["index"]] = (enc_periods, gyro_frames)
        feed(now_ns, encoders, gyro, enc_periods, gyro_frames)

    task.fn = tick
    diag.tick = spy  # type: ignore[method-assign]
    return out
