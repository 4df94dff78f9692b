"""TESTER-side scoring from the bus alone: ``SimTruth`` (the plant's ground truth) against
``ReferenceState`` (the reference the controller is tracking at that instant).

Each reference frame is paired with the newest truth frame. In lock-step both come from
the same tick; across processes they can be up to one 10 ms period apart (an error of at
most v * 10 ms, under 4 mm on the default circuit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import can

from afc_embedded.control.kinematics import tracking_errors
from afc_embedded.control.types import Pose
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.scheduler import FixedRateScheduler, PeriodicTask

#: The messages the scorer reads; it never decodes another.
SCORED = ("SimTruth", "ReferenceState", "ControllerStatus")


@dataclass
class TrackingLog:
    t_s: list[float] = field(default_factory=list)
    ref: list[tuple[float, float, float]] = field(default_factory=list)
    truth: list[tuple[float, float, float]] = field(default_factory=list)
    errors: list[tuple[float, float, float]] = field(default_factory=list)

    def rmse(self) -> dict[str, float]:
        n = len(self.errors)
        if n == 0:
            nan = float("nan")
            return {
                "rmse_x_e_m": nan,
                "rmse_y_e_m": nan,
                "rmse_phi_e_rad": nan,
                "rmse_position_m": nan,
                "rmse_heading_rad": nan,
            }
        sx = sum(e[0] ** 2 for e in self.errors) / n
        sy = sum(e[1] ** 2 for e in self.errors) / n
        sp = sum(e[2] ** 2 for e in self.errors) / n
        return {
            "rmse_x_e_m": math.sqrt(sx),
            "rmse_y_e_m": math.sqrt(sy),
            "rmse_phi_e_rad": math.sqrt(sp),
            "rmse_position_m": math.sqrt(sx + sy),
            "rmse_heading_rad": math.sqrt(sp),
        }


class TruthScorer:
    """Listens only; never sends. Keeps every paired sample for the report and the plot."""

    def __init__(
        self, bus: can.BusABC, codec: WheelchairCodec, *, scored_only: bool = False
    ) -> None:
        self.bus = bus
        self.codec = codec
        self.log = TrackingLog()
        self.truth: Pose | None = None
        self.frames_received = 0
        self.controller_states: list[tuple[float, int, int]] = []
        # By default every frame is decoded, so the codec's E2E counts cover the whole bus
        # (a TESTER checks them). ``scored_only`` skips the rest by id, as nodes do: the
        # in-process closed loop, whose E2E figures come from the nodes' own codecs.
        self._foreign = codec.foreign_ids(SCORED) if scored_only else frozenset()
        period = int(codec.cycle_time_s("SimTruth") * 1e9)
        self.scheduler = FixedRateScheduler("scorer", [PeriodicTask("score", period, self.poll)])

    def poll(self, now_ns: int = 0) -> None:
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                return
            self.frames_received += 1
            if msg.arbitration_id in self._foreign and not msg.is_error_frame:
                continue
            d = self.codec.decode(msg)
            if not d.accepted:
                continue
            s = d.signals
            if d.name == "SimTruth":
                self.truth = Pose(s["TruthX"], s["TruthY"], s["TruthHeading"])
            elif d.name == "ReferenceState" and self.truth is not None:
                ref = Pose(s["RefX"], s["RefY"], s["RefHeading"])
                self.log.t_s.append(s["RefTime"])
                self.log.ref.append((ref.x_m, ref.y_m, ref.phi_rad))
                t = self.truth
                self.log.truth.append((t.x_m, t.y_m, t.phi_rad))
                self.log.errors.append(tracking_errors(ref, t))
            elif d.name == "ControllerStatus":
                self.controller_states.append(
                    (now_ns / 1e9, int(s["NodeState"]), int(s["StopReason"]))
                )
