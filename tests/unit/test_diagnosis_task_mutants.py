"""The diagnosis task's documented behaviour, pinned for its mutation-test survivors.

docs/diagnosis.md: every encoder sample the plausibility monitor rejects is reported to the
bank in the same control tick, before the bank sees the sample; the verdict becomes
``unavailable`` (FaultDiagnosis.Hypothesis 15) and the filters learn nothing from it.
"""

from __future__ import annotations

from afc_embedded.config import ControllerConfig
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.diagnosis_task import DiagnosisTask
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
