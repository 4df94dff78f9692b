"""Behaviours the controller_node mutation run found undocumented, now decided and written
down in docs/safety.md ("Decided after the mutation run"), each with its value stated here.
Lock-step, on the virtual bus."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest

from afc_embedded.drives.cansimple import CanSimpleCodec
from afc_embedded.runtime import controller_node
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from afc_embedded.runtime.plausibility import Verdict

from .conftest import Rig, decoded_sends
from .drive_rig import DriveRig

RigFactory = Callable[..., Rig]
SIMPLE = CanSimpleCodec.from_dbc()
MODE_BRAKE = 0  # MotorCommand.Mode
DRIVE_PERIOD_S = 0.020  # DriveCommand's cycle time
ARM_FRAMES = 3  # S3: consecutive agreeing DriveCommand frames before a run counts
ENOBUFS_TICKS = 3  # docs/hil.md: the commands of 3 consecutive ticks (30 ms) not queued
CYCLE_TIME_MAX_MS = 204.75  # ControllerStatus.LastCycleTime's DBC maximum
# ODrive CANSimple values (the ODrive documentation's enums)
AXIS_IDLE, CONTROL_VELOCITY, INPUT_PASSTHROUGH = 1, 2, 1
SET_INPUT_VEL = 0x0D


# ---------------------------------------- TrackingState before the first arming: zeros
def test_tracking_errors_are_zero_before_the_first_arming(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.run_for(1.0)  # never armed
    assert rig.state() is NodeState.DISARMED
    pages = [rig.recorder.raw_signals(f) for f in rig.recorder.of("TrackingState")]
    errors = [p for p in pages if int(p["Page"]) == 1]
    assert len(errors) >= 5, pages
    for p in errors:
        assert (p["XError"], p["YError"], p["HeadingError"]) == (0.0, 0.0, 0.0), p


# ----------------------------- S3: the debounce counts identical (run, stop) frame pairs
def _frame(rig: Rig, run: int, stop: int) -> NodeState:
    """One DriveCommand from the test (the supervisor is silent), then one drive period."""
    rig.send("DriveCommand", {"RunRequest": run, "StopRequest": stop, "TrajectorySelect": 0})
    rig.run_for(DRIVE_PERIOD_S)
    return rig.state()


def _released_rig(rig_factory: RigFactory) -> Rig:
    rig = rig_factory()
    rig.supervisor.silent = True
    for _ in range(10):  # 200 ms released: the release is confirmed and seen
        _frame(rig, 0, 0)
    assert rig.state() is NodeState.DISARMED
    return rig


def test_three_identical_run_frames_arm(rig_factory: RigFactory) -> None:
    rig = _released_rig(rig_factory)
    states = [_frame(rig, 1, 0) for _ in range(ARM_FRAMES)]
    assert states == [NodeState.DISARMED] * (ARM_FRAMES - 1) + [NodeState.RUNNING]


def test_a_stop_bit_flicker_restarts_the_arming_debounce(rig_factory: RigFactory) -> None:
    """(run, stop) = (1, 0), (1, 1), then (1, 0): the stop bit is part of the debounced
    value, so arming needs 3 identical (1, 0) frames after the flicker, not 3 frames whose
    run bit agrees."""
    rig = _released_rig(rig_factory)
    assert _frame(rig, 1, 0) is NodeState.DISARMED
    assert _frame(rig, 1, 1) is NodeState.DISARMED
    states = [_frame(rig, 1, 0) for _ in range(ARM_FRAMES)]
    assert states == [NodeState.DISARMED] * (ARM_FRAMES - 1) + [NodeState.RUNNING]


# ------------------------------------------- one reason per tick: the first trip found
def _armed(rig_factory: RigFactory) -> Rig:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.5)
    assert rig.state() is NodeState.RUNNING and rig.wheel_speed() > 0.5
    return rig


def test_a_trip_pending_from_the_last_tick_wins_over_a_drive_fault(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A frame the last tick could not encode leaves NOT_FINITE pending; the drive reports a
    # lost heartbeat in the same tick: the stop reports NOT_FINITE (and so brakes at once).
    rig = _armed(rig_factory)
    node = rig.controller
    monkeypatch.setattr(node.drive_if, "fault", lambda now_ns, state: StopReason.DRIVE_LOST)
    node._trip = StopReason.NOT_FINITE
    rig.run_for(0.01)
    lc = node.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.NOT_FINITE)


def test_a_lying_encoder_and_an_overrun_in_one_tick_brake_at_once(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The plausibility check (in the receive) finds the encoder lying, and the same tick
    exhausts the overrun budget of 3: the stop is ENCODER_IMPLAUSIBLE and brakes at once.
    Reported as OVERRUN it would ramp down on the speeds of the encoder that lies."""
    rig = _armed(rig_factory)
    node = rig.controller
    real = controller_node.check_sample  # type: ignore[attr-defined]
    calls = [0]

    def lies_once(*args: Any) -> Any:
        state, verdict = real(*args)
        calls[0] += 1
        return state, (Verdict.STALLED if calls[0] == 1 else verdict)

    monkeypatch.setattr(controller_node, "check_sample", lies_once)
    node.scheduler.task("control").stats.overruns += 3  # three activations lost at once
    t0 = rig.now_ns
    rig.run_for(0.01)
    assert calls[0] >= 1
    lc = node.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.ENCODER_IMPLAUSIBLE)
    rig.run_for(0.05)
    after = rig.commands_after(t0)
    assert after and all(c.zero for c in after), after[:3]


# ------------------------------------------- a driver in FAULT: no arming until it clears
def test_no_arming_while_the_driver_reports_fault_and_the_request_is_spent(
    rig_factory: RigFactory, caplog: pytest.LogCaptureFixture
) -> None:
    rig = rig_factory()
    rig.run_for(0.3)
    rig.plant._overcurrent = True  # the driver's latched overcurrent: DriverState FAULT
    rig.run_for(0.3)  # PlantStatus goes out every 100 ms
    t0 = rig.now_ns
    with caplog.at_level(logging.WARNING, logger="afc.controller"):
        rig.supervisor.run = False
        rig.run_for(0.2)
        rig.supervisor.run = True
        rig.run_for(1.0)
    assert rig.state() is NodeState.DISARMED, rig.controller.lifecycle
    assert all(c.zero for c in rig.commands_after(t0))
    lines = [r.getMessage() for r in caplog.records if "reports FAULT" in r.getMessage()]
    assert lines == ["the motor driver reports FAULT: not arming until it clears"]  # D3
    # The fault clears while the run switch is still held: the chair does not start.
    rig.plant._overcurrent = False
    rig.run_for(0.5)
    assert rig.state() is NodeState.DISARMED
    assert all(c.zero for c in rig.commands_after(t0))
    # Released and pressed again: it arms.
    rig.arm()
    assert rig.state() is NodeState.RUNNING


def test_a_controller_restarted_while_the_driver_reports_fault_logs_it_once(
    rig_factory: RigFactory, caplog: pytest.LogCaptureFixture
) -> None:
    """D3 from the first tick: the new process's receive queue already holds PlantStatus
    frames saying FAULT when its loop starts (found by review)."""
    rig = rig_factory()
    rig.run_for(0.3)
    rig.plant._overcurrent = True  # the driver's latched overcurrent: DriverState FAULT
    rig.executor.schedulers.remove(rig.controller.scheduler)  # the controller process dies
    rig.run_for(0.3)
    # The new process opens its bus, then loads for 150 ms before its loop starts.
    proxy, node = rig.new_controller()
    rig.run_for(0.15)
    rig.ctrl_proxy, rig.controller = proxy, node
    with caplog.at_level(logging.WARNING, logger="afc.controller"):
        rig.executor.schedulers.insert(2, node.scheduler)
        rig.run_for(1.0)
    assert rig.state() is not NodeState.RUNNING
    lines = [r.getMessage() for r in caplog.records if "reports FAULT" in r.getMessage()]
    assert lines == ["the motor driver reports FAULT: not arming until it clears"]  # D3


def test_a_driver_fault_keeps_the_latched_stop(rig_factory: RigFactory) -> None:
    rig = _armed(rig_factory)
    rig.supervisor.stop = True
    assert rig.run_until(lambda: rig.state() is NodeState.SAFE_STOP, 0.2)
    rig.run_for(1.0)
    rig.plant._overcurrent = True
    rig.run_for(0.3)
    rig.supervisor.stop = False
    rig.supervisor.run = False  # released: would leave SAFE_STOP with a healthy driver
    rig.run_for(0.5)
    assert rig.state() is NodeState.SAFE_STOP
    rig.plant._overcurrent = False
    rig.run_for(0.5)
    assert rig.state() is NodeState.DISARMED


# --------------------------------------------- LastCycleTime saturates at the DBC maximum
def _status_for_a_tick_of(rig: Rig, tick_ns: int) -> list[dict[str, Any]]:
    """The ControllerStatus frames sent for a last tick that took ``tick_ns``."""
    rig.run_for(0.2)
    node = rig.controller
    node._control_task.stats.exec_last_ns = tick_ns
    return decoded_sends(rig, lambda: node._send_status(rig.now_ns), "ControllerStatus")


@pytest.mark.parametrize(("tick_ms", "reported"), [(30.0, 30.0), (300.0, CYCLE_TIME_MAX_MS)])
def test_last_cycle_time_reports_long_ticks_up_to_the_dbc_maximum(
    rig_factory: RigFactory, tick_ms: float, reported: float
) -> None:
    rig = rig_factory()
    status = _status_for_a_tick_of(rig, int(tick_ms * 1e6))
    assert len(status) == 1
    assert status[0]["LastCycleTime"] == pytest.approx(reported, abs=0.05)
    node = rig.controller
    assert node.counters.not_finite == 0 and node._trip is StopReason.NONE


# F10: the DBC's 0.05 ms step, to the nearest: 30.07501 ms is 601.5002 steps, 30.07499 ms
# is 601.4998 (a tick 10 ns either side of the half step).
@pytest.mark.parametrize(("tick_ns", "reported"), [(30_075_010, 30.10), (30_074_990, 30.05)])
def test_last_cycle_time_is_rounded_to_the_nearest_dbc_step(
    rig_factory: RigFactory, tick_ns: int, reported: float
) -> None:
    status = _status_for_a_tick_of(rig_factory(), tick_ns)
    assert status[0]["LastCycleTime"] == pytest.approx(reported, abs=1e-9)


# ---------------------------------------------------------------- the frame tap (--log)
def test_frames_sent_reach_the_tap_with_their_wall_clock_time(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    node = rig.controller
    seen: list[can.Message] = []
    node.frame_tap = seen.append
    mid = node.codec.frame_id("MotorCommand")
    before = time.time()
    rig.run_for(0.1)
    after = time.time()
    mine = [m for m in seen if m.arbitration_id == mid]
    assert len(mine) >= 10
    assert all(isinstance(m.timestamp, float) and before <= m.timestamp <= after for m in mine)


# ------------------------------------------------------- ODrive: two command frames a tick
@pytest.fixture
def odrive() -> Iterator[DriveRig]:
    r = DriveRig("odrive", arm_at_s=0.5)
    yield r
    r.close()


def test_odrive_start_frames_go_out_before_the_first_set_point(odrive: DriveRig) -> None:
    odrive.run_until(0.05)
    left, right = odrive.cfg.drive.resolved_node_ids()
    decoded = [(t, SIMPLE.decode(m)) for t, m in odrive.frames]
    frames = [(t, f) for t, f in decoded if f is not None and f.node_id in (left, right)]
    first_vel = min(t for t, f in frames if f.name == "Set_Input_Vel")
    for node_id in (left, right):
        modes = [
            f.signals
            for t, f in frames
            if f.node_id == node_id and f.name == "Set_Controller_Mode" and t <= first_vel
        ]
        assert modes == [{"Control_Mode": CONTROL_VELOCITY, "Input_Mode": INPUT_PASSTHROUGH}]
        idle = [
            f.signals["Axis_Requested_State"]
            for t, f in frames
            if f.node_id == node_id and f.name == "Set_Axis_State" and t <= first_vel
        ]
        assert idle == [AXIS_IDLE]


def test_odrive_right_axis_commands_refused_by_a_full_queue_stop_the_chair(
    odrive: DriveRig,
) -> None:
    """The left axis's Set_Input_Vel goes out every tick, the right one's is refused with
    ENOBUFS: that is a tick whose drive command was not sent, and 3 of them in a row stop
    the chair (BUS_ERROR), whatever the other frame of the tick did."""
    odrive.run_until(2.0)
    node = odrive.controller
    assert node.lifecycle.state is NodeState.RUNNING
    _, right = odrive.cfg.drive.resolved_node_ids()
    real = node.bus.send

    def refuse_right(msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == (right << 5) | SET_INPUT_VEL:
            raise can.CanOperationError("Failed to transmit: [Errno 105] No buffer space")
        real(msg, timeout)

    node.bus.send = refuse_right  # type: ignore[method-assign]
    for tick in range(1, ENOBUFS_TICKS + 1):
        odrive.step()
        assert (node.lifecycle.state is NodeState.RUNNING) is (tick < ENOBUFS_TICKS), tick
    lc = node.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.BUS_ERROR)
    assert math.isfinite(node.last_volts[0])
