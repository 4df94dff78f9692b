"""Arming is debounced: one stray DriveCommand that passes E2E cannot arm the chair;
a release stops it at once."""

from __future__ import annotations

from collections.abc import Callable

from afc_embedded.runtime.lifecycle import NodeState, StopReason
from tests.integration.conftest import Rig

RigFactory = Callable[..., Rig]
# The documented debounce (docs/safety.md), stated here, not imported from the code.
ARM_DEBOUNCE = 3


def _released_and_silent(rig: Rig) -> int:
    """Supervisor streams 'released' and then goes quiet; returns its next E2E counter."""
    rig.supervisor.run = False
    rig.run_for(0.2)
    assert rig.state() is NodeState.DISARMED
    rig.supervisor.silent = True
    next_counter = rig.supervisor.codec.encode(
        "DriveCommand", {"RunRequest": 0, "StopRequest": 0, "TrajectorySelect": 0}
    )
    # That encode consumed a counter value of the supervisor's sender; read it from the frame.
    return (next_counter.data[1] & 0x0F) + 1


def test_one_valid_run_frame_does_not_arm(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    counter = _released_and_silent(rig) % 16
    run: dict[str, float | int] = {"RunRequest": 1, "StopRequest": 0, "TrajectorySelect": 0}
    for k in range(ARM_DEBOUNCE - 1):
        rig.send("DriveCommand", run, counter=(counter + k) % 16)
        rig.run_for(0.02)
    assert rig.state() is NodeState.DISARMED
    assert rig.controller.counters.nonzero_commands == 0
    # The frames were accepted as valid; it is the debounce, not E2E, that held them.
    assert rig.controller.drive.values["RunRequest"] == 1
    rig.send("DriveCommand", run, counter=(counter + ARM_DEBOUNCE - 1) % 16)
    rig.run_for(0.02)
    assert rig.state() is NodeState.RUNNING


def test_release_while_running_stops_on_the_first_frame(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    rig.supervisor.run = False
    rig.run_until(lambda: rig.state() is not NodeState.RUNNING, max_s=0.05)
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.STOP_REQUEST)
