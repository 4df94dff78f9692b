"""The controller node's lifecycle as a pure state machine.

INIT -> DISARMED -> RUNNING -> SAFE_STOP (latched) / FAULT. Two rules carry the safety:
- arming needs a run request seen to go *inactive and then active* while disarmed, so a
  request that is already present at power-up (a stuck joystick switch, a replayed log)
  never starts the chair;
- leaving SAFE_STOP or FAULT needs valid data and the run request released; the chair then
  sits DISARMED until a fresh active edge;
- a run request refused because of a trip (a motor driver reporting FAULT, a lying encoder)
  is spent: the chair does not start by itself when the cause clears, the request must be
  released and pressed again.
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple


class NodeState(IntEnum):
    INIT = 0
    DISARMED = 1
    RUNNING = 2
    SAFE_STOP = 3
    FAULT = 4


class StopReason(IntEnum):
    NONE = 0
    STOP_REQUEST = 1
    DRIVE_COMMAND_LOST = 2
    ENCODER_STALE = 3
    GYRO_STALE = 4
    NOT_FINITE = 5
    BUS_ERROR = 6
    OVERRUN = 7
    PLAUSIBILITY = 8
    TRAJECTORY_DONE = 9
    PLANT_FAULT = 10
    # An encoder sample that physics and the gyro contradict (stuck, reversed, jumping).
    ENCODER_IMPLAUSIBLE = 11
    # A motor drive stopped answering (its heartbeat is older than drive.heartbeat_timeout_s).
    DRIVE_LOST = 12


# Reasons that mean "the chair's own data or hardware is wrong" rather than "stop asked".
FAULT_REASONS = frozenset({StopReason.PLAUSIBILITY, StopReason.PLANT_FAULT})
# The members step_lifecycle reads every tick, as module names: on Python 3.11 each
# ``NodeState.X`` goes through EnumType.__getattr__ (about 70 ns against 7 ns).
_INIT, _DISARMED, _RUNNING = NodeState.INIT, NodeState.DISARMED, NodeState.RUNNING
_NONE, _DONE = StopReason.NONE, StopReason.TRAJECTORY_DONE


class LifecycleInputs(NamedTuple):
    """One tick's view of the world, already reduced to booleans by the node (a named
    tuple, like :class:`Lifecycle`: both are built every control tick)."""

    sensors_fresh: bool
    drive_fresh: bool
    run_request: bool
    stop_request: bool
    # A reason the node wants to stop for this tick (stale sensor, NaN, bus error, ...).
    trip: StopReason = StopReason.NONE
    trajectory_done: bool = False
    # False while a controlled stop is still ramping: no arming until it has braked.
    standstill: bool = True


class Lifecycle(NamedTuple):
    state: NodeState = NodeState.INIT
    reason: StopReason = StopReason.NONE
    # True once the run request has been seen inactive on a fresh DriveCommand stream.
    release_seen: bool = False
    # Increments on every entry into RUNNING: the node restarts its reference clock on it.
    arm_count: int = 0


def step_lifecycle(lc: Lifecycle, u: LifecycleInputs) -> Lifecycle:
    """Next lifecycle state. Pure: same inputs, same result."""
    released = u.drive_fresh and not u.run_request and not u.stop_request
    if lc.state is _INIT:
        if u.sensors_fresh:
            return Lifecycle(NodeState.DISARMED, StopReason.NONE, released, lc.arm_count)
        return lc
    if lc.state is _DISARMED:
        seen = lc.release_seen or released
        if not u.drive_fresh:
            seen = False  # a lost supervisor forgets the release: re-arm from scratch
        if u.trip is not _NONE and u.run_request:
            seen = False  # a request refused for a fault is spent: release, press again
        can_arm = (
            seen
            and u.drive_fresh
            and u.run_request
            and not u.stop_request
            and u.sensors_fresh
            and u.trip is _NONE
            and u.standstill
        )
        if can_arm and lc.release_seen:
            return Lifecycle(NodeState.RUNNING, StopReason.NONE, False, lc.arm_count + 1)
        return lc._replace(release_seen=seen)
    if lc.state is _RUNNING:
        reason = _running_trip(u)
        if reason is _DONE:
            return Lifecycle(NodeState.DISARMED, reason, False, lc.arm_count)
        if reason is not _NONE:
            state = NodeState.FAULT if reason in FAULT_REASONS else NodeState.SAFE_STOP
            return Lifecycle(state, reason, False, lc.arm_count)
        return lc
    # SAFE_STOP and FAULT are latched until data is valid and the request is released.
    if released and u.sensors_fresh and u.trip is _NONE:
        return Lifecycle(NodeState.DISARMED, lc.reason, True, lc.arm_count)
    return lc


def _running_trip(u: LifecycleInputs) -> StopReason:
    if u.trip is not _NONE:
        return u.trip
    if not u.drive_fresh:
        return StopReason.DRIVE_COMMAND_LOST
    if u.stop_request or not u.run_request:
        return StopReason.STOP_REQUEST
    if u.trajectory_done:
        return StopReason.TRAJECTORY_DONE
    return _NONE
