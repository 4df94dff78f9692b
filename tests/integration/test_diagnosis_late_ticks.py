"""The diagnosis bank when control ticks come late (``late_ticks.py``): one tick in about
twelve a period late, as on a busy CPU. A late tick drains two periods of encoder and gyro
frames at once; a row built from them spans three periods where the bank assumes two, which
no filter explains. Before the bank was told (``enc_periods``, ``gyro_frames``), 2 % of late
ticks made the fault-free circuit name five different tyre faults and end 1.5 m off its path
with compensation on; the socketcan tier's flat-tyre test saw UNAVAILABLE to the end.
"""

from __future__ import annotations

from typing import Any

import pytest

from afc_embedded.config import ControllerConfig
from sim_plant.harness import ClosedLoop, LoopOptions

from .conftest import new_channel
from .late_ticks import LateTicks, make_ticks_late

LATE_PROBABILITY = 0.1


def _run(scenario: str, seed: int = 1) -> tuple[dict[str, Any], LateTicks, list[str]]:
    loop = ClosedLoop(
        LoopOptions(controller=ControllerConfig(), scenario=scenario, seed=seed), new_channel()
    )
    late = make_ticks_late(loop, LATE_PROBABILITY, seed)
    verdicts: list[str] = []
    feed = loop.controller.diagnosis.tick

    def watch(*args: Any) -> None:
        feed(*args)
        v = loop.controller.diagnosis.output.hypothesis.value
        if not verdicts or verdicts[-1] != v:
            verdicts.append(v)

    loop.controller.diagnosis.tick = watch  # type: ignore[method-assign,assignment]
    try:
        report = loop.run().report
    finally:
        loop.close()
    return report, late, verdicts


def test_a_late_tick_tells_the_bank_two_periods_and_two_gyro_frames() -> None:
    report, late, _ = _run("fault-free")
    assert report["stop_reason"] == "TRAJECTORY_DONE"
    assert len(late.late) >= 300  # about 1 in 12 of the circuit's 6800 ticks
    after = {i + 1 for i in late.late}
    for i, got in late.calls.items():
        if i < 100:
            continue  # the plant's first frames
        assert got == ((2, 2) if i in after else (1, 1)), (i, got)


@pytest.mark.parametrize(
    ("scenario", "named"),
    [("fault-free", ["nominal"]), ("flat-left", ["nominal", "flat-left"])],
)
def test_late_ticks_are_no_tyre_fault_and_hide_none(scenario: str, named: list[str]) -> None:
    report, _, verdicts = _run(scenario)
    assert report["stop_reason"] == "TRAJECTORY_DONE"
    assert verdicts == named  # never unavailable, never another wheel or fault
    d = report["diagnosis"]
    assert d["false_decisions"] == 0
    if scenario == "flat-left":
        assert d["delay_s"] is not None and d["delay_s"] <= 5.0  # the limit for a flat
    # The figure for a single fault with compensation on (0.10 m); fault-free holds
    # the miscalibrated figure, 0.05 m. Before the fix: 1.5 m and more.
    limit = 0.10 if scenario == "flat-left" else 0.05
    assert report["rmse_position_m"] <= limit
