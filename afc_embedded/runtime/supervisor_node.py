"""A scripted SUPERVISOR (the joystick/HMI module): streams ``DriveCommand``.

It holds the run request inactive at first, then raises it: the controller only arms on
that inactive-to-active edge. Used by ``afc-demo``, the tests and ``afc-supervisor``.
"""

from __future__ import annotations

import contextlib
import logging
from dataclasses import dataclass

import can

from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.scheduler import FixedRateScheduler, PeriodicTask

log = logging.getLogger("afc.supervisor")

TRAJECTORY_SELECT = {"keep": 0, "artemic": 1, "figure-eight": 2, "waypoints": 3}


@dataclass(frozen=True, slots=True)
class SupervisorScript:
    """When to press and release the run switch, in seconds since the node started."""

    arm_at_s: float = 0.5
    release_at_s: float | None = None
    stop_at_s: float | None = None
    trajectory_select: int = 0
    # Live law switches: (seconds since start, ControllerSelect value), in time order.
    switches: tuple[tuple[float, int], ...] = ()

    def controller_select(self, t_s: float) -> int:
        """ControllerSelect at ``t_s``: the last switch due, 0 (KEEP) before the first."""
        value = 0
        for at_s, select in self.switches:
            if t_s >= at_s:
                value = select
        return value

    def run_request(self, t_s: float) -> bool:
        if t_s < self.arm_at_s:
            return False
        return self.release_at_s is None or t_s < self.release_at_s

    def stop_request(self, t_s: float) -> bool:
        return self.stop_at_s is not None and t_s >= self.stop_at_s


class SupervisorNode:
    def __init__(
        self,
        bus: can.BusABC,
        codec: WheelchairCodec,
        script: SupervisorScript,
        kernel_periodic: bool = False,
        time_scale: float = 1.0,
    ) -> None:
        self.bus = bus
        self.codec = codec
        self.script = script
        self.frames_sent = 0
        self.send_errors = 0
        self.silent = False  # tests set this to simulate a dead joystick module
        self._t0_ns: int | None = None
        # Kernel-timed sending (SocketCAN broadcast manager): the node hands the kernel the
        # 16 frames of one E2E counter cycle and only touches them when the request changes.
        self.kernel_periodic = kernel_periodic
        # The kernel times those frames by the wall clock, not by this node's clock: under
        # --time-scale K (a ScaledClock) its period is stretched by K here, like the rest.
        self.time_scale = time_scale
        self._task: can.broadcastmanager.CyclicSendTaskABC | None = None
        self._content: tuple[int, ...] | None = None
        period = int(codec.cycle_time_s("DriveCommand") * 1e9)
        self.scheduler = FixedRateScheduler(
            "supervisor", [PeriodicTask("drive", period, self._tick)]
        )

    def _tick(self, now_ns: int) -> None:
        if self._t0_ns is None:
            self._t0_ns = now_ns
        if self.silent:
            return
        t = (now_ns - self._t0_ns) / 1e9
        content = (
            int(self.script.run_request(t)),
            int(self.script.stop_request(t)),
            self.script.trajectory_select,
            self.script.controller_select(t),
        )
        if self.kernel_periodic:
            self._kernel_send(content)
            return
        msg = self.codec.encode("DriveCommand", self._signals(content))
        try:
            self.bus.send(msg)
            self.frames_sent += 1
        except (can.CanError, OSError) as e:
            self._send_failed(e)

    @staticmethod
    def _signals(content: tuple[int, ...]) -> dict[str, float | int]:
        run, stop, traj = content[:3]
        out: dict[str, float | int] = {
            "RunRequest": run,
            "StopRequest": stop,
            "TrajectorySelect": traj,
        }
        if len(content) > 3:
            out["ControllerSelect"] = content[3]
        return out

    def counter_cycle(self, content: tuple[int, ...]) -> list[can.Message]:
        """One full E2E counter cycle (counters 0..15) of the same DriveCommand content."""
        return [
            self.codec.encode("DriveCommand", self._signals(content), counter=k) for k in range(16)
        ]

    def _kernel_send(self, content: tuple[int, ...]) -> None:
        if content == self._content:
            return
        frames = self.counter_cycle(content)
        try:
            if self._task is None:
                period = self.codec.cycle_time_s("DriveCommand") * self.time_scale
                self._task = self.bus.send_periodic(frames, period)
            else:
                # An update without SETTIMER: the kernel keeps its place in the sequence, so
                # the receiver's counter runs on without a gap.
                self._task.modify_data(frames)  # type: ignore[attr-defined]
            self._content = content
        except (can.CanError, OSError, ValueError) as e:
            self._send_failed(e)

    def _send_failed(self, e: Exception) -> None:
        self.send_errors += 1
        if self.send_errors == 1:
            log.error("supervisor: send failed: %s", e)

    def shutdown(self) -> None:
        """Release the run switch and request a stop on the way out."""
        stop = {"RunRequest": 0, "StopRequest": 1, "TrajectorySelect": 0}
        if self._task is not None:
            with contextlib.suppress(can.CanError, OSError):
                self._task.stop()
            self._task = None
            # The kernel stopped somewhere in its 16-counter cycle, which the codec's own
            # counter did not follow: a lone frame would be REPEATED or out of sequence at
            # the receiver in 14 of 16 places. Three consecutive counters get it through
            # wherever the kernel stopped (the first may only re-sync the receiver; one more
            # covers a receiver that needs a sync frame). They take the codec's own sequence,
            # so a second shutdown's frame follows them.
            n = 3
        else:
            n = 1
        msgs = [self.codec.encode("DriveCommand", stop) for _ in range(n)]
        for msg in msgs:
            with contextlib.suppress(can.CanError, OSError):
                self.bus.send(msg)
