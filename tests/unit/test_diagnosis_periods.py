"""The bank's rows from samples one control period apart only (``DiagnosisBank.step(
span_s=)``) and the task's gyro pairing (``DiagnosisTask.tick(enc_span_s=, gyro_in_phase=)``).

A control tick that comes a period late reads two encoder frames and two gyro frames at
once; the ports keep the newest of each. Counts that span two periods taken as one give a
wheel speed half again too high in the centred difference: a row no filter explains.
"""

from __future__ import annotations

import math
from typing import Any

from afc_embedded.config import ControllerConfig
from afc_embedded.estimation.diagnosis import DiagnosisBank
from afc_embedded.estimation.hypotheses import Hypothesis
from afc_embedded.runtime.diagnosis_task import DiagnosisTask
from afc_embedded.runtime.ports import Port

from .test_diagnosis_bank import ONSET, changes, drive, flat, no_fault

LATE_EVERY = 9  # one tick in nine is late


def _late(bank: DiagnosisBank, data: Any, tell: bool) -> list[tuple[float, Hypothesis]]:
    """Feed ``data`` with every LATE_EVERY-th tick late: nothing that tick, and the next
    one brings the newest counts and gyro, over two periods (``tell``: says so)."""
    out = []
    for i, (counts, gyro, t) in enumerate(data):
        if i % LATE_EVERY == 0 and i > 0:
            continue  # the late tick: read nothing yet, and no empty tick for the bank
        late = i % LATE_EVERY == 1 and i > 1
        span = 0.020 if late and tell else 0.010
        out.append((t, bank.step(counts, gyro, span).hypothesis))
    return out


def test_counts_over_two_periods_make_no_row_and_nothing_is_gated() -> None:
    told, blind = DiagnosisBank(), DiagnosisBank()
    data = drive(40.0)
    dec = _late(told, data, tell=True)
    _late(blind, data, tell=False)
    assert changes(dec) == []
    assert told.output.rows_gated == 0
    assert told.output.rows_used > 0
    # The same ticks taken as one period each: rows no filter explains (the defect).
    assert blind.output.rows_gated > 100


def test_a_flat_is_still_named_with_late_ticks() -> None:
    bank = DiagnosisBank()
    dec = _late(bank, drive(40.0, flat, no_fault), tell=True)
    ch = changes(dec)
    assert [h for _, h in ch] == [Hypothesis.FLAT_LEFT], ch
    assert ch[0][0] - ONSET <= 5.0
    assert bank.output.rows_gated == 0


def test_the_speed_limit_of_a_sample_scales_with_its_periods() -> None:
    # 8 rad/s is the node's limit: 0.08 rad per 10 ms period. 0.12 rad is 6 rad/s over
    # two periods (plausible) but 12 rad/s over one (not: gated, no row from it).
    per_rad = 32768 / (2.0 * math.pi)
    step = round(0.12 * per_rad)
    for span_s, gated in ((0.020, 0), (0.010, 1), (None, 1)):
        bank = DiagnosisBank()
        bank.step((0, 0), 0.0)
        bank.step((step, step), 0.0, span_s)
        assert bank.rows_gated == gated, span_s


class _Spy:
    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []

    def __call__(self, *args: Any) -> Any:
        self.calls.append(args)
        return self.bank_out

    bank_out: Any = None


def _task_tick(enc_span_s: float, gyro_in_phase: bool) -> tuple[Any, ...]:
    task = DiagnosisTask(ControllerConfig())
    spy = _Spy()
    spy.bank_out = task.bank.output
    task.bank.step = spy  # type: ignore[method-assign,assignment]
    enc, gyro = Port(30_000_000), Port(30_000_000)
    enc.put({"LeftCount": 5, "RightCount": 7}, 10)
    gyro.put({"YawRate": 0.25}, 10)
    task.tick(10, enc, gyro, enc_span_s, gyro_in_phase)
    assert len(spy.calls) == 1
    return spy.calls[0]


def test_the_task_passes_the_span_and_an_in_phase_gyro_on() -> None:
    assert _task_tick(0.010, True) == ((5, 7), 0.25, 0.010)
    assert _task_tick(0.020, True) == ((5, 7), 0.25, 0.020)


def test_a_gyro_out_of_phase_gives_the_bank_no_gyro() -> None:
    # After a late tick the newest of two gyro frames does not pair with the counts.
    assert _task_tick(0.010, False) == ((5, 7), None, 0.010)


def test_one_sample_over_exactly_one_control_period_makes_rows() -> None:
    # A float sum of feedback periods (2 x 5 ms) is one 10 ms period; 1 % off is not.
    data = drive(5.0)
    for span, rows in ((0.005 + 0.005, True), (0.0101, False)):
        bank = DiagnosisBank()
        for counts, gyro, _ in data:
            bank.step(counts, gyro, span)
        assert (bank.output.rows_used > 0) is rows, span
