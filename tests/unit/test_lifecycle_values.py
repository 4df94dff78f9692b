"""Every transition of the lifecycle gives exactly the documented value: state, reason,
whether a release has been seen, and the arm count (mutation testing found the fields of
the returned states unchecked)."""

from __future__ import annotations

from afc_embedded.runtime.lifecycle import (
    Lifecycle,
    LifecycleInputs,
    NodeState,
    StopReason,
    step_lifecycle,
)

OK = LifecycleInputs(sensors_fresh=True, drive_fresh=True, run_request=False, stop_request=False)
RUN = LifecycleInputs(sensors_fresh=True, drive_fresh=True, run_request=True, stop_request=False)
LOST = LifecycleInputs(sensors_fresh=True, drive_fresh=False, run_request=False, stop_request=False)


def test_init_to_disarmed_keeps_the_arm_count_and_notes_the_release() -> None:
    lc = Lifecycle(NodeState.INIT, StopReason.NONE, False, 4)
    assert step_lifecycle(lc, OK) == Lifecycle(NodeState.DISARMED, StopReason.NONE, True, 4)
    assert step_lifecycle(lc, RUN) == Lifecycle(NodeState.DISARMED, StopReason.NONE, False, 4)


def test_a_lost_stream_while_disarmed_sets_release_seen_false() -> None:
    lc = Lifecycle(NodeState.DISARMED, StopReason.NONE, True, 2)
    assert step_lifecycle(lc, LOST) == Lifecycle(NodeState.DISARMED, StopReason.NONE, False, 2)


def test_arming_gives_running_none_no_release_and_counts() -> None:
    lc = Lifecycle(NodeState.DISARMED, StopReason.TRAJECTORY_DONE, True, 2)
    assert step_lifecycle(lc, RUN) == Lifecycle(NodeState.RUNNING, StopReason.NONE, False, 3)


def test_trajectory_end_disarms_with_its_reason() -> None:
    lc = Lifecycle(NodeState.RUNNING, StopReason.NONE, False, 3)
    done = LifecycleInputs(True, True, True, False, trajectory_done=True)
    assert step_lifecycle(lc, done) == Lifecycle(
        NodeState.DISARMED, StopReason.TRAJECTORY_DONE, False, 3
    )


def test_a_trip_latches_with_no_release_seen() -> None:
    lc = Lifecycle(NodeState.RUNNING, StopReason.NONE, False, 3)
    trip = LifecycleInputs(True, True, True, False, trip=StopReason.ENCODER_STALE)
    assert step_lifecycle(lc, trip) == Lifecycle(
        NodeState.SAFE_STOP, StopReason.ENCODER_STALE, False, 3
    )
    # The release while stopped unlatches to DISARMED, keeping the reason, release seen.
    stopped = step_lifecycle(lc, trip)
    assert step_lifecycle(stopped, OK) == Lifecycle(
        NodeState.DISARMED, StopReason.ENCODER_STALE, True, 3
    )


def test_a_run_request_refused_for_a_trip_is_spent() -> None:
    # A press while a trip holds the chair (a driver in FAULT) does not arm, and it does not
    # arm later either when the trip clears with the switch still held: release, press again.
    lc = Lifecycle(NodeState.DISARMED, StopReason.NONE, True, 1)
    refused = LifecycleInputs(True, True, True, False, trip=StopReason.PLANT_FAULT)
    lc = step_lifecycle(lc, refused)
    assert lc == Lifecycle(NodeState.DISARMED, StopReason.NONE, False, 1)
    assert step_lifecycle(lc, RUN) == lc  # still held, trip gone: no arming
    lc = step_lifecycle(step_lifecycle(lc, OK), RUN)
    assert lc == Lifecycle(NodeState.RUNNING, StopReason.NONE, False, 2)
    # A trip without a run request leaves a release already seen alone.
    quiet = LifecycleInputs(True, True, False, False, trip=StopReason.PLANT_FAULT)
    seen = Lifecycle(NodeState.DISARMED, StopReason.NONE, True, 1)
    assert step_lifecycle(seen, quiet) == seen
