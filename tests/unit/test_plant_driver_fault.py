"""The simulated drivers report FAULT (and brake) on overcurrent and on a driver fault."""

from __future__ import annotations

import itertools

import can

from afc_embedded.protocol.codec import WheelchairCodec
from sim_plant.faults import FaultFlag, FaultSet, FaultSpec, FaultType, Wheel
from sim_plant.model import ChairParams
from sim_plant.node import STATE_FAULT, STATE_OK, PlantNode

MS = 1_000_000
_ch = itertools.count()


def _plant(*faults: FaultSpec) -> tuple[PlantNode, can.BusABC, can.BusABC, WheelchairCodec]:
    ch = f"plant-drvfault-{next(_ch)}"
    bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    peer = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    p = ChairParams()
    return (
        PlantNode(bus, WheelchairCodec.from_dbc(), p, FaultSet(p, faults)),
        bus,
        peer,
        (WheelchairCodec.from_dbc()),
    )


def _drive(node: PlantNode, peer: can.BusABC, tx: WheelchairCodec, ticks: int, t0: int,
           volts: float = 24.0) -> int:  # fmt: skip
    t = t0
    for _ in range(ticks):
        peer.send(tx.encode("MotorCommand", {"Mode": 1, "LeftSetpoint": volts,
                                             "RightSetpoint": volts}))  # fmt: skip
        node._tick(t * MS)
        t += 10
    return t


def _brake_first(node: PlantNode, peer: can.BusABC, tx: WheelchairCodec) -> None:
    peer.send(tx.encode("MotorCommand", {"Mode": 0, "LeftSetpoint": 0.0, "RightSetpoint": 0.0}))
    node._tick(0)


def test_blocked_wheel_under_drive_is_an_overcurrent_fault_latched() -> None:
    node, bus, peer, tx = _plant(FaultSpec(type=FaultType.BLOCKED, wheel=Wheel.LEFT))
    try:
        _brake_first(node, peer, tx)
        t = _drive(node, peer, tx, 3, 10)
        assert node.driver_state == STATE_OK  # not yet: 5 ticks at >= 90 % of 60 A
        t = _drive(node, peer, tx, 10, t)
        assert node.driver_state == STATE_FAULT
        assert node._volts == (0.0, 0.0)
        # Latched: lower commands do not clear it.
        t = _drive(node, peer, tx, 20, t, volts=1.0)
        assert node.driver_state == STATE_FAULT and node._volts == (0.0, 0.0)
        # A FaultInject ClearAll (the test bench's power cycle) clears it.
        clear = {"FaultType": 0, "Wheel": 0, "Amplitude": 0.0, "Onset": 0.0, "Duration": 0.0}
        peer.send(tx.encode("FaultInject", {**clear, "ClearAll": 1}))
        _drive(node, peer, tx, 3, t, volts=1.0)
        assert node.driver_state == STATE_OK
    finally:
        bus.shutdown()
        peer.shutdown()


def test_free_wheels_at_full_voltage_are_no_fault() -> None:
    node, bus, peer, tx = _plant()
    try:
        _brake_first(node, peer, tx)
        _drive(node, peer, tx, 300, 10, volts=12.0)
        assert node.driver_state == STATE_OK
    finally:
        bus.shutdown()
        peer.shutdown()


def test_driver_fault_reports_fault_and_brakes_while_active() -> None:
    node, bus, peer, tx = _plant(FaultSpec(type=FaultType.DRIVER_FAULT, onset_s=0.1,
                                           duration_s=0.2))  # fmt: skip
    try:
        _brake_first(node, peer, tx)
        t = _drive(node, peer, tx, 5, 10, volts=6.0)
        assert node.driver_state == STATE_OK and node._volts == (6.0, 6.0)
        states, flags = [], []
        for _ in range(40):
            t = _drive(node, peer, tx, 1, t, volts=6.0)
            states.append(node.driver_state)
            flags.append(bool(node.faults.active_flags(node.t_s) & FaultFlag.DRIVER))
        assert states.count(STATE_FAULT) >= 19  # 0.2 s of FAULT, braking
        assert all(f for s, f in zip(states, flags, strict=True) if s == STATE_FAULT)
        assert states[-1] == STATE_OK  # the scenario's fault ended after 0.2 s
    finally:
        bus.shutdown()
        peer.shutdown()
