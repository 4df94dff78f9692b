"""In the closed loop the bank and the encoder plausibility monitor agree: on a stuck
encoder the monitor stops the chair, and the bank, told so, says UNAVAILABLE and never names
a tyre (docs/diagnosis.md, "The bank and the plausibility monitor")."""

from __future__ import annotations

from afc_embedded.config import ControllerConfig
from afc_embedded.runtime.lifecycle import StopReason
from sim_plant.harness import ClosedLoop, LoopOptions

from .conftest import new_channel


def test_a_stuck_encoder_stops_the_chair_and_the_bank_names_no_tyre() -> None:
    loop = ClosedLoop(
        LoopOptions(controller=ControllerConfig(), scenario="encoder-stuck", seed=2),
        new_channel(),
    )
    try:
        loop.executor.run(until_ns=int(26.0 * 1e9))
        c = loop.controller
        assert c.lifecycle.reason is StopReason.ENCODER_IMPLAUSIBLE
        assert c.counters.plausibility >= 1
        assert c.diagnosis.bank.anomalies >= 1
        tr = c.diagnosis.trace
        assert tr is not None
        assert c.diagnosis.output.hypothesis.value == "unavailable"
        named = set(tr.decisions)
        assert named <= {"nominal", "unavailable"}, named
    finally:
        loop.close()
