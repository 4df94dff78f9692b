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
