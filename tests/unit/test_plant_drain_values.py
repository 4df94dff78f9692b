"""The simulated chair's receive side, value by value: what a MotorCommand sets, when the
E2E window is widened, what the frame tap and the log see, and when scenario time starts
(fault onsets count from the start of motion, not from power-up)."""

from __future__ import annotations

import itertools
import logging
import os
from collections.abc import Iterator

import can
import pytest

from afc_embedded.protocol.codec import FrameClass, WheelchairCodec
from sim_plant.model import ChairParams
from sim_plant.node import MODE_BRAKE, MODE_VOLTAGE, PlantNode
from sim_plant.scenario import load_scenario

MS = 1_000_000
_n = itertools.count()


class _Rig:
    def __init__(self, scenario: str = "fault-free") -> None:
        ch = f"plant-drain-{os.getpid()}-{next(_n)}"
        self.bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        self.peer = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        self.codec = WheelchairCodec.from_dbc()
        p = ChairParams()
        self.node = PlantNode(self.bus, self.codec, p, load_scenario(scenario).fault_set(p))
        self.tx = WheelchairCodec.from_dbc()

    def command(self, mode: int, left: float, right: float | None = None) -> None:
        r = left if right is None else right
        self.peer.send(
            self.tx.encode("MotorCommand", {"Mode": mode, "LeftSetpoint": left, "RightSetpoint": r})
        )

    def no_data(self) -> int:
        return self.codec.counters[("MotorCommand", FrameClass.NO_NEW_DATA)]

    def close(self) -> None:
        self.bus.shutdown()
        self.peer.shutdown()


@pytest.fixture
def rig() -> Iterator[_Rig]:
    r = _Rig()
    yield r
    r.close()


def test_a_command_is_kept_with_its_receive_time(rig: _Rig) -> None:
    rig.command(MODE_BRAKE, 0.0)
    rig.node._tick(0)
    rig.command(MODE_VOLTAGE, 12.0, -6.0)
    rig.node._tick(10 * MS)
    assert rig.node._cmd == (MODE_VOLTAGE, 12.0, -6.0)
    assert rig.node._cmd_rx_ns == 10 * MS
    assert rig.node._volts == (12.0, -6.0)  # BRAKE first cleared the latch


def test_voltage_before_any_brake_stays_latched_at_zero(rig: _Rig) -> None:
    rig.command(MODE_VOLTAGE, 12.0)
    rig.node._tick(0)
    assert rig.node._volts == (0.0, 0.0)
    rig.command(MODE_VOLTAGE, 12.0)
    rig.node._tick(10 * MS)
    assert rig.node._volts == (0.0, 0.0)  # VOLTAGE does not clear the latch
    rig.command(MODE_BRAKE, 0.0)
    rig.node._tick(20 * MS)
    rig.command(MODE_VOLTAGE, 12.0)
    rig.node._tick(30 * MS)
    assert rig.node._volts == (12.0, 12.0)


def test_the_e2e_window_widens_only_on_ticks_without_a_command(rig: _Rig) -> None:
    rig.command(MODE_BRAKE, 0.0)
    rig.node._tick(0)
    assert rig.no_data() == 0
    rig.node._tick(10 * MS)  # nothing came
    assert rig.no_data() == 1
    rig.command(MODE_BRAKE, 0.0)
    rig.node._tick(20 * MS)
    assert rig.no_data() == 1
    inject = rig.tx.encode(
        "FaultInject",
        {
            "FaultType": 0,
            "Wheel": 0,
            "Amplitude": 0.0,
            "Onset": 0.0,
            "Duration": 0.0,
            "ClearAll": 1,
        },
    )
    rig.peer.send(inject)  # a frame, but not a command: still no new MotorCommand
    rig.node._tick(30 * MS)
    assert rig.no_data() == 2


def test_the_frame_tap_sees_every_frame_the_plant_reads(rig: _Rig) -> None:
    seen: list[int] = []
    rig.node.frame_tap = lambda m: seen.append(m.arbitration_id)
    rig.command(MODE_BRAKE, 0.0)
    rig.command(MODE_BRAKE, 0.0)
    rig.node._drain(0)
    assert seen == [rig.tx.frame_id("MotorCommand")] * 2


def test_a_receive_failure_is_logged_and_a_good_read_is_not(
    rig: _Rig, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.ERROR, logger="sim_plant"):
        rig.node._drain(0)
        assert not [r for r in caplog.records if "receive failed" in r.getMessage()]

        def broken(timeout: float | None = None) -> can.Message | None:
            raise can.CanOperationError("bus gone")

        rig.node.bus.recv = broken  # type: ignore[method-assign]
        rig.node._drain(10 * MS)
    msgs = [r.getMessage() for r in caplog.records if "receive failed" in r.getMessage()]
    assert msgs == ["plant: receive failed: bus gone"]


def test_fault_onsets_count_from_the_start_of_motion() -> None:
    # flat-left: onset 20 s of tracking. Parked braked for 2 s first, the tyre starts to go
    # flat 20 s after the chair first moves, at 22 s of plant time.
    r = _Rig("flat-left")
    try:
        onset = [f.onset_s for f in r.node.faults.faults]
        assert onset == [20.0]
        for k in range(200):
            r.command(MODE_BRAKE, 0.0)
            r.node._tick(k * 10 * MS)
        assert r.node._motion_started_s is None
        r.command(MODE_VOLTAGE, 2.0)
        r.node._tick(200 * 10 * MS)
        assert r.node._motion_started_s == pytest.approx(2.0)
        assert [f.onset_s for f in r.node.faults.faults] == [pytest.approx(22.0)]
        r.command(MODE_VOLTAGE, 2.0)
        r.node._tick(201 * 10 * MS)
        assert [f.onset_s for f in r.node.faults.faults] == [pytest.approx(22.0)]  # once
    finally:
        r.close()


def test_each_command_timeout_counts_once_until_a_command_returns(rig: _Rig) -> None:
    # The plant's documented command watchdog: 50 ms without a MotorCommand is one timeout,
    # latched (counted once) until a command arrives again.
    rig.command(MODE_BRAKE, 0.0)
    rig.node._tick(0)
    for k in range(1, 12):  # 110 ms of silence
        rig.node._tick(k * 10 * MS)
    assert rig.node.counters.command_timeouts == 1
    rig.command(MODE_BRAKE, 0.0)
    rig.node._tick(120 * MS)
    for k in range(13, 20):  # 70 ms of silence again
        rig.node._tick(k * 10 * MS)
    assert rig.node.counters.command_timeouts == 2
