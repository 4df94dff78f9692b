"""The drive interface every adapter implements (a ros2_control-style hardware interface).

Per control tick the node (1) offers every received frame to :meth:`DriveAdapter.intercept`
(the drive's own protocol) and every accepted DBC frame to :meth:`DriveAdapter.on_decoded`,
(2) takes the wheel feedback samples the adapter assembled (:meth:`take_samples`), (3) asks
:meth:`fault` whether the drives are healthy, and (4) sends the frames :meth:`commands`
returns for this tick's wheel command. The node's lifecycle decides; the adapter only obeys:
drives are enabled only while the node is RUNNING and disabled again on every stop.

Units at this interface: wheel set-points are volts (``velocity_setpoints`` False, the drive
is a voltage amplifier) or wheel speeds in rad/s (True, the drive closes its own speed loop);
feedback is cumulative wheel counts in the controller's ``geometry.encoder_counts_per_rev``,
modulo 2**24, the same as ``WheelEncoders`` carries.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

import can

from afc_embedded.runtime.lifecycle import NodeState, StopReason

COUNT_MODULUS = 1 << 24


class WheelSample(NamedTuple):
    """One feedback sample: cumulative wheel counts and the feedback periods since the last.

    ``exact``: the periods come from a sequence number the sender puts in the frame (this
    project's E2E counter). Without one (CiA 402 and ODrive feedback) they are inferred from
    receive times, and a sender or receiver late by half a period or more can make them
    one off: the plausibility check then allows for that (``runtime/plausibility.py``).
    """

    counts: tuple[int, int]
    steps: int = 1
    exact: bool = True


class DriveCommandTick(NamedTuple):
    """The node's decision for this tick, as the adapter sees it (a named tuple: one is
    built every control tick)."""

    state: NodeState
    brake: bool
    left: float  # V or rad/s, see DriveAdapter.velocity_setpoints
    right: float
    now_ns: int


@dataclass
class DriveHealth:
    """What ``--check`` and the logs show about one drive."""

    name: str
    node_id: int
    alive: bool
    enabled: bool
    state: str
    error: int


class DriveAdapter(ABC):
    kind: str = "?"
    velocity_setpoints: bool = False
    # This project's DBC messages the adapter consumes (besides the drive's own protocol).
    consumed: tuple[str, ...] = ()
    # Nominal period of the feedback stream (s): the odometry's sample interval unit.
    feedback_period_s: float = 0.010

    def intercept(self, msg: can.Message, now_ns: int) -> bool:
        """Frames of the drive's own protocol; True when the frame was the drive's."""
        return False

    def on_decoded(self, name: str, signals: dict[str, float], now_ns: int) -> bool:
        """An accepted frame of this project's DBC; True when the adapter used it."""
        return False

    @abstractmethod
    def take_samples(self) -> list[WheelSample]:
        """Feedback samples assembled since the last call, oldest first."""

    @abstractmethod
    def commands(self, tick: DriveCommandTick) -> list[can.Message]:
        """The frames to send for this tick's wheel command (set-points, state requests)."""

    def fault(self, now_ns: int, state: NodeState) -> StopReason:
        """NONE while the drives are healthy; otherwise why the node must stop."""
        return StopReason.NONE

    def start(self) -> list[can.Message]:
        """Frames sent once at node start: the drives to a known, not enabled state."""
        return []

    def shutdown(self) -> list[can.Message]:
        """Frames sent when the node exits: zero set-points and drives disabled."""
        return []

    def receive_ids(self) -> list[int]:
        """Standard frame ids the adapter listens to (SocketCAN kernel filters)."""
        return []

    def health(self, now_ns: int) -> list[DriveHealth]:
        return []

    def streams(self) -> dict[int, tuple[str, float]]:
        """The drive protocol's cyclic streams to the controller: id -> (name, cycle s)."""
        return {}

    def feedback_ids(self) -> list[int]:
        """Ids of the wheel feedback frames (what ``--sensor-sync`` phases the tick to)."""
        return []

    def silent_until_started(self) -> dict[int, str]:
        """Streams that a listen-only controller cannot expect (id -> why)."""
        return {}


def wheel_counts(motor_revs: float, direction: int, gear_ratio: float, counts_per_rev: int) -> int:
    """Motor-side revolutions -> cumulative wheel counts (wrapping like WheelEncoders)."""
    wheel_revs = direction * motor_revs / gear_ratio
    return round(wheel_revs * counts_per_rev) % COUNT_MODULUS


def motor_revs_per_s(wheel_radps: float, direction: int, gear_ratio: float) -> float:
    """Wheel speed (rad/s) -> motor-side revolutions per second."""
    return direction * wheel_radps * gear_ratio / (2.0 * math.pi)


def steps_between(prev_ns: int | None, now_ns: int, period_s: float) -> int:
    """Feedback periods between two receive times, rounded (receive jitter under half a
    period does not become speed noise)."""
    if prev_ns is None:
        return 1
    return max(1, round((now_ns - prev_ns) / (period_s * 1e9)))


class FeedbackSamples:
    """Wheel samples of a drive whose feedback frames carry no counter, with their intervals.

    The interval of a sample is the receive-time gap to the previous one, rounded to whole
    feedback periods (``steps_between``). Receive time is the tick's time: a controller that
    was late drains several samples in one tick, and those came one period apart, not at
    once. So the samples of one drain share the gap since the previous drain's last sample:
    each gets one period, the first the rest of the gap (a lost frame before the backlog).
    Without this, a backlog of two became one sample of half the speed and one of full
    speed: a spurious acceleration that the plausibility check stops the chair for.
    """

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._samples: list[WheelSample] = []
        self._last_ns: int | None = None  # receive time of the latest sample
        self._base_ns: int | None = None  # receive time of the sample before this drain
        self._first = 0  # index in _samples of this drain's first sample

    def add(self, counts: tuple[int, int], now_ns: int) -> None:
        if now_ns != self._last_ns or not self._samples:
            self._base_ns, self._first = self._last_ns, len(self._samples)
        self._last_ns = now_ns
        self._samples.append(WheelSample(counts, 1))
        batch = self._samples[self._first :]
        total = steps_between(self._base_ns, now_ns, self.period_s)
        steps = [max(1, total - (len(batch) - 1))] + [1] * (len(batch) - 1)
        self._samples[self._first :] = [
            WheelSample(s.counts, n, exact=False) for s, n in zip(batch, steps, strict=True)
        ]

    def take(self) -> list[WheelSample]:
        out, self._samples = self._samples, []
        return out
