"""The diagnosis bank in the running closed loop: FaultDiagnosis on the bus (decoded with
cantools from the DBC alone), a flat tyre injected at run time with a FaultInject frame,
a recorded run replayed into a fresh bank, and the demo's report and plot."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import can
import cantools
import pytest

from afc_embedded.config import ControllerConfig
from afc_embedded.estimation.diagnosis import DiagnosisBank
from sim_plant.harness import ClosedLoop, LoopOptions

from .conftest import new_channel

DBC_PATH = Path(__file__).resolve().parents[2] / "dbc" / "afc_wheelchair.dbc"
_DB = cantools.database.load_file(str(DBC_PATH))
assert isinstance(_DB, cantools.database.can.Database)
DBC = _DB


def _diagnosis_frames(bus: can.BusABC) -> list[tuple[float, dict[str, Any]]]:
    """Every FaultDiagnosis frame waiting on ``bus``, decoded by cantools from the DBC."""
    msg_def = DBC.get_message_by_name("FaultDiagnosis")
    out = []
    while (m := bus.recv(timeout=0.0)) is not None:
        if m.arbitration_id == msg_def.frame_id:
            decoded = msg_def.decode(bytes(m.data), decode_choices=True)
            assert isinstance(decoded, dict)
            out.append((m.timestamp, dict(decoded)))
    return out


def _loop(scenario: str, **kw: Any) -> tuple[ClosedLoop, can.BusABC, str]:
    ch = new_channel()
    loop = ClosedLoop(LoopOptions(controller=ControllerConfig(), scenario=scenario, **kw), ch)
    listener = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    return loop, listener, ch


def _run_until(loop: ClosedLoop, t_s: float) -> None:
    loop.executor.run(until_ns=int(t_s * 1e9))


def test_fault_diagnosis_every_100_ms_decodable_from_the_dbc() -> None:
    loop, listener, _ = _loop("fault-free")
    try:
        _run_until(loop, 6.0)
        frames = _diagnosis_frames(listener)
    finally:
        loop.close()
        listener.shutdown()
    # 6 s at 100 ms: 60 frames (the first goes out half a period in).
    assert 59 <= len(frames) <= 61
    last = frames[-1][1]
    assert str(last["Hypothesis"]) == "NOMINAL"
    assert 0.0 <= last["Probability"] <= 1.0
    assert last["RadiusLeft"] == pytest.approx(0.30, abs=0.005)
    assert last["RadiusRight"] == pytest.approx(0.30, abs=0.005)


def test_flat_tyre_injected_at_run_time_is_named_within_5_s() -> None:
    loop, listener, ch = _loop("fault-free")
    tester = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    inject_at = 12.0
    try:
        _run_until(loop, inject_at)
        _diagnosis_frames(listener)  # drop what came before the injection
        inject = DBC.get_message_by_name("FaultInject")
        data = inject.encode(
            {
                "FaultType": "FLAT_TYRE",
                "Wheel": "LEFT",
                "ClearAll": 0,
                "Amplitude": 0.04,
                "Onset": 0.0,
                "Duration": 0.0,
            }
        )
        tester.send(can.Message(arbitration_id=inject.frame_id, data=data, is_extended_id=False))
        _run_until(loop, inject_at + 8.0)
        frames = _diagnosis_frames(listener)
        assert loop.plant.counters.faults_injected == 1
    finally:
        loop.close()
        listener.shutdown()
        tester.shutdown()
    names = [str(f[1]["Hypothesis"]) for f in frames]
    # The decision that names it and holds to the end: the first frame of the final run of
    # FLAT_LEFT frames. 10 frames per second after the injection.
    assert names[-1] == "FLAT_LEFT", names
    k = len(names) - 1
    while k > 0 and names[k - 1] == "FLAT_LEFT":
        k -= 1
    delay_s = (k + 1) * 0.1
    assert delay_s <= 5.0, (delay_s, names)
    assert frames[-1][1]["RadiusLeft"] < 0.29  # the estimate follows the tyre down


def test_a_recorded_run_replays_to_the_same_decisions() -> None:
    loop, listener, _ = _loop("bump-right", duration_s=26.0)
    recorded: list[tuple[tuple[int, int] | None, float | None, float | None]] = []
    task = loop.controller.diagnosis
    orig = task.bank.step

    def record(
        counts: tuple[int, int] | None, rate: float | None, span_s: float | None = None
    ) -> Any:
        recorded.append((counts, rate, span_s))
        return orig(counts, rate, span_s)

    task.bank.step = record  # type: ignore[method-assign,assignment]
    try:
        loop.run()
    finally:
        loop.close()
        listener.shutdown()
    live = task.trace.decisions if task.trace is not None else []
    assert live[-1] == "bump-right"
    bank = DiagnosisBank(task.params)
    replay = []
    last = None
    for counts, rate, span_s in recorded:
        out = bank.step(counts, rate, span_s)
        if out is not last:
            replay.append(out.hypothesis.value)
            last = out
    assert replay == live


def test_demo_report_has_the_diagnosis_and_the_plot_its_panel(tmp_path: Path) -> None:
    from sim_plant import demo

    out = tmp_path / "r.json"
    png = tmp_path / "r.png"
    code = demo.main(
        [
            "--scenario",
            "bump-right",
            "--duration",
            "26",
            "--json",
            str(out),
            "--plot",
            str(png),
            "--no-progress",
            "-q",
        ]
    )
    assert code == 0
    d = json.loads(out.read_text())["diagnosis"]
    assert d["hypothesis"] == "bump-right"
    assert d["delay_s"] is not None and 0.0 < d["delay_s"] <= 3.0
    assert d["false_decisions"] == 0
    assert set(d["radius_error_m"]) == {"left", "right"}
    assert abs(d["radius_error_m"]["left"]) < 0.003
    assert png.stat().st_size > 10_000
