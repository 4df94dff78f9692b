"""The diagnosis task value by value: the FaultDiagnosis signals clamped to the DBC's ranges,
the bank's parameters from the configuration, the radii on the learnt scale, the trace."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from afc_embedded.config import ControllerConfig, GeometryConfig, RateConfig, SafetyConfig
from afc_embedded.control.types import WheelGeometry
from afc_embedded.errors import ConfigError
from afc_embedded.estimation.compensation import CompensationState
from afc_embedded.estimation.diagnosis import BankOutput
from afc_embedded.estimation.hypotheses import Hypothesis
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.diagnosis_task import DiagnosisTask, bank_params
from afc_embedded.runtime.ports import Port

CODEC = WheelchairCodec.from_dbc()


def _signals(probability: float, rl: float, rr: float) -> dict[str, float | int]:
    task = DiagnosisTask(ControllerConfig())
    task.bank._out = BankOutput(  # what the bank would say
        hypothesis=Hypothesis.FLAT_LEFT,
        probability=probability,
        probabilities=(0.1, 0.9),
        radius_left_m=rl,
        radius_right_m=rr,
        gyro_bias_radps=0.0,
    )
    return task.signals(CODEC)


def test_in_range_values_go_on_the_bus_unchanged() -> None:
    sig = _signals(0.4, 0.29, 0.31)
    # 1 is FLAT_LEFT in the DBC's FaultDiagnosis.Hypothesis value table.
    assert sig == {"Hypothesis": 1, "Probability": 0.4, "RadiusLeft": 0.29, "RadiusRight": 0.31}


def test_values_are_clamped_to_the_dbc_ranges() -> None:
    # DBC: Probability [0|1], RadiusLeft/RadiusRight [0|0.65] m.
    sig = _signals(1.7, 0.9, -0.2)
    assert (sig["Probability"], sig["RadiusLeft"], sig["RadiusRight"]) == (1.0, 0.65, 0.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_non_finite_value_goes_on_the_bus_as_zero(bad: float) -> None:
    sig = _signals(bad, bad, bad)
    assert (sig["Probability"], sig["RadiusLeft"], sig["RadiusRight"]) == (0.0, 0.0, 0.0)


def test_the_radii_are_reported_on_the_learnt_track_scale() -> None:
    task = DiagnosisTask(ControllerConfig())
    task._comp = CompensationState(scale=1.25)
    o = task.bank.output
    assert task.radii() == (o.radius_left_m * 1.25, o.radius_right_m * 1.25)


def test_bank_parameters_come_from_the_configured_chair() -> None:
    cfg = replace(
        ControllerConfig(),
        geometry=GeometryConfig(
            wheel_radius_m=0.25, half_track_m=0.28, encoder_counts_per_rev=4096
        ),
        rates=replace(RateConfig(), control_period_s=0.02),
        safety=replace(SafetyConfig(), max_wheel_speed_radps=6.0),
    )
    p = bank_params(cfg)
    assert (p.wheel_radius_m, p.half_track_m, p.counts_per_rev) == (0.25, 0.28, 4096)
    assert (p.control_period_s, p.max_wheel_speed_radps) == (0.02, 6.0)


def test_an_unknown_diagnosis_key_names_itself_and_the_known_ones() -> None:
    cfg = replace(ControllerConfig(), diagnosis={"no_such_key": 1.0})
    with pytest.raises(ConfigError, match=r"unknown key\(s\) no_such_key; expected .*settle_s"):
        bank_params(cfg)


def test_trace_false_keeps_no_trace_and_the_default_keeps_one() -> None:
    assert DiagnosisTask(ControllerConfig(), trace=False).trace is None
    assert DiagnosisTask(ControllerConfig()).trace is not None


def test_the_trace_has_one_entry_per_bank_update_at_its_time() -> None:
    task = DiagnosisTask(ControllerConfig())
    enc, gyro = Port(30_000_000), Port(30_000_000)
    t0 = 5_000_000_000
    updates: list[float] = []
    last: BankOutput | None = None  # the first tick's output is the trace's first entry
    for k in range(100):
        now = t0 + k * 10_000_000
        enc.put({"LeftCount": 40 * k, "RightCount": 40 * k}, now)
        gyro.put({"YawRate": 0.0}, now)
        task.tick(now, enc, gyro)
        if k % 3 == 2:  # a tick with no new sample: no update
            task.tick(now + 5_000_000, enc, gyro)
        if task.output is not last:
            last = task.output
            updates.append(k * 0.01)
    tr = task.trace
    assert tr is not None and len(updates) > 3
    assert tr.t_s == pytest.approx(updates, abs=1e-12)
    assert len(tr.probabilities) == len(tr.decisions) == len(tr.radii) == len(updates)
    assert tr.probabilities[-1] == task.output.probabilities
    assert tr.decisions[-1] == task.output.hypothesis.value
    assert tr.radii[-1] == task.radii()


def test_a_tick_without_a_new_encoder_sample_keeps_diagnosis_on() -> None:
    task = DiagnosisTask(ControllerConfig())
    fed: list[object] = []
    step = task.bank.step

    def spy_step(counts: object, *a: object) -> BankOutput:
        fed.append(counts)
        return step(counts, *a)  # type: ignore[arg-type]

    task.bank.step = spy_step  # type: ignore[method-assign,assignment]
    enc, gyro = Port(30_000_000), Port(30_000_000)
    for k in range(5):
        now = k * 10_000_000
        if k != 2:  # tick 2 brings no encoder frame
            enc.put({"LeftCount": 10 * k, "RightCount": 10 * k}, now)
        gyro.put({"YawRate": 0.0}, now)
        task.tick(now, enc, gyro)
    assert fed == [(0, 0), (10, 10), None, (30, 30), (40, 40)]  # the old sample is not fed again
    assert not task.failed and task.compensate


def _settled(task: DiagnosisTask, hypothesis: Hypothesis, settled: bool = True) -> None:
    task.bank._out = BankOutput(
        hypothesis=hypothesis,
        probability=0.9,
        probabilities=(0.9, 0.1),
        radius_left_m=0.3,
        radius_right_m=0.3,
        gyro_bias_radps=0.1,
        settled=settled,
    )


def test_the_yaw_rate_for_the_heading_is_the_gyro_less_its_bias_once_settled() -> None:
    task = DiagnosisTask(ControllerConfig())
    gyro = Port(30_000_000)
    gyro.put({"YawRate": 0.5}, 10)
    _settled(task, Hypothesis.NOMINAL)
    assert task.yaw_rate(gyro) == pytest.approx(0.4)
    assert task.yaw_rate(Port(30_000_000)) is None  # no gyro frame yet
    _settled(task, Hypothesis.NOMINAL, settled=False)
    assert task.yaw_rate(gyro) is None
    _settled(task, Hypothesis.UNAVAILABLE)
    assert task.yaw_rate(gyro) is None
    _settled(task, Hypothesis.NOMINAL)
    task.compensate = False
    assert task.yaw_rate(gyro) is None


def test_no_compensation_no_geometry() -> None:
    learnt = CompensationState(1.0, WheelGeometry(0.28, 0.3, 0.3))
    off = DiagnosisTask(replace(ControllerConfig(), fault_compensation=False))
    off._comp = learnt
    assert off.geometry() is None
    on = DiagnosisTask(ControllerConfig())
    on._comp = learnt
    assert on.geometry() == WheelGeometry(0.28, 0.3, 0.3)


def test_a_rejected_encoder_sample_makes_the_next_tick_unavailable_then_only_that_one() -> None:
    task = DiagnosisTask(ControllerConfig())
    calls: list[str] = []
    step, anomaly = task.bank.step, task.bank.sensor_anomaly

    def spy_step(*a: object) -> BankOutput:
        calls.append("step")
        return step(*a)  # type: ignore[arg-type]

    def spy_anomaly() -> BankOutput:
        calls.append("anomaly")
        return anomaly()

    task.bank.step = spy_step  # type: ignore[method-assign,assignment]
    task.bank.sensor_anomaly = spy_anomaly  # type: ignore[method-assign]
    enc, gyro = Port(30_000_000), Port(30_000_000)
    for k in range(4):
        now = k * 10_000_000
        enc.put({"LeftCount": 10 * k, "RightCount": 10 * k}, now)
        gyro.put({"YawRate": 0.0}, now)
        if k == 1:
            task.sensor_anomaly()
        task.tick(now, enc, gyro)
    assert calls == ["step", "anomaly", "step", "step"]
    assert task.output.hypothesis is Hypothesis.UNAVAILABLE  # the bank's answer to it
    assert not task.failed


def test_the_compensated_geometry_is_that_of_the_configured_chair() -> None:
    """On a chair that is not the default 0.30/0.30 m one, the geometry handed to the
    odometry while the bank settles on NOMINAL is the configured chair's: radius 0.25 m,
    half track 0.28 m (a learnt scale of 1 when the bank sees the configured radius)."""
    cfg = replace(
        ControllerConfig(),
        geometry=GeometryConfig(
            wheel_radius_m=0.25, half_track_m=0.28, encoder_counts_per_rev=4096
        ),
    )
    task = DiagnosisTask(cfg)
    nominal = BankOutput(
        hypothesis=Hypothesis.NOMINAL,
        probability=0.95,
        probabilities=(0.95, 0.05),
        radius_left_m=0.25,
        radius_right_m=0.25,
        gyro_bias_radps=0.0,
        moving=True,
        settled=True,
    )
    task.bank.step = lambda *a, **k: nominal  # type: ignore[method-assign]
    t_ns = 0
    for _ in range(50):  # half a second of ticks: the track scale has settled
        t_ns += 10_000_000
        task.tick(t_ns, Port(timeout_ns=30_000_000), Port(timeout_ns=30_000_000))
    g = task.geometry()
    assert g is not None
    assert (g.radius_left_m, g.radius_right_m, g.half_track_m) == pytest.approx((0.25, 0.25, 0.28))
