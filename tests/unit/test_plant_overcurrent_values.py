"""The plant's overcurrent FAULT at its documented values: a motor current at or above
90 % of the 60 A limit (54 A) for 5 consecutive 10 ms ticks; a cooler tick restarts the
count (mutation testing found the exact count and threshold unpinned)."""

from __future__ import annotations

import itertools
from dataclasses import replace

import can

from afc_embedded.protocol.codec import WheelchairCodec
from sim_plant.faults import FaultSet
from sim_plant.model import ChairParams
from sim_plant.node import PlantNode

HOT_A = 0.9 * 60.0  # exactly the threshold counts as hot
COOL_A = 53.9
_channels = itertools.count()


def _node() -> tuple[PlantNode, can.BusABC]:
    ch = f"plant-overcurrent-{next(_channels)}"
    bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    p = ChairParams()
    return PlantNode(bus, WheelchairCodec.from_dbc(), p, FaultSet(p, ())), bus


def _ticks(node: PlantNode, *currents: float) -> list[bool]:
    out = []
    for i in currents:
        node.state = replace(node.state, i_left_A=i)
        out.append(node._driver_faulted())
    return out


def test_fault_on_the_5th_consecutive_tick_at_54_amps() -> None:
    node, bus = _node()
    try:
        assert _ticks(node, *[HOT_A] * 5) == [False] * 4 + [True]
    finally:
        bus.shutdown()


def test_a_cooler_tick_restarts_the_count() -> None:
    node, bus = _node()
    try:
        flags = _ticks(node, *[HOT_A] * 4, COOL_A, *[HOT_A] * 4)
        assert not any(flags)
        assert _ticks(node, HOT_A) == [True]  # the 5th in a row since the cool tick
    finally:
        bus.shutdown()


def test_negative_current_counts_too() -> None:
    node, bus = _node()
    try:
        assert _ticks(node, *[-HOT_A] * 5)[-1] is True
    finally:
        bus.shutdown()


def test_brake_and_timeout_give_exactly_zero_volts() -> None:
    """BRAKE and the 50 ms timeout put 0 V on both motors, and say so in DriverState."""
    from sim_plant.node import STATE_BRAKED, STATE_OK, STATE_TIMEOUT

    node, bus = _node()
    peer = can.Bus(interface="virtual", channel=bus.channel_info.split()[-1],
                   receive_own_messages=False)  # fmt: skip
    tx = WheelchairCodec.from_dbc()
    ms = 1_000_000

    def cmd(mode: int, volts: float, t_ms: int) -> None:
        peer.send(tx.encode("MotorCommand", {"Mode": mode, "LeftSetpoint": volts,
                                             "RightSetpoint": volts}))  # fmt: skip
        node._tick(t_ms * ms)

    try:
        cmd(0, 0.0, 0)
        assert node._volts == (0.0, 0.0) and node.driver_state == STATE_BRAKED
        cmd(1, 6.0, 10)
        assert node._volts == (6.0, 6.0) and node.driver_state == STATE_OK
        cmd(0, 0.0, 20)
        assert node._volts == (0.0, 0.0) and node.driver_state == STATE_BRAKED
        cmd(1, 6.0, 30)
        node._tick(80 * ms)  # the last command is 50 ms old
        assert node._volts == (0.0, 0.0) and node.driver_state == STATE_TIMEOUT
    finally:
        peer.shutdown()
        bus.shutdown()


def test_before_any_command_the_plant_reports_braked_not_timeout() -> None:
    """Power-up: no command received yet is BRAKED (0 V), not a command timeout."""
    from sim_plant.node import STATE_BRAKED

    node, bus = _node()
    try:
        for t in range(0, 200, 10):
            node._tick(t * 1_000_000)
            assert node.driver_state == STATE_BRAKED and node._volts == (0.0, 0.0)
    finally:
        bus.shutdown()
