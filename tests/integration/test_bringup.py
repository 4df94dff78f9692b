"""``--dry-run`` (listen-only) and the ``--check`` bring-up report, in lock-step."""

from __future__ import annotations

from typing import cast

import can
import pytest

from afc_embedded.runtime.bringup import FrameCounter, report
from afc_embedded.runtime.listen_only import ListenOnlyBus

from .drive_rig import DriveRig

CONTROLLER_IDS_AFC = {0x020, 0x041, 0x100, 0x120}


@pytest.mark.parametrize("kind", ["afc", "odrive", "cia402"])
def test_dry_run_sends_nothing_but_computes(kind: str) -> None:
    rig = DriveRig(kind, arm_at_s=0.5)
    try:
        node = rig.controller
        node.bus = cast(can.BusABC, ListenOnlyBus(node.bus))
        rig.run_until(2.0)
        sent_by_controller = [
            m for _, m in rig.frames if m.arbitration_id in CONTROLLER_IDS_AFC | {0x77F}
            or (kind != "afc" and _is_drive_command(kind, m))
        ]  # fmt: skip
        assert sent_by_controller == []
        assert node.counters.ticks >= 199
        assert node.counters.frames_received > 0
        assert sum(node.bus.suppressed.values()) > 0  # type: ignore[attr-defined]
        assert rig.wheel_speed() < 1e-3  # nothing reached the drives: the chair stands
    finally:
        rig.close()


def _is_drive_command(kind: str, m: can.Message) -> bool:
    if kind == "odrive":
        return m.arbitration_id >> 5 in (3, 4) and m.arbitration_id & 0x1F in (0x07, 0x0B, 0x0D)
    return m.arbitration_id in (0x000, 0x201, 0x202)


@pytest.mark.parametrize("kind", ["afc", "odrive", "cia402"])
def test_check_report_all_ok_on_a_healthy_bus(kind: str) -> None:
    rig = DriveRig(kind, arm_at_s=100.0)
    try:
        node = rig.controller
        node.bus = cast(can.BusABC, ListenOnlyBus(node.bus))
        counter = FrameCounter()
        node.frame_tap = counter
        rig.run_until(1.0)
        verdicts = report(node.codec, node.drive_if, counter, 1.0, rig.now_ns)
        assert all(v.ok for v in verdicts), [v.line() for v in verdicts if not v.ok]
        names = " ".join(v.item for v in verdicts)
        assert "DriveCommand" in names and "ImuYawRate" in names
        if kind != "afc":
            assert sum("drive " in v.item for v in verdicts) == 2
    finally:
        rig.close()


def test_check_report_names_a_silent_drive() -> None:
    rig = DriveRig("odrive", arm_at_s=100.0)
    try:
        rig.loop.executor.schedulers.remove(rig.loop.plant.scheduler)  # drives unpowered
        node = rig.controller
        node.bus = cast(can.BusABC, ListenOnlyBus(node.bus))
        counter = FrameCounter()
        node.frame_tap = counter
        rig.run_until(1.0)
        verdicts = report(node.codec, node.drive_if, counter, 1.0, rig.now_ns)
        bad = {v.item: v.text for v in verdicts if not v.ok}
        assert "Heartbeat node 3 (0x061)" in bad and "no frames" in bad["Heartbeat node 3 (0x061)"]
        assert bad["drive left (node 3)"] == "no heartbeat"
        assert "DriveCommand (0x010)" not in bad
    finally:
        rig.close()
