"""The controller and a simulated ODrive / CiA 402 drive pair as separate processes on a
kernel ``vcan0`` (issue #10), recorded by ``candump`` (Debian's can-utils).

Per drive kind: ``afc-sim-plant --drive KIND`` and ``afc-controller --drive KIND`` start;
until the supervisor arms, no enable request may appear on the bus and the drives report
not enabled; after arming the drives report enabled and the chair moves; ``kill -9`` of the
controller makes the drives stop by themselves (the ODrive axis watchdog: IDLE; the CiA 402
heartbeat consumer: FAULT and EMCY 0x8130) within their timeout (the plant's
``--command-timeout 0.3``) plus the VM's scheduling margin.

Run through the VM (see docs/socketcan.md)::

    scripts/vcan-run --timeout 1500 -- .venv/bin/python -m pytest -m socketcan \
        tests/socketcan/test_drives_on_vcan.py -s -p no:cacheprovider
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from afc_embedded.runtime.lifecycle import NodeState
from tests.socketcan.vcan_runner import (
    CHANNEL,
    NODE_START_TIMEOUT_S,
    PLANT_COMMAND_TIMEOUT_S,
    Frame,
    Rig,
)

pytestmark = [pytest.mark.socketcan, pytest.mark.slow]

CONFIG = Path(__file__).resolve().parent / "vm-drives.toml"
VM_MARGIN_S = 0.5  # scheduling slack of a user-space process in the TCG VM


def _is_enable(kind: str, f: Frame) -> bool:
    if kind == "odrive":  # Set_Axis_State(CLOSED_LOOP_CONTROL) to node 3 or 4
        return f.can_id in (0x067, 0x087) and len(f.data) >= 4 and f.data[0] == 8
    return f.can_id in (0x201, 0x202) and len(f.data) >= 1 and f.data[0] & 0x8F == 0x0F


def _drive_enabled(kind: str, f: Frame) -> bool | None:
    """What one drive status frame says (None: not a status frame)."""
    if kind == "odrive":
        if f.can_id in (0x061, 0x081) and len(f.data) >= 5:
            return f.data[4] == 8
        return None
    if f.can_id in (0x181, 0x182) and len(f.data) >= 2:
        return (f.data[0] & 0x6F) == 0x27
    return None


def _drive_stopped(kind: str, f: Frame) -> bool:
    if kind == "odrive":
        return f.can_id in (0x061, 0x081) and len(f.data) >= 5 and f.data[4] == 1
    return f.can_id in (0x181, 0x182) and len(f.data) >= 1 and (f.data[0] & 0x4F) == 0x08


@pytest.mark.parametrize("kind", ["odrive", "cia402"])
def test_drive_kind_on_vcan(kind: str, tmp_path: Path) -> None:
    with Rig(tmp_path / kind) as rig:
        timeout = str(PLANT_COMMAND_TIMEOUT_S)
        plant_args = ["--bus", CHANNEL, "--drive", kind, "--command-timeout", timeout]
        rig._start("afc-sim-plant", [*plant_args, "--substep", "0.002"])
        ctl = rig._start(
            "afc-controller", ["--bus", CHANNEL, "--drive", kind, "--config", str(CONFIG)]
        )
        rig.wait_ctl(NodeState.DISARMED, NODE_START_TIMEOUT_S)
        time.sleep(3.0)
        t_sup = time.time()
        rig.start_supervisor()
        rig.wait_ctl(NodeState.RUNNING, 120.0, since=t_sup)
        t_run = time.time()
        time.sleep(8.0)
        before = [f for f in rig.recorded() if f.ts < t_sup]
        assert not [f for f in before if _is_enable(kind, f)], "enable request before arming"
        states = [s for f in before if (s := _drive_enabled(kind, f)) is not None]
        assert states and not any(states), "drives must report not enabled before arming"
        during = [f for f in rig.recorded() if f.ts > t_run + 2.0]
        states = [s for f in during if (s := _drive_enabled(kind, f)) is not None]
        assert states and all(states), "drives must report enabled while running"
        t_kill = rig.kill9(ctl)
        time.sleep(3.0)
        after = [f for f in rig.recorded() if f.ts > t_kill]
        stops = [f.ts for f in after if _drive_stopped(kind, f)]
        assert stops, f"the {kind} drives did not stop by themselves"
        # Status frames come every 100 ms (heartbeat) or 10 ms (TPDO1): the first one that
        # shows the stop is within the timeout plus one heartbeat plus the VM's margin.
        dt = min(stops) - t_kill
        print(f"{kind}: drive stopped {dt:.3f} s after kill -9 of the controller")
        assert dt <= PLANT_COMMAND_TIMEOUT_S + 0.1 + VM_MARGIN_S
        if kind == "cia402":
            emcy = [f for f in after if f.can_id in (0x081, 0x082)]
            assert emcy and all(f.data[:2] == bytes([0x30, 0x81]) for f in emcy)
