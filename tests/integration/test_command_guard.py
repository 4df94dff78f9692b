"""The node's last line of defence: a non-finite set-point becomes a brake frame."""

from __future__ import annotations

import math

import can
import pytest

from afc_embedded.config import ControllerConfig
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.clock import SimulatedClock
from afc_embedded.runtime.controller_node import MODE_BRAKE, MODE_VOLTAGE, ControllerNode
from afc_embedded.runtime.trajectories import TrajectoryProvider


@pytest.mark.parametrize(
    "volts", [(math.nan, 1.0), (1.0, math.inf), (-math.inf, -math.inf), (math.nan, math.nan)]
)
def test_non_finite_setpoints_go_out_as_brake(volts: tuple[float, float]) -> None:
    ch = f"guard-{volts}"
    tx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    rx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    try:
        cfg = ControllerConfig()
        node = ControllerNode(tx, WheelchairCodec.from_dbc(), cfg, SimulatedClock(),
                              TrajectoryProvider(cfg))  # fmt: skip
        node._send_motor(MODE_VOLTAGE, volts)
        node._send_motor(MODE_VOLTAGE, (3.0, -3.0))  # a finite one still goes through
        codec = WheelchairCodec.from_dbc()
        frames = []
        while (m := rx.recv(timeout=0.0)) is not None:
            d = codec.decode(m)
            if d.name == "MotorCommand":
                frames.append(d.signals)
        assert [f["Mode"] for f in frames] == [MODE_BRAKE, MODE_VOLTAGE]
        assert frames[0]["LeftSetpoint"] == 0.0 and frames[0]["RightSetpoint"] == 0.0
        assert frames[1]["LeftSetpoint"] == pytest.approx(3.0)
    finally:
        tx.shutdown()
        rx.shutdown()
