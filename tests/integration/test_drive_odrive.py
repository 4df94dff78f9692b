"""The controller on two simulated ODrive axes (CANSimple), lock-step: tracking, and the
safety rules of a real drive (enable only when armed, heartbeat loss, silent controller,
restart, drive fault)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from afc_embedded.drives.cansimple import CanSimpleCodec
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from sim_plant.odrive_node import OdrivePlantNode

from .drive_rig import T_NS, DriveRig

SIMPLE = CanSimpleCodec.from_dbc()
CLOSED_LOOP, IDLE = 8, 1


@pytest.fixture
def rig() -> Iterator[DriveRig]:
    r = DriveRig("odrive", arm_at_s=1.0)
    yield r
    r.close()


def plant(rig: DriveRig) -> OdrivePlantNode:
    assert isinstance(rig.loop.plant, OdrivePlantNode)
    return rig.loop.plant


def closed_loop_requests(rig: DriveRig, since_ns: int = 0) -> list[int]:
    out = []
    for t, m in rig.frames:
        f = SIMPLE.decode(m)
        if t < since_ns or f is None or f.name != "Set_Axis_State":
            continue
        if int(f.signals["Axis_Requested_State"]) == CLOSED_LOOP:
            out.append(t)
    return out


def test_axes_not_enabled_before_arming(rig: DriveRig) -> None:
    rig.run_until(0.9)  # the supervisor arms at 1.0 s
    assert rig.state() is NodeState.DISARMED
    assert all(a.state == IDLE for a in plant(rig).axes)
    assert closed_loop_requests(rig) == []
    vels = [
        SIMPLE.decode(m).signals["Input_Vel"]  # type: ignore[union-attr]
        for _, m in rig.frames
        if (m.arbitration_id & 0x1F) == 0x0D and m.arbitration_id >> 5 in (3, 4)
    ]
    assert vels and all(v == 0.0 for v in vels)
    rig.run_until(1.5)
    assert rig.state() is NodeState.RUNNING
    assert all(a.state == CLOSED_LOOP for a in plant(rig).axes)
    assert rig.wheel_speed() > 0.1


def test_lost_drive_heartbeat_safe_stop_within_0_300_s(rig: DriveRig) -> None:
    rig.run_until(3.0)
    assert rig.state() is NodeState.RUNNING
    plant(rig).heartbeat_silent = True  # the drive's heartbeat dies, everything else lives
    drive = rig.controller.drive_if
    last_hb = max(a.hb_ns for a in drive.axes)  # type: ignore[attr-defined]
    while rig.state() is NodeState.RUNNING and rig.now_ns < int(5e9):
        rig.step()
    t_stop = rig.now_ns
    assert rig.state() is NodeState.SAFE_STOP
    assert rig.controller.lifecycle.reason is StopReason.DRIVE_LOST
    # drive.heartbeat_timeout_s = 0.300 s (the documented default), checked once per tick.
    assert 0.300e9 <= t_stop - last_hb <= 0.300e9 + T_NS
    rig.run_for(3.0)
    assert rig.wheel_speed() < 0.05
    assert all(a.state == IDLE for a in plant(rig).axes)  # stop reached: drives idle


def test_silent_controller_axes_stop_by_their_watchdog(rig: DriveRig) -> None:
    rig.run_until(3.0)
    p = plant(rig)
    assert all(a.state == CLOSED_LOOP for a in p.axes) and rig.wheel_speed() > 0.3
    t_kill = rig.now_ns
    rig.kill_controller()
    t_idle = None
    while rig.now_ns < t_kill + int(0.5e9):
        rig.step()
        if t_idle is None and all(a.state == IDLE for a in p.axes):
            t_idle = rig.now_ns
    assert t_idle is not None
    # The plant's watchdog timeout is 0.05 s; the last set-point arrives one tick late.
    assert t_idle - t_kill <= int(0.05e9) + 2 * T_NS
    assert all(a.error & 0x0100_0000 for a in p.axes)  # WATCHDOG_TIMER_EXPIRED latched
    rig.run_for(2.0)
    assert rig.wheel_speed() < 0.01


def test_restarted_controller_finds_axes_not_enabled(rig: DriveRig) -> None:
    rig.run_until(3.0)
    rig.kill_controller()
    rig.run_for(1.0)  # the axes' watchdog has stopped the chair; the run switch is still held
    assert rig.loop.supervisor.script.run_request(rig.now_ns / 1e9)
    t_new = rig.now_ns
    node = rig.restart_controller()
    states = set()
    for _ in range(200):
        rig.step()
        states.add(node.lifecycle.state)
    assert states <= {NodeState.INIT, NodeState.DISARMED}
    assert all(a.state == IDLE for a in plant(rig).axes)
    assert closed_loop_requests(rig, since_ns=t_new) == []
    assert node.counters.nonzero_commands == 0


def test_drive_fault_stops_in_fault(rig: DriveRig) -> None:
    rig.run_until(3.0)
    ax = plant(rig).axes[1]
    ax.error, ax.state = 0x20, IDLE  # the drive reports a fault (e.g. its power stage)
    rig.run_for(0.3)
    assert rig.state() is NodeState.FAULT
    assert rig.controller.lifecycle.reason is StopReason.PLANT_FAULT
    estops = [m for _, m in rig.frames if (m.arbitration_id & 0x1F) == 0x02]
    assert {m.arbitration_id >> 5 for m in estops} == {3, 4}


def test_fault_free_circuit_tracks_like_the_afc_drive() -> None:
    rig = DriveRig("odrive")
    try:
        r = rig.loop.run().report
    finally:
        rig.close()
    assert r["final_state"] == "DISARMED" and r["stop_reason"] == "TRAJECTORY_DONE"
    assert r["rmse_position_m"] < 0.05
    assert r["plant_command_timeouts"] == 0


def test_restarted_controller_rearms_after_a_drive_side_stop(rig: DriveRig) -> None:
    from afc_embedded.runtime.supervisor_node import SupervisorScript

    rig.run_until(3.0)
    rig.kill_controller()
    rig.run_for(1.0)  # the drives stopped by their own watchdog and latched its error
    node = rig.restart_controller()
    rig.run_for(1.0)
    t = rig.now_ns / 1e9
    rig.loop.supervisor.script = SupervisorScript(arm_at_s=t + 0.3)  # release, then press
    rig.run_for(2.0)
    assert node.lifecycle.state is NodeState.RUNNING, node.lifecycle
    assert rig.wheel_speed() > 0.1
