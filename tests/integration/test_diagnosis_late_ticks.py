"""The diagnosis bank when control ticks come late (``late_ticks.py``): one tick in about
twelve a period late, as on a busy CPU. A late tick drains two periods of encoder and gyro
frames at once (or, when the plant stalled with it, one frame over two periods); a row
built from them spans three periods where the bank assumes two, which no filter explains.
Before the bank was told (``enc_span_s``, ``gyro_in_phase``), about 2 % of ticks late made
the fault-free circuit name all four tyre faults and end 1.5 m off its path with
compensation on; the socketcan tier's flat-tyre test saw UNAVAILABLE to the end. And the
bank builds its rows when the control period is two feedback periods (a 50 Hz loop).
"""

from __future__ import annotations

from typing import Any

import pytest

from afc_embedded.config import ControllerConfig, RateConfig, SafetyConfig
from sim_plant.harness import ClosedLoop, LoopOptions

from .conftest import new_channel
from .late_ticks import LateTicks, make_ticks_late

LATE_PROBABILITY = 0.1


def _run(
    scenario: str,
    seed: int = 1,
    plant_too: bool = False,
    cfg: ControllerConfig | None = None,
    probability: float = LATE_PROBABILITY,
) -> tuple[dict[str, Any], LateTicks, list[str]]:
    opts = LoopOptions(controller=cfg or ControllerConfig(), scenario=scenario, seed=seed)
    loop = ClosedLoop(opts, new_channel())
    late = make_ticks_late(loop, probability, seed, plant_too)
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


@pytest.mark.parametrize("plant_too", [False, True], ids=["controller-late", "both-stall"])
def test_a_late_tick_tells_the_bank_two_periods_and_no_gyro_in_phase(plant_too: bool) -> None:
    report, late, _ = _run("fault-free", plant_too=plant_too)
    assert report["stop_reason"] == "TRAJECTORY_DONE"
    assert len(late.late) >= 300  # about 1 in 12 of the circuit's 6800 ticks
    after = {i + 1 for i in late.late}
    # A late controller tick drains 2 encoder frames (20 ms) and 2 gyro frames; after a
    # stall of both, one frame of each, the encoder's over 20 ms (its counter skipped one).
    late_call = (0.020, plant_too)
    for i, (span, in_phase) in late.calls.items():
        if i < 100:
            continue  # the plant's first frames
        want = late_call if i in after else (0.010, True)
        assert span == pytest.approx(want[0], abs=1e-9) and in_phase is want[1], (i, span)


@pytest.mark.parametrize("plant_too", [False, True], ids=["controller-late", "both-stall"])
@pytest.mark.parametrize(
    ("scenario", "named"),
    [("fault-free", ["nominal"]), ("flat-left", ["nominal", "flat-left"])],
)
def test_late_ticks_are_no_tyre_fault_and_hide_none(
    scenario: str, named: list[str], plant_too: bool
) -> None:
    report, _, verdicts = _run(scenario, plant_too=plant_too)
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


def test_a_50_hz_loop_over_10_ms_feedback_still_builds_rows_and_names_the_flat() -> None:
    # Two encoder and two gyro frames every control tick is this loop's normal.
    cfg = ControllerConfig(
        rates=RateConfig(control_period_s=0.020, outer_period_s=0.060),
        safety=SafetyConfig(encoder_timeout_s=0.060, gyro_timeout_s=0.060),
    )
    report, _, verdicts = _run("flat-left", cfg=cfg, probability=0.0)
    assert report["stop_reason"] == "TRAJECTORY_DONE"
    assert verdicts == ["nominal", "flat-left"]
    assert report["diagnosis"]["delay_s"] <= 5.0
