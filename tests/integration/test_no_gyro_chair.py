"""A chair without a gyro: ``[drive] gyro = false`` arms and tracks on wheel odometry; the
default still refuses to move without the gyro stream."""

from __future__ import annotations

from typing import Any

import pytest

from afc_embedded.runtime.lifecycle import NodeState

from .drive_rig import DriveRig


def _silence_gyro(rig: DriveRig) -> None:
    plant = rig.loop.plant
    emit = plant._emit

    def no_gyro(now_ns: int, name: str, values: dict[str, Any], counter: int | None = None) -> None:
        if name != "ImuYawRate":
            emit(now_ns, name, values, counter=counter)

    plant._emit = no_gyro  # type: ignore[method-assign]


@pytest.mark.parametrize("gyro", [True, False])
def test_no_gyro_stream(gyro: bool) -> None:
    rig = DriveRig("odrive", arm_at_s=0.5, gyro=gyro)
    try:
        _silence_gyro(rig)
        rig.run_until(4.0)
        if gyro:
            assert rig.state() in (NodeState.INIT, NodeState.DISARMED)  # no gyro: never armed
            assert rig.wheel_speed() < 1e-3
        else:
            assert rig.state() is NodeState.RUNNING
            assert rig.wheel_speed() > 0.3
            assert max(abs(e) for e in rig.controller.last_errors) < 0.05
    finally:
        rig.close()
