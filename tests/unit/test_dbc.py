"""The DBC file against the contract in docs/architecture.md and shared/spec/protocol.md."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import cantools
import pytest
from cantools.database.can import Database

from afc_embedded.protocol import WheelchairCodec

DBC_PATH = Path(__file__).resolve().parents[2] / "dbc" / "afc_wheelchair.dbc"
NODES = {"AFC", "PLANT", "SUPERVISOR", "TESTER"}
ALL = "all"

# id, name, sender, receivers, cycle ms (None = event), E2E, signals besides E2E_CRC/Counter
CONTRACT: list[tuple[int, str, str, set[str] | str, int | None, bool, set[str]]] = [
    (0x010, "DriveCommand", "SUPERVISOR", {"AFC"}, 20, True,
     {"RunRequest", "StopRequest", "TrajectorySelect"}),
    (0x020, "MotorCommand", "AFC", {"PLANT"}, 10, True,
     {"Mode", "LeftSetpoint", "RightSetpoint"}),
    (0x030, "WheelEncoders", "PLANT", {"AFC"}, 10, True, {"LeftCount", "RightCount"}),
    (0x031, "ImuYawRate", "PLANT", {"AFC"}, 10, True, {"YawRate"}),
    (0x040, "PlantStatus", "PLANT", ALL, 100, True,
     {"DriverState", "ActiveFaults", "CommandErrors"}),
    (0x041, "ControllerStatus", "AFC", ALL, 100, True,
     {"NodeState", "ActiveController", "StopReason", "E2EErrors", "Overruns",
      "LastCycleTime"}),
    (0x100, "TrackingState", "AFC", ALL, 50, False,
     {"Page", "PoseX", "PoseY", "Heading", "XError", "YError", "HeadingError"}),
    (0x110, "FaultDiagnosis", "AFC", ALL, 100, False,
     {"Hypothesis", "Probability", "RadiusLeft", "RadiusRight"}),
    # Added by the protocol layer (protocol.md allows it): the scorer pairs it with SimTruth.
    (0x120, "ReferenceState", "AFC", ALL, 10, False, {"RefTime", "RefX", "RefY", "RefHeading"}),
    (0x700, "SimTruth", "PLANT", {"TESTER"}, 10, False, {"TruthX", "TruthY", "TruthHeading"}),
    (0x710, "FaultInject", "TESTER", {"PLANT"}, None, False,
     {"FaultType", "Wheel", "Amplitude", "Onset", "Duration", "ClearAll"}),
]  # fmt: skip

ENUMS: dict[tuple[str, str], dict[int, str]] = {
    ("DriveCommand", "TrajectorySelect"): {
        0: "KEEP", 1: "ARTEMIC", 2: "FIGURE_EIGHT", 3: "WAYPOINTS"},
    ("MotorCommand", "Mode"): {0: "BRAKE", 1: "VOLTAGE", 2: "WHEEL_VELOCITY"},
    ("PlantStatus", "DriverState"): {
        0: "OK", 1: "COMMAND_TIMEOUT_STOP", 2: "FAULT", 3: "BRAKED"},
    ("ControllerStatus", "NodeState"): {
        0: "INIT", 1: "DISARMED", 2: "RUNNING", 3: "SAFE_STOP", 4: "FAULT"},
    ("ControllerStatus", "ActiveController"): {
        0: "ANTIFRAGILE", 1: "ROBUST", 2: "ADAPTIVE", 3: "RESILIENT"},
    ("ControllerStatus", "StopReason"): {
        0: "NONE", 1: "STOP_REQUEST", 2: "DRIVE_COMMAND_LOST", 3: "ENCODER_STALE",
        4: "GYRO_STALE", 5: "NOT_FINITE", 6: "BUS_ERROR", 7: "OVERRUN", 8: "PLAUSIBILITY",
        9: "TRAJECTORY_DONE", 10: "PLANT_FAULT"},
    ("FaultDiagnosis", "Hypothesis"): {
        0: "NOMINAL", 1: "FLAT_LEFT", 2: "FLAT_RIGHT", 3: "BUMP_LEFT", 4: "BUMP_RIGHT",
        5: "SLIP", 15: "UNAVAILABLE"},
    ("FaultInject", "FaultType"): {
        0: "CLEAR", 1: "FLAT_TYRE", 2: "BUMP", 3: "SLIP", 4: "ENCODER_STUCK",
        5: "ENCODER_NOISE", 6: "ENCODER_SPIKE", 7: "ENCODER_DROPOUT", 8: "GYRO_BIAS",
        9: "FRAME_DROP", 10: "FRAME_DELAY", 11: "FRAME_DUPLICATE", 12: "FRAME_CORRUPT",
        13: "NODE_SILENT", 14: "GYRO_NOISE", 15: "GYRO_STUCK", 16: "BLOCKED"},
    ("FaultInject", "Wheel"): {0: "LEFT", 1: "RIGHT", 2: "BOTH"},
}  # fmt: skip


@pytest.fixture(scope="module")
def db() -> Database:
    loaded = cantools.database.load_file(str(DBC_PATH), strict=True)
    assert isinstance(loaded, Database)
    return loaded


def _specifics(db: Database) -> Any:
    assert db.dbc is not None
    return db.dbc


def _attr(message: Any, name: str) -> Any:
    attr = message.dbc.attributes.get(name)
    return None if attr is None else attr.value


def test_nodes(db: Database) -> None:
    assert {n.name for n in db.nodes} == NODES


def test_exactly_the_contract_messages(db: Database) -> None:
    assert sorted(m.name for m in db.messages) == sorted(row[1] for row in CONTRACT)


@pytest.mark.parametrize("row", CONTRACT, ids=[row[1] for row in CONTRACT])
def test_message_matches_contract(
    db: Database, row: tuple[int, str, str, set[str] | str, int | None, bool, set[str]]
) -> None:
    frame_id, name, sender, receivers, cycle_ms, protected, signals = row
    msg = db.get_message_by_name(name)
    assert msg.frame_id == frame_id
    assert not msg.is_extended_frame
    assert msg.length == 8
    assert msg.senders == [sender]
    expected_rx = NODES - {sender} if receivers == ALL else receivers
    assert msg.receivers == expected_rx
    for sig in msg.signals:
        assert set(sig.receivers) == expected_rx, sig.name
    assert msg.cycle_time == cycle_ms
    assert _attr(msg, "GenMsgCycleTime") == (cycle_ms or 0)
    send_types = _specifics(db).attribute_definitions["GenMsgSendType"].choices
    assert send_types[_attr(msg, "GenMsgSendType")] == ("Cyclic" if cycle_ms else "Event")
    e2e = {"E2E_CRC", "E2E_Counter"} if protected else set()
    assert {s.name for s in msg.signals} == signals | e2e
    assert bool(_attr(msg, "E2EDataIDList")) == protected


def test_attribute_definitions(db: Database) -> None:
    defs = _specifics(db).attribute_definitions
    assert defs["GenMsgCycleTime"].kind == "BO_"
    assert defs["GenMsgCycleTime"].type_name == "INT"
    assert defs["GenMsgSendType"].kind == "BO_"
    assert defs["GenMsgSendType"].type_name == "ENUM"
    assert list(defs["GenMsgSendType"].choices) == ["Cyclic", "Event"]
    assert defs["E2EDataIDList"].kind == "BO_"
    assert defs["E2EDataIDList"].type_name == "STRING"
    assert _specifics(db).attributes["Baudrate"].value == 500000


def test_ids_unique_and_stop_relevant_lowest(db: Database) -> None:
    ids = {m.name: m.frame_id for m in db.messages}
    assert len(set(ids.values())) == len(ids)
    assert all(0 <= i <= 0x7FF for i in ids.values())
    # Lower id = higher arbitration priority: stop/drive first, then feedback, then status.
    order = [row[1] for row in CONTRACT]  # the contract table is listed by priority
    assert sorted(ids, key=ids.__getitem__) == order
    stop_relevant = {"DriveCommand", "MotorCommand"}
    assert max(ids[n] for n in stop_relevant) < min(
        i for n, i in ids.items() if n not in stop_relevant
    )


def test_data_id_lists(db: Database) -> None:
    lists: dict[str, bytes] = {}
    for msg in db.messages:
        text = _attr(msg, "E2EDataIDList")
        if text:
            assert isinstance(text, str)
            assert len(text) == 32
            assert all(c in "0123456789ABCDEF" for c in text), text
            lists[msg.name] = bytes.fromhex(text)
    assert len(lists) == 6
    values = list(lists.values())
    assert len(set(values)) == len(values)
    for k in range(16):  # distinct at every counter value: masquerading always fails the CRC
        column = [v[k] for v in values]
        assert len(set(column)) == len(column), k
    for v in values:
        assert len(set(v)) == 16


def test_e2e_signal_layout(db: Database) -> None:
    for msg in db.messages:
        if not _attr(msg, "E2EDataIDList"):
            continue
        crc = msg.get_signal_by_name("E2E_CRC")
        counter = msg.get_signal_by_name("E2E_Counter")
        assert (crc.start, crc.length, crc.byte_order, crc.is_signed) == (
            0, 8, "little_endian", False)  # fmt: skip
        assert (counter.start, counter.length, counter.byte_order, counter.is_signed) == (
            8, 4, "little_endian", False)  # fmt: skip


@pytest.mark.parametrize(("key", "table"), ENUMS.items(), ids=[k[1] for k in ENUMS])
def test_value_tables(db: Database, key: tuple[str, str], table: dict[int, str]) -> None:
    sig = db.get_message_by_name(key[0]).get_signal_by_name(key[1])
    assert sig.choices is not None
    assert {int(k): str(v) for k, v in sig.choices.items()} == table
    assert sig.minimum == min(table)
    assert sig.maximum == max(table)


def test_every_signal_has_a_representable_range(db: Database) -> None:
    for msg in db.messages:
        for sig in msg.signals:
            assert sig.minimum is not None and sig.maximum is not None, sig.name
            assert sig.minimum < sig.maximum, sig.name
            raw_lo = -(2 ** (sig.length - 1)) if sig.is_signed else 0
            raw_hi = 2 ** (sig.length - 1) - 1 if sig.is_signed else 2**sig.length - 1
            scale, offset = sig.conversion.scale, sig.conversion.offset
            lo = (sig.minimum - offset) / scale
            hi = (sig.maximum - offset) / scale
            assert raw_lo <= round(lo) and round(hi) <= raw_hi, (msg.name, sig.name)


def _sig(db: Database, msg: str, sig: str) -> Any:
    return db.get_message_by_name(msg).get_signal_by_name(sig)


def test_required_ranges_and_resolutions(db: Database) -> None:
    ts = db.get_message_by_name("TrackingState")
    assert ts.is_multiplexed()
    assert ts.signal_tree == [
        {"Page": {0: ["PoseX", "PoseY", "Heading"], 1: ["XError", "YError", "HeadingError"]}}
    ]
    for name in ("PoseX", "PoseY", "XError", "YError"):
        s = _sig(db, "TrackingState", name)
        assert s.minimum <= -30 and s.maximum >= 30
        assert s.unit == "m"
    for msg, name in (("TrackingState", "Heading"), ("TrackingState", "HeadingError"),
                      ("SimTruth", "TruthHeading")):  # fmt: skip
        s = _sig(db, msg, name)
        assert s.minimum <= -math.pi and s.maximum >= math.pi
        assert s.conversion.scale <= 1e-4
        assert s.unit == "rad"
    for name in ("LeftSetpoint", "RightSetpoint"):
        s = _sig(db, "MotorCommand", name)
        assert (s.minimum, s.maximum) == (-30, 30)
        assert s.conversion.scale == pytest.approx(1e-3)
    for name in ("LeftCount", "RightCount"):
        s = _sig(db, "WheelEncoders", name)
        assert (s.length, s.is_signed, s.conversion.scale, s.minimum, s.maximum) == (
            24, False, 1, 0, 2**24 - 1)  # fmt: skip
    s = _sig(db, "ImuYawRate", "YawRate")
    assert (s.minimum, s.maximum, s.unit) == (-3.2, 3.2, "rad/s")


def _run_cantools(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cantools", *args],
        input=stdin,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_cantools_dump_lists_every_message() -> None:
    result = _run_cantools("dump", str(DBC_PATH))
    assert result.returncode == 0, result.stderr
    for row in CONTRACT:
        assert f"Name:           {row[1]}" in result.stdout


def test_cantools_decode_reads_a_candump_log(tmp_path: Path) -> None:
    codec = WheelchairCodec.from_dbc(DBC_PATH)
    frames = [
        codec.encode("DriveCommand", {"RunRequest": 1, "StopRequest": 0, "TrajectorySelect": 1}),
        codec.encode("MotorCommand", {"Mode": 2, "LeftSetpoint": 1.5, "RightSetpoint": -1.5}),
        codec.encode("TrackingState", {"Page": 1, "XError": 0.5, "YError": 0, "HeadingError": 0}),
        codec.encode("FaultInject", {"FaultType": "SLIP", "Wheel": "BOTH", "Amplitude": 0.2,
                                     "Onset": 1, "Duration": 2, "ClearAll": 0}),
    ]  # fmt: skip
    log = "".join(
        f"({1.0 + i:.6f}) vcan0 {f.arbitration_id:03X}#{f.data.hex().upper()}\n"
        for i, f in enumerate(frames)
    )
    result = _run_cantools("decode", "--single-line", str(DBC_PATH), stdin=log)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 4
    assert "DriveCommand(" in lines[0] and "TrajectorySelect: ARTEMIC" in lines[0]
    assert "Mode: WHEEL_VELOCITY" in lines[1] and "LeftSetpoint: 1.5" in lines[1]
    assert "Page: ERRORS" in lines[2] and "XError: 0.5 m" in lines[2]
    assert "FaultType: SLIP" in lines[3] and "Wheel: BOTH" in lines[3]
