"""The last line of defence in front of the bus (docs/safety.md, F6 and R2): whatever the
node hands to the MotorCommand encoder, a set-point beyond the 24 V supply is clamped to
24 V, and a non-finite one never reaches the bus: the frame is BRAKE at 0 V. (Clamping a
NaN with min/max would give a full-scale 24 V set-point.) The frames are decoded with
cantools from the DBC alone."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, cast

import can
import pytest

from afc_embedded.runtime.lifecycle import NodeState, StopReason

from .conftest import Rig, decoded_sends

RigFactory = Callable[..., Rig]
SUPPLY_V = 24.0  # the documented supply limit of every MotorCommand
MODE_BRAKE, MODE_VOLTAGE = 0, 1  # MotorCommand.Mode's value table in the DBC


def _sent(rig: Rig, mode: int, volts: tuple[float, float], name: str) -> list[dict[str, Any]]:
    """``_send_motor`` once; the ``name`` frames it sent, decoded."""
    return decoded_sends(rig, lambda: rig.controller._send_motor(mode, volts, rig.now_ns), name)


def _sent_motor_command(rig: Rig, mode: int, volts: tuple[float, float]) -> dict[str, Any]:
    frames = _sent(rig, mode, volts, "MotorCommand")
    assert len(frames) == 1, frames
    return frames[0]


def _armed(rig_factory: RigFactory) -> Rig:
    rig = rig_factory()
    rig.arm()
    rig.run_for(0.5)
    return rig


@pytest.mark.parametrize("volts", [(30.0, -30.0), (-25.0, 24.5), (1e9, -1e9)])
def test_a_set_point_beyond_the_supply_is_clamped_to_24_v(
    rig_factory: RigFactory, volts: tuple[float, float]
) -> None:
    f = _sent_motor_command(_armed(rig_factory), MODE_VOLTAGE, volts)
    assert f["Mode"] == MODE_VOLTAGE
    want = tuple(math.copysign(SUPPLY_V, v) for v in volts)
    assert (f["LeftSetpoint"], f["RightSetpoint"]) == pytest.approx(want, abs=0.01)


@pytest.mark.parametrize(
    "volts", [(math.nan, 1.0), (1.0, math.nan), (math.inf, 0.0), (0.0, -math.inf)]
)
def test_a_non_finite_set_point_goes_out_as_brake_at_0_v(
    rig_factory: RigFactory, volts: tuple[float, float]
) -> None:
    f = _sent_motor_command(_armed(rig_factory), MODE_VOLTAGE, volts)
    assert f["Mode"] == MODE_BRAKE
    assert (f["LeftSetpoint"], f["RightSetpoint"]) == (0.0, 0.0)


@pytest.mark.parametrize(
    ("volts", "counted"), [((1.0, 0.0), 1), ((0.0, -1.0), 1), ((2.0, 3.0), 1), ((0.0, 0.0), 0)]
)
def test_every_command_that_moves_a_wheel_is_counted(
    rig_factory: RigFactory, volts: tuple[float, float], counted: int
) -> None:
    # The count is the witness of "no movement before arming" (S1): one wheel is enough.
    rig = _armed(rig_factory)
    n0 = rig.controller.counters.nonzero_commands
    _sent_motor_command(rig, MODE_VOLTAGE, volts)
    assert rig.controller.counters.nonzero_commands - n0 == counted


# Far beyond the ranges, and just beyond them (above 655 s but within 656 s, within 32.5 m:
# a saturation at 656 s or 33 m would send these unclipped, out of the DBC's range).
@pytest.mark.parametrize(("t_s", "x_m", "y_m"), [(1000.0, 100.0, -100.0), (655.8, 32.5, -32.5)])
def test_reference_telemetry_saturates_at_the_dbc_range_and_never_stops_the_chair(
    rig_factory: RigFactory, t_s: float, x_m: float, y_m: float
) -> None:
    # ReferenceState is telemetry: a reference beyond its signals' DBC ranges (RefTime up to
    # 655 s, RefX and RefY within +-32 m) goes out saturated, and the run goes on.
    rig = _armed(rig_factory)
    node = rig.controller
    assert node.last_reference is not None
    far = node.last_reference._replace(t_s=t_s, x_m=x_m, y_m=y_m)
    node.last_reference = far
    frames = _sent(rig, MODE_VOLTAGE, (1.0, 1.0), "ReferenceState")
    assert len(frames) == 1, frames
    f = frames[0]
    assert f["RefTime"] == pytest.approx(655.0, abs=0.01)
    assert (f["RefX"], f["RefY"]) == pytest.approx((32.0, -32.0), abs=0.01)
    rig.run_for(0.05)
    assert rig.controller.counters.not_finite == 0
    assert rig.state() is NodeState.RUNNING


class _QueueFull:
    """The bus's send, failing with ENOBUFS (transmit queue full) for chosen frame ids."""

    def __init__(self, rig: Rig, ids: set[int]) -> None:
        self.node, self.ids = rig.controller, ids
        self.real = rig.controller.bus.send

    def __call__(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id in self.ids:
            raise can.CanOperationError("Failed to transmit: [Errno 105] No buffer space")
        self.real(msg, timeout)


def test_commands_stuck_in_a_full_queue_stop_the_chair_though_telemetry_goes_out(
    rig_factory: RigFactory,
) -> None:
    # Documented (docs/hil.md): a safe stop when the drive command of 3 consecutive control
    # ticks (30 ms) could not be sent. Frames that are not the drive's command (here every
    # ReferenceState goes out) neither count towards it nor reset it.
    rig = _armed(rig_factory)
    node = rig.controller
    mid = node.codec.frame_id("MotorCommand")
    node.bus.send = _QueueFull(rig, {mid})  # type: ignore[method-assign]
    errors0, sent0 = node.counters.send_errors, node.counters.frames_sent
    for tick in range(1, 4):
        rig.run_for(0.010)
        running = rig.state() is NodeState.RUNNING
        assert running is (tick < 3), (tick, node.lifecycle)
    lc = node.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.BUS_ERROR)
    # Each failed send counted once; each frame that did go out counted once.
    assert node.counters.send_errors - errors0 == 3
    assert node.counters.frames_sent - sent0 >= 2  # ReferenceState of the first two ticks


def test_each_send_is_counted_once(rig_factory: RigFactory) -> None:
    rig = _armed(rig_factory)
    node = rig.controller
    values = {"RefTime": 1.0, "RefX": 0.5, "RefY": 0.2, "RefHeading": 0.1}
    msg = node.codec.encode("ReferenceState", values)
    sent0, errors0 = node.counters.frames_sent, node.counters.send_errors
    node._send_msg("ReferenceState", msg)
    assert (node.counters.frames_sent - sent0, node.counters.send_errors - errors0) == (1, 0)
    node.bus.send = _QueueFull(rig, {msg.arbitration_id})  # type: ignore[method-assign]
    node._send_msg("ReferenceState", msg)
    assert (node.counters.frames_sent - sent0, node.counters.send_errors - errors0) == (1, 1)


@pytest.mark.parametrize(("exec_ns", "ms"), [(1_250_000, 1.25), (50_000, 0.05), (0, 0.0)])
def test_controller_status_reports_the_last_tick_in_milliseconds(
    rig_factory: RigFactory, exec_ns: int, ms: float
) -> None:
    # ControllerStatus.LastCycleTime (docs/protocol.md: ms, 0.05 ms resolution) is the last
    # control tick's execution time as the scheduler measured it, in ms (long ticks:
    # test_node_decisions). The time is set here, not measured: a loaded machine makes a
    # real tick take anything.
    rig = _armed(rig_factory)
    node = rig.controller
    node.scheduler.task("control").stats.exec_last_ns = exec_ns
    frames = decoded_sends(rig, lambda: node._send_status(rig.now_ns), "ControllerStatus")
    assert len(frames) == 1
    assert frames[0]["LastCycleTime"] == pytest.approx(ms, abs=1e-9)


def test_tracking_telemetry_saturates_at_the_dbc_range_and_never_stops_the_chair(
    rig_factory: RigFactory,
) -> None:
    # TrackingState (pose, page 0; errors, page 1) is telemetry too: beyond +-32 m it goes
    # out saturated (the DBC's range is +-32.767 m), and the run goes on.
    rig = _armed(rig_factory)
    node = rig.controller
    o = node.odometry
    node.odometry = o._replace(pose=o.pose._replace(x_m=100.0, y_m=-100.0))
    node.last_errors = (100.0, -100.0, 0.0)
    frames = decoded_sends(rig, lambda: node._send_tracking(rig.now_ns), "TrackingState")
    pages = {int(cast(int, d["Page"])): d for d in frames}
    assert (pages[0]["PoseX"], pages[0]["PoseY"]) == pytest.approx((32.0, -32.0), abs=0.01)
    assert (pages[1]["XError"], pages[1]["YError"]) == pytest.approx((32.0, -32.0), abs=0.01)
    assert node._trip is StopReason.NONE
