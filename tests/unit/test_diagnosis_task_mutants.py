"""The diagnosis task's documented behaviour, pinned for its mutation-test survivors.

docs/diagnosis.md: every encoder sample the plausibility monitor rejects is reported to the
bank in the same control tick, before the bank sees the sample; the verdict becomes
``unavailable`` (FaultDiagnosis.Hypothesis 15) and the filters learn nothing from it.
FaultDiagnosis carries Probability in [0, 1] and the radii in [0, 0.65] m (the DBC's
ranges), never NaN or Inf. The bias-corrected gyro feeds the heading only with fault
compensation on, once the bank has settled.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import cast

import pytest

from afc_embedded.config import ControllerConfig
from afc_embedded.control.types import WheelGeometry
from afc_embedded.estimation.compensation import CompensationState
from afc_embedded.estimation.diagnosis import BankOutput, DiagnosisBank
from afc_embedded.estimation.hypotheses import Hypothesis
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.diagnosis_task import DiagnosisTask, bank_params
from afc_embedded.runtime.ports import Port


def _ports(now_ns: int, count: int) -> tuple[Port, Port]:
    enc, gyro = Port(30_000_000), Port(30_000_000)
    enc.put({"LeftCount": count, "RightCount": count}, now_ns)
    gyro.put({"YawRate": 0.0}, now_ns)
    return enc, gyro


def test_a_rejected_sample_makes_the_next_tick_say_unavailable() -> None:
    task = DiagnosisTask(ControllerConfig())
    codec = WheelchairCodec.from_dbc()
    task.tick(10_000_000, *_ports(10_000_000, 0))
    assert task.signals(codec)["Hypothesis"] != 15  # an agreeing sample: not unavailable
    task.sensor_anomaly()
    task.tick(20_000_000, *_ports(20_000_000, 5))
    # 15 is UNAVAILABLE in the DBC's FaultDiagnosis.Hypothesis value table.
    assert task.signals(codec)["Hypothesis"] == 15
    assert task.bank.anomalies == 1


class _Bank:
    """Stands in for the bank: only its ``output`` is read by ``signals`` and ``yaw_rate``."""

    def __init__(self, output: BankOutput) -> None:
        self.output = output


def _with_output(task: DiagnosisTask, **changes: object) -> DiagnosisTask:
    task.bank = cast(DiagnosisBank, _Bank(replace(task.bank.output, **changes)))  # type: ignore[arg-type]
    return task


@pytest.mark.parametrize(
    ("probability", "sent"),
    [(0.37, 0.37), (1.5, 1.0), (-0.2, 0.0), (math.nan, 0.0), (math.inf, 0.0)],
)
def test_the_probability_sent_is_within_0_and_1_and_never_nan(
    probability: float, sent: float
) -> None:
    task = _with_output(DiagnosisTask(ControllerConfig()), probability=probability)
    codec = WheelchairCodec.from_dbc()
    sig = task.signals(codec)
    assert sig["Probability"] == pytest.approx(sent)
    codec.encode("FaultDiagnosis", sig)  # a valid frame


@pytest.mark.parametrize(
    ("radius", "sent"),
    [(0.2, 0.2), (0.9, 0.65), (-0.1, 0.0), (math.nan, 0.0), (-math.inf, 0.0)],
)
def test_the_radii_sent_are_within_0_and_0_65_m_and_never_nan(radius: float, sent: float) -> None:
    task = _with_output(
        DiagnosisTask(ControllerConfig()), radius_left_m=radius, radius_right_m=0.17
    )
    codec = WheelchairCodec.from_dbc()
    sig = task.signals(codec)
    assert sig["RadiusLeft"] == pytest.approx(sent)
    assert sig["RadiusRight"] == pytest.approx(0.17)
    codec.encode("FaultDiagnosis", sig)  # a valid frame


def _gyro(rate: float | None) -> Port:
    p = Port(30_000_000)
    if rate is not None:
        p.put({"YawRate": rate}, 10)
    return p


def test_the_bias_corrected_gyro_goes_to_the_heading_only_when_compensating() -> None:
    settled = {"hypothesis": Hypothesis.NOMINAL, "settled": True, "gyro_bias_radps": 0.01}
    on = _with_output(DiagnosisTask(ControllerConfig()), **settled)
    assert on.compensate
    assert on.yaw_rate(_gyro(0.25)) == pytest.approx(0.24)  # the rate minus the bias
    assert on.yaw_rate(_gyro(None)) is None  # no gyro sample yet
    off_cfg = replace(ControllerConfig(), fault_compensation=False)
    off = _with_output(DiagnosisTask(off_cfg), **settled)
    assert off.yaw_rate(_gyro(0.25)) is None


@pytest.mark.parametrize(
    "output",
    [
        {"hypothesis": Hypothesis.NOMINAL, "settled": False},  # not settled yet
        {"hypothesis": Hypothesis.UNAVAILABLE, "settled": True},  # a sensor lies
    ],
)
def test_no_gyro_for_the_heading_before_the_bank_settles_or_while_unavailable(
    output: dict[str, object],
) -> None:
    task = _with_output(DiagnosisTask(ControllerConfig()), gyro_bias_radps=0.01, **output)
    assert task.compensate
    assert task.yaw_rate(_gyro(0.25)) is None


def test_the_learnt_geometry_is_used_only_when_compensating() -> None:
    learnt = WheelGeometry(0.16, 0.17, 0.28)
    on = DiagnosisTask(ControllerConfig())
    on._comp = CompensationState(1.0, learnt)
    assert on.geometry() is learnt
    off = DiagnosisTask(replace(ControllerConfig(), fault_compensation=False))
    off._comp = CompensationState(1.0, learnt)
    assert off.geometry() is None  # nominal


def test_the_radii_sent_are_the_banks_on_the_learnt_track_scale() -> None:
    task = _with_output(DiagnosisTask(ControllerConfig()), radius_left_m=0.2, radius_right_m=0.1)
    task._comp = CompensationState(1.1, None)
    assert task.radii() == pytest.approx((0.22, 0.11))


class _RecordingBank:
    """Records what each tick hands the bank."""

    def __init__(self, output: BankOutput) -> None:
        self.output = output
        self.steps: list[tuple[object, object, object]] = []

    def step(self, counts: object, rate: object, span: object) -> BankOutput:
        self.steps.append((counts, rate, span))
        return self.output


def test_a_tick_hands_the_bank_only_the_samples_that_came_in_it() -> None:
    task = DiagnosisTask(ControllerConfig())
    bank = _RecordingBank(task.bank.output)
    task.bank = cast(DiagnosisBank, bank)
    enc, gyro = _ports(10_000_000, 7)
    task.tick(10_000_000, enc, gyro)  # both fresh; gyro in phase by default
    task.tick(20_000_000, enc, gyro)  # nothing new at 20 ms
    assert bank.steps == [((7, 7), 0.0, None), (None, None, None)]


def test_the_bank_takes_the_chairs_nominal_geometry_and_the_diagnosis_overrides() -> None:
    base = ControllerConfig()
    cfg = replace(
        base,
        geometry=replace(
            base.geometry, wheel_radius_m=0.25, half_track_m=0.28, encoder_counts_per_rev=4096
        ),
        rates=replace(base.rates, control_period_s=0.02),
        safety=replace(base.safety, max_wheel_speed_radps=6.5),
        diagnosis={"rows_per_update": 20},
    )
    p = bank_params(cfg)
    assert (p.wheel_radius_m, p.half_track_m, p.counts_per_rev) == (0.25, 0.28, 4096)
    assert p.control_period_s == 0.02
    assert p.max_wheel_speed_radps == 6.5
    assert p.rows_per_update == 20  # the [diagnosis] override
