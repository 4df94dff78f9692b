"""The controller on two simulated CiA 402 drives (canopen LocalNodes), lock-step: tracking,
and the safety rules (never OPERATION ENABLED before arming and left on every stop, lost
drive heartbeat, the drives' heartbeat consumer when the controller goes silent, restart,
drive fault)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from afc_embedded.runtime.lifecycle import NodeState, StopReason
from sim_plant.cia402_node import Cia402PlantNode

from .drive_rig import T_NS, DriveRig

OE = "OPERATION ENABLED"


@pytest.fixture
def rig() -> Iterator[DriveRig]:
    r = DriveRig("cia402", arm_at_s=1.0)
    yield r
    r.close()


def plant(rig: DriveRig) -> Cia402PlantNode:
    assert isinstance(rig.loop.plant, Cia402PlantNode)
    return rig.loop.plant


def enable_commands(rig: DriveRig, since_ns: int = 0) -> list[int]:
    """Times of RPDO1 frames (0x201/0x202) whose controlword is 'enable operation'."""
    return [
        t
        for t, m in rig.frames
        if t >= since_ns and m.arbitration_id in (0x201, 0x202) and m.data[0] & 0x8F == 0x0F
    ]


def test_nmt_operational_and_not_enabled_before_arming(rig: DriveRig) -> None:
    rig.run_until(0.9)  # the supervisor arms at 1.0 s
    assert rig.state() is NodeState.DISARMED
    assert all(d.operational for d in plant(rig).drives)  # NMT start came first
    assert all(d.state != OE for d in plant(rig).drives)
    assert enable_commands(rig) == []
    ids = [m.arbitration_id for _, m in rig.frames]
    assert 0x77F in ids  # the controller's heartbeat
    assert {0x701, 0x702} <= set(ids)  # the drives' heartbeats
    rig.run_until(1.5)
    assert rig.state() is NodeState.RUNNING
    assert all(d.state == OE for d in plant(rig).drives)
    assert rig.wheel_speed() > 0.1


def test_drives_leave_operation_enabled_at_the_end(rig: DriveRig) -> None:
    rig.run_until(3.0)
    rig.loop.supervisor.script = type(rig.loop.supervisor.script)(arm_at_s=1.0, release_at_s=3.0)
    rig.run_for(3.0)
    assert rig.state() is not NodeState.RUNNING
    assert all(d.state != OE for d in plant(rig).drives)
    assert rig.wheel_speed() < 0.05


def test_lost_drive_heartbeat_safe_stop_within_0_300_s(rig: DriveRig) -> None:
    rig.run_until(3.0)
    assert rig.state() is NodeState.RUNNING
    plant(rig).heartbeat_silent = True
    drive = rig.controller.drive_if
    last_hb = max(d.hb_ns for d in drive.drives)  # type: ignore[attr-defined]
    while rig.state() is NodeState.RUNNING and rig.now_ns < int(5e9):
        rig.step()
    t_stop = rig.now_ns
    assert rig.state() is NodeState.SAFE_STOP
    assert rig.controller.lifecycle.reason is StopReason.DRIVE_LOST
    # drive.heartbeat_timeout_s = 0.300 s (the documented default), checked once per tick.
    assert 0.300e9 <= t_stop - last_hb <= 0.300e9 + T_NS
    rig.run_for(3.0)
    assert rig.wheel_speed() < 0.05
    assert all(d.state != OE for d in plant(rig).drives)


def test_silent_controller_drives_fault_by_their_heartbeat_consumer(rig: DriveRig) -> None:
    rig.run_until(3.0)
    p = plant(rig)
    assert all(d.state == OE for d in p.drives) and rig.wheel_speed() > 0.3
    last_master_hb = max(t for t, m in rig.frames if m.arbitration_id == 0x77F)
    rig.kill_controller()
    t_fault = None
    while rig.now_ns < last_master_hb + int(0.5e9):
        rig.step()
        if t_fault is None and all(d.state == "FAULT" for d in p.drives):
            t_fault = rig.now_ns
    assert t_fault is not None
    # The consumer time is the plant's 0.05 s; the drive checks it once per 10 ms tick.
    assert int(0.05e9) <= t_fault - last_master_hb <= int(0.05e9) + 2 * T_NS
    emcy = [m for _, m in rig.frames if m.arbitration_id in (0x81, 0x82)]
    assert {m.arbitration_id for m in emcy} == {0x81, 0x82}
    assert all(m.data[0] == 0x30 and m.data[1] == 0x81 for m in emcy)  # 0x8130, little-endian
    rig.run_for(2.0)
    assert rig.wheel_speed() < 0.01


def test_restarted_controller_finds_drives_not_enabled(rig: DriveRig) -> None:
    rig.run_until(3.0)
    rig.kill_controller()
    rig.run_for(1.0)
    assert rig.loop.supervisor.script.run_request(rig.now_ns / 1e9)  # still held
    t_new = rig.now_ns
    node = rig.restart_controller()
    states = set()
    for _ in range(200):
        rig.step()
        states.add(node.lifecycle.state)
    assert states <= {NodeState.INIT, NodeState.DISARMED}
    assert all(d.state != OE for d in plant(rig).drives)
    assert enable_commands(rig, since_ns=t_new) == []
    assert node.counters.nonzero_commands == 0


def test_drive_fault_stops_in_fault_with_quick_stop(rig: DriveRig) -> None:
    rig.run_until(3.0)
    plant(rig).drives[0].state = "FAULT"  # the drive reports a fault of its own
    rig.run_for(0.3)
    assert rig.state() is NodeState.FAULT
    assert rig.controller.lifecycle.reason is StopReason.PLANT_FAULT
    last = [m for _, m in rig.frames if m.arbitration_id == 0x202][-1]
    assert last.data[0] & 0x07 == 0x02  # quick stop
    rig.run_for(3.0)
    assert rig.wheel_speed() < 0.05


def test_fault_free_circuit_tracks_like_the_afc_drive() -> None:
    rig = DriveRig("cia402")
    try:
        r = rig.loop.run().report
    finally:
        rig.close()
    assert r["final_state"] == "DISARMED" and r["stop_reason"] == "TRAJECTORY_DONE"
    assert r["rmse_position_m"] < 0.05
    assert r["plant_command_timeouts"] == 0


def test_lockstep_is_deterministic() -> None:
    out = []
    for _ in range(2):
        r = DriveRig("cia402")
        try:
            r.run_until(4.0)
            out.append((r.loop.plant.state, len(r.frames)))
        finally:
            r.close()
    assert out[0] == out[1]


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
