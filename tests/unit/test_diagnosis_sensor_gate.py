"""The bank and the node's encoder plausibility monitor never contradict each other.

When the monitor rejects an encoder sample, the node tells the bank
(``DiagnosisTask.sensor_anomaly``): the bank's verdict is UNAVAILABLE (a lying sensor, no
tyre verdict), it learns nothing from the rejected sample, and it judges again only after
3 s of driving on agreeing sensors (docs/diagnosis.md, "The bank and the plausibility
monitor").
"""

from __future__ import annotations

from afc_embedded.estimation.diagnosis import DiagnosisBank
from afc_embedded.estimation.hypotheses import Hypothesis
from tests.unit.test_diagnosis_bank import DT, drive, flat, no_fault


def test_an_anomaly_makes_the_verdict_unavailable_and_freezes_learning() -> None:
    data = drive(20.0)
    bank = DiagnosisBank()
    at = int(8.0 / DT)
    for counts, gyro, _ in data[:at]:
        bank.step(counts, gyro)
    assert bank.output.hypothesis is Hypothesis.NOMINAL
    used = bank.output.rows_used
    out = bank.sensor_anomaly()
    assert out.hypothesis is Hypothesis.UNAVAILABLE
    assert out.probability == 0.0
    assert bank.anomalies == 1
    # The next 2.9 s of agreeing sensors: still UNAVAILABLE, and no row is learnt from.
    for counts, gyro, _ in data[at : at + int(2.9 / DT)]:
        assert bank.step(counts, gyro).hypothesis is Hypothesis.UNAVAILABLE
    assert bank.output.rows_used == used
    # After 3 s of agreement (and one update to judge) the bank is back to NOMINAL.
    for counts, gyro, _ in data[at + int(2.9 / DT) : at + int(3.5 / DT)]:
        bank.step(counts, gyro)
    assert bank.output.hypothesis is Hypothesis.NOMINAL
    assert bank.output.rows_used > used


def test_no_tyre_verdict_while_the_monitor_keeps_rejecting() -> None:
    # A flat left tyre from 10 s, but the monitor rejects a sample every second from 9 s:
    # the bank may not name the flat while it is told the encoders lie.
    data = drive(20.0, flat, no_fault)
    bank = DiagnosisBank()
    seen = set()
    for k, (counts, gyro, t) in enumerate(data):
        if t >= 9.0 and k % int(1.0 / DT) == 0:
            bank.sensor_anomaly()
        out = bank.step(counts, gyro)
        if t >= 9.0:
            seen.add(out.hypothesis)
    assert seen == {Hypothesis.UNAVAILABLE}
