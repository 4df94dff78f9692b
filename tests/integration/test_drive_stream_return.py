"""A DriveCommand stream that returns after being stale counts its agreeing frames from
zero: 3 frames (the documented debounce) confirm a value, whatever came before the loss."""

from __future__ import annotations

from collections.abc import Callable

from afc_embedded.runtime.lifecycle import NodeState

from .conftest import Rig

RigFactory = Callable[..., Rig]
RUN: dict[str, float | int] = {"RunRequest": 1, "StopRequest": 0, "TrajectorySelect": 0}
RELEASE: dict[str, float | int] = {"RunRequest": 0, "StopRequest": 0, "TrajectorySelect": 0}


def _released_then_lost(rig: Rig) -> int:
    """Release confirmed by the supervisor's stream, then the stream stale; next counter."""
    rig.supervisor.run = False
    rig.run_for(0.2)
    assert rig.state() is NodeState.DISARMED
    rig.supervisor.silent = True
    probe = rig.supervisor.codec.encode("DriveCommand", RELEASE)
    rig.run_for(0.3)  # DriveCommand stale (100 ms)
    assert not rig.controller.drive.fresh(rig.now_ns)
    return ((probe.data[1] & 0x0F) + 1) % 16


def _frames(rig: Rig, values: dict[str, float | int], n: int, counter: int) -> int:
    for _ in range(n):
        rig.send("DriveCommand", values, counter=counter)
        counter = (counter + 1) % 16
        rig.run_for(0.02)
    return counter


def test_two_release_frames_after_the_return_do_not_confirm_the_release(
    rig_factory: RigFactory,
) -> None:
    rig = rig_factory()
    c = _released_then_lost(rig)
    # Before the loss the release had been repeated many times: those frames do not count.
    c = _frames(rig, RELEASE, 2, c)
    _frames(rig, RUN, 6, c)
    assert rig.state() is NodeState.DISARMED  # no confirmed release, so no arming edge
    assert rig.controller.counters.nonzero_commands == 0


def test_three_release_frames_after_the_return_then_three_run_frames_arm(
    rig_factory: RigFactory,
) -> None:
    rig = rig_factory()
    c = _released_then_lost(rig)
    c = _frames(rig, RELEASE, 3, c)
    c = _frames(rig, RUN, 2, c)
    assert rig.state() is NodeState.DISARMED
    _frames(rig, RUN, 1, c)
    assert rig.state() is NodeState.RUNNING
