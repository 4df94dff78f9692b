"""ODrive-style drives over CANSimple: one axis (node id) per wheel, velocity control.

- Start: both axes are asked for IDLE and velocity control with passthrough input, so a
  restarted controller never inherits an enabled drive.
- Arm (node RUNNING): ``Set_Axis_State(CLOSED_LOOP_CONTROL)``, repeated every 100 ms until
  the heartbeat shows it (the request also clears latched errors).
- Every tick: ``Set_Input_Vel`` per axis (motor rev/s). These real set-points are what feed
  the drive's axis watchdog; nothing else does.
- Stop: once the node's stop has reached BRAKE (the ramp is done, or there was nothing to
  ramp on) the axes are asked for IDLE, repeated until the heartbeat shows it. A FAULT sends
  ``Estop`` once (the drive disarms at once and latches an error).
- Health: a heartbeat older than ``drive.heartbeat_timeout_s`` is a lost drive
  (``DRIVE_LOST``); a non-zero axis error (once the axis is in closed loop: an error latched
  before the arm is cleared by the closed-loop request), or an axis that is not in closed
  loop ``drive.enable_timeout_s`` after arming (an unexpected IDLE), is a drive fault
  (``PLANT_FAULT``).
- Feedback: ``Get_Encoder_Estimates`` (motor revolutions) of both axes make one sample of
  wheel counts; the interval is the receive-time gap rounded to whole encoder periods.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import can

from afc_embedded.drives.base import (
    DriveAdapter,
    DriveCommandTick,
    DriveHealth,
    FeedbackSamples,
    WheelSample,
    motor_revs_per_s,
    wheel_counts,
)
from afc_embedded.drives.cansimple import (
    AXIS_CLOSED_LOOP,
    AXIS_IDLE,
    CONTROL_VELOCITY,
    INPUT_PASSTHROUGH,
    CanSimpleCodec,
)
from afc_embedded.drives.config import DriveConfig
from afc_embedded.errors import ConfigError
from afc_embedded.runtime.lifecycle import NodeState, StopReason

log = logging.getLogger("afc.drive.odrive")

REQUEST_REPEAT_NS = 100_000_000


@dataclass
class _Axis:
    node_id: int
    direction: int
    hb_ns: int | None = None
    axis_state: int = 0
    axis_error: int = 0
    pos_revs: float | None = None
    est_ns: int | None = None
    new_estimate: bool = False
    want_closed: bool = False
    request_ns: int | None = None  # last state request sent


class OdriveDrive(DriveAdapter):
    kind = "odrive"
    velocity_setpoints = True
    consumed = ()

    def __init__(
        self,
        cfg: DriveConfig,
        counts_per_wheel_rev: int,
        codec: CanSimpleCodec | None = None,
        reserved_ids: frozenset[int] = frozenset(),
    ) -> None:
        self.cfg = cfg
        self.codec = codec or CanSimpleCodec.from_dbc()
        self.cpr = counts_per_wheel_rev
        ids = cfg.resolved_node_ids()
        for nid in ids:
            clash = sorted(set(self.codec.node_ids_used(nid)) & reserved_ids)
            if clash:
                raise ConfigError(
                    f"drive.node_ids: ODrive node {nid} owns ids 0x{nid << 5:03x}..0x"
                    f"{(nid << 5) | 31:03x}, which collide with this project's frame(s) "
                    f"{', '.join(f'0x{i:03x}' for i in clash)}; choose node ids >= 3"
                )
        self.axes = (_Axis(ids[0], cfg.direction[0]), _Axis(ids[1], cfg.direction[1]))
        self._by_node = {a.node_id: a for a in self.axes}
        self.feedback_period_s = self.codec.cycle_time_s("Get_Encoder_Estimates")
        self._hb_timeout_ns = int(cfg.heartbeat_timeout_s * 1e9)
        self._enable_timeout_ns = int(cfg.enable_timeout_s * 1e9)
        self._samples = FeedbackSamples(self.feedback_period_s)
        self._armed_ns: int | None = None
        self._estop_sent = False
        self.state_requests = 0

    # ----------------------------------------------------------------- feedback
    def receive_ids(self) -> list[int]:
        return [
            self.codec.frame_id(n, a.node_id)
            for a in self.axes
            for n in ("Heartbeat", "Get_Encoder_Estimates", "Get_Error")
        ]

    def streams(self) -> dict[int, tuple[str, float]]:
        out = {}
        for a in self.axes:
            for n in ("Heartbeat", "Get_Encoder_Estimates"):
                out[self.codec.frame_id(n, a.node_id)] = (
                    f"{n} node {a.node_id}",
                    self.codec.cycle_time_s(n),
                )
        return out

    def intercept(self, msg: can.Message, now_ns: int) -> bool:
        if msg.is_extended_id or msg.is_error_frame:
            return False
        axis = self._by_node.get(msg.arbitration_id >> 5)
        if axis is None:
            return False
        f = self.codec.decode(msg)
        if f is None:
            return True  # the drive's id, but not a frame we read (or a bad one)
        if f.name == "Heartbeat":
            axis.hb_ns = now_ns
            axis.axis_state = int(f.signals["Axis_State"])
            err = int(f.signals["Axis_Error"])
            if err and err != axis.axis_error:
                log.error("ODrive node %d: axis error 0x%08x", axis.node_id, err)
            axis.axis_error = err
        elif f.name == "Get_Encoder_Estimates":
            axis.pos_revs = f.signals["Pos_Estimate"]
            axis.est_ns = now_ns
            axis.new_estimate = True
            self._assemble(now_ns)
        elif f.name == "Get_Error":
            axis.axis_error = int(f.signals["Active_Errors"])
        return True

    def _assemble(self, now_ns: int) -> None:
        left, right = self.axes
        if not (left.new_estimate and right.new_estimate):
            return
        assert left.pos_revs is not None and right.pos_revs is not None
        g = self.cfg.gear_ratio
        counts = (
            wheel_counts(left.pos_revs, left.direction, g, self.cpr),
            wheel_counts(right.pos_revs, right.direction, g, self.cpr),
        )
        left.new_estimate = right.new_estimate = False
        self._samples.add(counts, now_ns)

    def feedback_ids(self) -> list[int]:
        return [self.codec.frame_id("Get_Encoder_Estimates", a.node_id) for a in self.axes]

    def take_samples(self) -> list[WheelSample]:
        return self._samples.take()

    # ----------------------------------------------------------------- health
    def _alive(self, a: _Axis, now_ns: int) -> bool:
        return a.hb_ns is not None and now_ns - a.hb_ns < self._hb_timeout_ns

    def fault(self, now_ns: int, state: NodeState) -> StopReason:
        if state is not NodeState.RUNNING:
            return StopReason.NONE
        for a in self.axes:
            if not self._alive(a, now_ns):
                return StopReason.DRIVE_LOST
        late = self._armed_ns is not None and now_ns - self._armed_ns >= self._enable_timeout_ns
        for a in self.axes:
            # An error latched before this arm (a watchdog expiry while the controller was
            # away) is cleared by the closed-loop request: it counts once the axis is in
            # closed loop, or when the enable window is over.
            if a.axis_error and (a.axis_state == AXIS_CLOSED_LOOP or late):
                return StopReason.PLANT_FAULT
        if late and any(a.axis_state != AXIS_CLOSED_LOOP for a in self.axes):
            return StopReason.PLANT_FAULT
        return StopReason.NONE

    def health(self, now_ns: int) -> list[DriveHealth]:
        return [
            DriveHealth(
                side,
                a.node_id,
                self._alive(a, now_ns),
                a.axis_state == AXIS_CLOSED_LOOP,
                {AXIS_IDLE: "IDLE", AXIS_CLOSED_LOOP: "CLOSED_LOOP_CONTROL"}.get(
                    a.axis_state, str(a.axis_state)
                ),
                a.axis_error,
            )
            for side, a in zip(("left", "right"), self.axes, strict=True)
        ]

    # ----------------------------------------------------------------- commands
    def start(self) -> list[can.Message]:
        out = []
        for a in self.axes:
            out.append(self._state_request(a, AXIS_IDLE, None))
            out.append(
                self.codec.encode(
                    "Set_Controller_Mode",
                    a.node_id,
                    {"Control_Mode": CONTROL_VELOCITY, "Input_Mode": INPUT_PASSTHROUGH},
                )
            )
        return out

    def _state_request(self, a: _Axis, state: int, now_ns: int | None) -> can.Message:
        a.request_ns = now_ns
        self.state_requests += 1
        return self.codec.encode("Set_Axis_State", a.node_id, {"Axis_Requested_State": state})

    def _due(self, a: _Axis, now_ns: int) -> bool:
        return a.request_ns is None or now_ns - a.request_ns >= REQUEST_REPEAT_NS

    def commands(self, tick: DriveCommandTick) -> list[can.Message]:
        out: list[can.Message] = []
        running = tick.state is NodeState.RUNNING
        now = tick.now_ns
        if running and self._armed_ns is None:
            self._armed_ns = now
            self._estop_sent = False
            for a in self.axes:
                a.request_ns = None
        elif not running:
            self._armed_ns = None
        if tick.state is NodeState.FAULT and not self._estop_sent:
            self._estop_sent = True
            out.extend(self.codec.encode("Estop", a.node_id) for a in self.axes)
        # Enabled only while RUNNING, or while a stop ramp still needs the speed loop.
        keep = not tick.brake and (running or tick.state is NodeState.SAFE_STOP)
        for a in self.axes:
            if running and not tick.brake:
                a.want_closed = True
                if a.axis_state != AXIS_CLOSED_LOOP and self._due(a, now):
                    out.append(self._state_request(a, AXIS_CLOSED_LOOP, now))
            elif not keep:
                first = a.want_closed
                a.want_closed = False
                if first or (a.axis_state not in (AXIS_IDLE, 0) and self._due(a, now)):
                    out.append(self._state_request(a, AXIS_IDLE, now))
        g = self.cfg.gear_ratio
        for a, w in zip(self.axes, (tick.left, tick.right), strict=True):
            vel = 0.0 if tick.brake else motor_revs_per_s(w, a.direction, g)
            out.append(
                self.codec.encode(
                    "Set_Input_Vel", a.node_id, {"Input_Vel": vel, "Input_Torque_FF": 0.0}
                )
            )
        return out

    def shutdown(self) -> list[can.Message]:
        out = []
        for a in self.axes:
            out.append(
                self.codec.encode(
                    "Set_Input_Vel", a.node_id, {"Input_Vel": 0.0, "Input_Torque_FF": 0.0}
                )
            )
            out.append(self._state_request(a, AXIS_IDLE, None))
        return out
