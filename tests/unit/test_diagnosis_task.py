"""The node's diagnosis task: a bank that raises turns diagnosis off, never the node."""

from __future__ import annotations

from afc_embedded.config import ControllerConfig
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.diagnosis_task import DiagnosisTask
from afc_embedded.runtime.ports import Port


def test_a_raising_bank_switches_diagnosis_and_compensation_off() -> None:
    task = DiagnosisTask(ControllerConfig())
    assert task.compensate

    def boom(*_: object) -> None:
        raise RuntimeError("injected")

    task.bank.step = boom  # type: ignore[method-assign,assignment]
    enc, gyro = Port(30_000_000), Port(30_000_000)
    enc.put({"LeftCount": 0, "RightCount": 0}, 10)
    gyro.put({"YawRate": 0.0}, 10)
    task.tick(10, enc, gyro)  # must not raise
    assert task.failed and not task.compensate
    assert task.geometry() is None and task.yaw_rate(gyro) is None
    codec = WheelchairCodec.from_dbc()
    sig = task.signals(codec)
    # 15 is UNAVAILABLE in the DBC's FaultDiagnosis.Hypothesis value table.
    assert sig["Hypothesis"] == 15
    codec.encode("FaultDiagnosis", sig)  # and it is a valid frame
