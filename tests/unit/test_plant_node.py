"""The plant node keeps its physics on the wall clock's grid: missed activations are
integrated, and the sensor frames' E2E counters skip exactly as if frames were lost."""

from __future__ import annotations

import can
import pytest

from afc_embedded.protocol.codec import FrameClass, WheelchairCodec
from sim_plant.model import ChairParams
from sim_plant.node import PlantNode
from sim_plant.scenario import load_scenario

MS = 1_000_000


def test_missed_activations_are_integrated_and_show_as_lost_frames() -> None:
    ch = "plant-grid"
    plant_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    peer = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    try:
        p = ChairParams()
        node = PlantNode(plant_bus, WheelchairCodec.from_dbc(), p,
                         load_scenario("fault-free").fault_set(p))  # fmt: skip
        tx = WheelchairCodec.from_dbc()

        def command(mode: int, volts: float) -> None:
            peer.send(tx.encode("MotorCommand", {"Mode": mode, "LeftSetpoint": volts,
                                                 "RightSetpoint": volts}))  # fmt: skip

        times = [0, 10, 20, 30, 70, 80]  # 40, 50 and 60 ms are missed
        for t in times:
            command(0 if t == 0 else 1, 12.0)
            node._tick(t * MS)
        assert node.state.t_s == pytest.approx(0.08)
        assert node.counters.missed_activations == 3
        assert node.state.x_m > 0.0  # it drove, over the missed periods too
        rx = WheelchairCodec.from_dbc()
        counters, classes = [], []
        while (m := peer.recv(timeout=0.0)) is not None:
            d = rx.decode(m)
            if d.name == "WheelEncoders":
                counters.append(int(m.data[1] & 0x0F))
                classes.append(d.frame_class)
        assert counters == [0, 1, 2, 3, 7, 8]
        # Three frames "lost" in a row: with the receiver's per-tick NO_NEW_DATA widening
        # this is OK_SOME_LOST; without it (as here) it is a counted sequence error.
        assert classes[:4] == [FrameClass.OK] * 4
        assert classes[4] in (FrameClass.OK_SOME_LOST, FrameClass.WRONG_SEQUENCE)
    finally:
        plant_bus.shutdown()
        peer.shutdown()


def test_echoed_own_frames_are_not_checked() -> None:
    # udp_multicast delivers a node's own frames back to it. A plant that decoded its own
    # WheelEncoders counted the counter jump after its own stall as an E2E error (CI, stop 4).
    ch = "plant-echo"
    plant_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    peer = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    try:
        p = ChairParams()
        codec = WheelchairCodec.from_dbc()
        node = PlantNode(plant_bus, codec, p, load_scenario("fault-free").fault_set(p))
        echo = WheelchairCodec.from_dbc()
        for counter in (0, 1, 5, 9, 13):  # a stalled sender's grid counters: jumps of 4
            peer.send(echo.encode("WheelEncoders", {"LeftCount": 0, "RightCount": 0},
                                  counter=counter))  # fmt: skip
            peer.send(echo.encode("ImuYawRate", {"YawRate": 0.0}, counter=counter))
        peer.send(can.Message(arbitration_id=0x7F3, data=bytes(8), is_extended_id=False))
        node._tick(0)
        assert node.counters.frames_received == 11
        assert node.counters.frames_foreign == 10
        assert codec.e2e_error_count() == 0
        # An id that is in no message of the DBC is still classified and counted.
        assert sum(n for (_, c), n in codec.counters.items() if c is FrameClass.UNKNOWN_ID) == 1
        assert not [k for k in codec.counters if k[0] in ("WheelEncoders", "ImuYawRate")]
    finally:
        plant_bus.shutdown()
        peer.shutdown()
