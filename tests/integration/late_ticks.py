"""Late control ticks in the lock-step loop: what a busy CPU does to a real controller.

A tick that comes one period late finds two periods of sensor frames queued: two
``WheelEncoders`` and two ``ImuYawRate`` frames in one drain, with no empty tick before
them. When the whole machine stalls, the plant misses the same activation: its next frame
then spans two periods (its E2E counter follows the 10 ms grid), one frame of each stream.
On the socketcan tier's VM both happen every few seconds (its stall witness logs wake-ups
up to about 1.4 control periods late at K = 6).
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

from afc_embedded.runtime.ports import Port
from sim_plant.harness import ClosedLoop


@dataclass
class LateTicks:
    """Which control ticks were late (by index), and every ``DiagnosisTask.tick`` call's
    ``(enc_span_s, gyro_in_phase)`` by the index of the tick that made it."""

    late: list[int] = field(default_factory=list)
    calls: dict[int, tuple[float | None, bool]] = field(default_factory=dict)


def make_ticks_late(
    loop: ClosedLoop, probability: float, seed: int, plant_too: bool = False
) -> LateTicks:
    """With ``probability`` per tick, and never within 3 ticks of the last one (so that no
    stream goes stale: that would be a stop, not a late tick), a control tick does nothing
    and the next one drains what both would have read. ``plant_too``: the plant misses
    the same activation (a stall of the whole machine)."""
    ctl = loop.controller.scheduler.task("control")
    diag = loop.controller.diagnosis
    run_tick, feed = ctl.fn, diag.tick
    rng = random.Random(seed)
    out = LateTicks()
    state = {"index": -1, "since": 1 << 30, "late_ns": -1}

    def decide(now_ns: int) -> None:
        state["index"] += 1
        state["since"] += 1
        if state["since"] >= 3 and rng.random() < probability:
            state["since"], state["late_ns"] = 0, now_ns
            out.late.append(state["index"])

    def control_tick(now_ns: int) -> None:
        if not plant_too:
            decide(now_ns)
        if state["late_ns"] != now_ns:
            run_tick(now_ns)

    if plant_too:
        # The plant runs first at equal deadlines (ClosedLoop's executor order).
        plant = loop.plant.scheduler.task("physics")
        run_plant = plant.fn

        def plant_tick(now_ns: int) -> None:
            decide(now_ns)
            if state["late_ns"] != now_ns:
                run_plant(now_ns)

        plant.fn = plant_tick

    def spy(
        now_ns: int,
        encoders: Port,
        gyro: Port,
        enc_span_s: float | None = None,
        gyro_in_phase: bool = True,
    ) -> None:
        out.calls[state["index"]] = (enc_span_s, gyro_in_phase)
        feed(now_ns, encoders, gyro, enc_span_s, gyro_in_phase)

    ctl.fn = control_tick
    diag.tick = spy  # type: ignore[method-assign]
    return out
