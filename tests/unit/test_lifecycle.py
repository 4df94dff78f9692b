"""The node lifecycle: no movement before arming, latched stops, re-arm on a fresh edge."""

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


def run(lc: Lifecycle, *inputs: LifecycleInputs) -> Lifecycle:
    for u in inputs:
        lc = step_lifecycle(lc, u)
    return lc


def test_init_waits_for_sensor_data() -> None:
    no_data = LifecycleInputs(False, True, False, False)
    assert run(Lifecycle(), no_data, no_data).state is NodeState.INIT
    assert run(Lifecycle(), no_data, OK).state is NodeState.DISARMED


def test_run_request_present_at_power_up_does_not_arm() -> None:
    lc = run(Lifecycle(), RUN, RUN, RUN, RUN)
    assert lc.state is NodeState.DISARMED
    # Only after the request is seen inactive does the next active edge arm.
    lc = run(lc, OK, RUN)
    assert lc.state is NodeState.RUNNING
    assert lc.arm_count == 1


def test_stop_request_and_lost_stream_latch_a_safe_stop() -> None:
    armed = run(Lifecycle(), OK, OK, RUN)
    assert armed.state is NodeState.RUNNING
    stopped = step_lifecycle(armed, LifecycleInputs(True, True, True, True))
    assert (stopped.state, stopped.reason) == (NodeState.SAFE_STOP, StopReason.STOP_REQUEST)
    lost = step_lifecycle(armed, LifecycleInputs(True, False, False, False))
    assert (lost.state, lost.reason) == (NodeState.SAFE_STOP, StopReason.DRIVE_COMMAND_LOST)
    # Still latched while the run request is held, even with perfect data.
    assert run(lost, RUN, RUN).state is NodeState.SAFE_STOP


def test_rearm_needs_release_then_press() -> None:
    lc = run(Lifecycle(), OK, OK, RUN)
    lc = step_lifecycle(lc, LifecycleInputs(True, True, True, False, trip=StopReason.ENCODER_STALE))
    assert lc.state is NodeState.SAFE_STOP
    lc = run(lc, OK)
    assert lc.state is NodeState.DISARMED
    lc = run(lc, RUN)
    assert lc.state is NodeState.RUNNING
    assert lc.arm_count == 2


def test_trip_while_stale_does_not_release() -> None:
    lc = run(Lifecycle(), OK, OK, RUN)
    lc = step_lifecycle(lc, LifecycleInputs(True, True, True, False, trip=StopReason.GYRO_STALE))
    stale = LifecycleInputs(False, True, False, False)
    assert run(lc, stale, stale).state is NodeState.SAFE_STOP


def test_plausibility_is_a_fault_and_trajectory_end_disarms() -> None:
    armed = run(Lifecycle(), OK, OK, RUN)
    f = step_lifecycle(
        armed, LifecycleInputs(True, True, True, False, trip=StopReason.PLAUSIBILITY)
    )
    assert f.state is NodeState.FAULT
    done = step_lifecycle(armed, LifecycleInputs(True, True, True, False, trajectory_done=True))
    assert (done.state, done.reason) == (NodeState.DISARMED, StopReason.TRAJECTORY_DONE)
    # After the end, holding the request does not restart the trajectory.
    assert run(done, RUN, RUN).state is NodeState.DISARMED


def test_losing_the_supervisor_while_disarmed_forgets_the_release() -> None:
    lc = run(Lifecycle(), OK, OK)
    assert lc.release_seen
    lc = run(lc, LifecycleInputs(True, False, False, False))
    assert not lc.release_seen
    # Supervisor comes back with the request already active: no arming.
    assert run(lc, RUN, RUN).state is NodeState.DISARMED
