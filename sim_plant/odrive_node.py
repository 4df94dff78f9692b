"""A simulated pair of ODrive axes (CANSimple) in front of the same simulated chair.

One axis per wheel, each with its own node id. Per 10 ms tick: read the CANSimple commands
(``Set_Axis_State``, ``Set_Controller_Mode``, ``Set_Input_Vel``, ``Estop``, ``Clear_Errors``),
run each axis's watchdog and speed loop, publish ``Get_Encoder_Estimates`` per axis, the gyro
(``ImuYawRate``, this project's DBC: a real chair's gyro is not on the drive) and
``SimTruth``; a ``Heartbeat`` per axis every 100 ms.

The axes behave as the real ones do where it matters for safety:
- they start IDLE (power-up) and enter CLOSED_LOOP_CONTROL only on request; the request
  clears latched errors;
- the axis watchdog is fed only by ``Set_Input_Vel``: an axis in closed loop that gets none
  for ``watchdog_timeout_s`` latches ``WATCHDOG_TIMER_EXPIRED`` and falls to IDLE;
- ``Estop`` latches ``ESTOP_REQUESTED`` and goes IDLE at once.
An IDLE axis applies 0 V: in this model the motor then brakes through its winding (a real
IDLE axis coasts; a chair's parking brake would engage).
The speed loop is a PI on the wheel speed with back-EMF feed-forward, as an ODrive's
velocity controller is a PI on the motor speed.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import can

from afc_embedded.control.types import Pose
from afc_embedded.drives.cansimple import (
    AXIS_CLOSED_LOOP,
    AXIS_IDLE,
    ERROR_ESTOP_REQUESTED,
    ERROR_WATCHDOG_EXPIRED,
    CanSimpleCodec,
)
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.receive import drain
from sim_plant import model
from sim_plant.drive_loop import speed_loop_volts
from sim_plant.faults import FaultSet
from sim_plant.node import STATE_BRAKED, STATE_FAULT, STATE_OK, PlantNode

log = logging.getLogger("afc.plant.odrive")


@dataclass
class SimAxis:
    node_id: int
    direction: int
    state: int = AXIS_IDLE
    error: int = 0
    control_mode: int = 2
    input_vel_revps: float = 0.0
    fed_ns: int | None = None
    integral_V: float = 0.0
    watchdog_trips: int = 0


class OdrivePlantNode(PlantNode):
    """``afc-sim-plant --drive odrive``: the chair behind two CANSimple axes."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: WheelchairCodec,
        params: model.ChairParams,
        faults: FaultSet,
        seed: int = 0,
        initial_pose: Pose | None = None,
        command_timeout_s: float = 0.05,
        node_ids: tuple[int, int] = (3, 4),
        direction: tuple[int, int] = (1, -1),
        simple: CanSimpleCodec | None = None,
        kp_V_per_radps: float = 4.0,
        ki_V_per_rad: float = 40.0,
    ) -> None:
        super().__init__(
            bus, codec, params, faults, seed, initial_pose, command_timeout_s=command_timeout_s
        )
        self.simple = simple or CanSimpleCodec.from_dbc()
        self.axes = (SimAxis(node_ids[0], direction[0]), SimAxis(node_ids[1], direction[1]))
        self._by_node = {a.node_id: a for a in self.axes}
        self._kp, self._ki = kp_V_per_radps, ki_V_per_rad
        # Tests kill the heartbeat alone (the drive keeps driving) with this switch.
        self.heartbeat_silent = False
        self.driver_state = STATE_BRAKED

    # ----------------------------------------------------------------- commands in
    def _intercept(self, msg: can.Message) -> bool:
        if msg.is_extended_id or msg.is_error_frame:
            return False
        axis = self._by_node.get(msg.arbitration_id >> 5)
        if axis is None:
            return False
        f = self.simple.decode(msg)
        if f is None:
            return True
        now = self._now_ns
        if f.name == "Set_Axis_State":
            req = int(f.signals["Axis_Requested_State"])
            if req == AXIS_CLOSED_LOOP:
                axis.error = 0  # requesting closed loop clears latched errors
                axis.state = AXIS_CLOSED_LOOP
                axis.integral_V = 0.0
                axis.fed_ns = now  # the watchdog starts counting on entry
                if self._motion_started_s is None:
                    self._start_scenario_clock()
            elif req == AXIS_IDLE:
                axis.state = AXIS_IDLE
        elif f.name == "Set_Input_Vel":
            axis.input_vel_revps = f.signals["Input_Vel"]
            axis.fed_ns = now
        elif f.name == "Set_Controller_Mode":
            axis.control_mode = int(f.signals["Control_Mode"])
        elif f.name == "Estop":
            axis.error |= ERROR_ESTOP_REQUESTED
            axis.state = AXIS_IDLE
            log.warning("plant: ODrive node %d: estop", axis.node_id)
        elif f.name == "Clear_Errors":
            axis.error = 0
        return True

    def _drain_frames(self, now_ns: int) -> bool:
        self._now_ns = now_ns
        got = drain(
            self.bus, self.codec, self._foreign, self.counters, self.frame_tap, self._intercept
        )
        for d in got.accepted:
            if d.name == "FaultInject":
                self._inject(d.signals)
        if got.error is not None:
            log.error("plant: receive failed: %s", got.error)
        return False

    # ----------------------------------------------------------------- the axes
    def _driver(self, now_ns: int) -> tuple[float, float]:
        out = []
        omegas = (self.state.omega_left_radps, self.state.omega_right_radps)
        for a, omega in zip(self.axes, omegas, strict=True):
            starved = a.fed_ns is None or now_ns - a.fed_ns >= self.timeout_ns
            if a.state == AXIS_CLOSED_LOOP and starved:
                a.state = AXIS_IDLE
                a.error |= ERROR_WATCHDOG_EXPIRED
                a.watchdog_trips += 1
                self.counters.command_timeouts += 1
                log.warning("plant: ODrive node %d: watchdog expired, IDLE", a.node_id)
            if a.state != AXIS_CLOSED_LOOP or a.control_mode != 2:
                a.integral_V = 0.0
                out.append(0.0)
                continue
            target = a.direction * a.input_vel_revps * 2.0 * math.pi / self.params.gear_ratio
            u, a.integral_V = speed_loop_volts(
                self.params, target, omega, a.integral_V, self._kp, self._ki, self._dt_s
            )
            out.append(u)
        if any(a.error for a in self.axes):
            self.driver_state = STATE_FAULT
        elif all(a.state == AXIS_CLOSED_LOOP for a in self.axes):
            self.driver_state = STATE_OK
        else:
            self.driver_state = STATE_BRAKED
        return out[0], out[1]

    # ----------------------------------------------------------------- frames out
    def _publish(self, now_ns: int) -> None:
        self._flush_pending(now_ns)
        st = self.state
        counts, self.sensor = self.faults.read_encoders(st, self.sensor, self.rng)
        if counts is not None:
            cpr, g = self.params.encoder_counts_per_rev, self.params.gear_ratio
            omegas = (st.omega_left_radps, st.omega_right_radps)
            for a, c, w in zip(self.axes, counts, omegas, strict=True):
                msg = self.simple.encode(
                    "Get_Encoder_Estimates",
                    a.node_id,
                    {
                        "Pos_Estimate": a.direction * c / cpr * g,
                        "Vel_Estimate": a.direction * w * g / (2.0 * math.pi),
                    },
                )
                self._emit_msg(now_ns, "WheelEncoders", msg)
        grid_counter = (self._k or 0) % 16
        effects = self.faults.effects(st.t_s, st)
        rate, self.sensor = self.faults.read_gyro(st, effects, self.sensor, self.rng)
        rate = max(-3.2, min(3.2, rate))
        self._emit(now_ns, "ImuYawRate", {"YawRate": rate}, counter=grid_counter)
        self._emit(
            now_ns,
            "SimTruth",
            {
                "TruthX": max(-32.0, min(32.0, st.x_m)),
                "TruthY": max(-32.0, min(32.0, st.y_m)),
                "TruthHeading": _wrap(st.phi_rad),
            },
        )

    def _send_status(self, now_ns: int) -> None:
        if self.heartbeat_silent:
            return
        for a in self.axes:
            msg = self.simple.encode(
                "Heartbeat",
                a.node_id,
                {
                    "Axis_Error": a.error,
                    "Axis_State": a.state,
                    "Procedure_Result": 0,
                    "Trajectory_Done_Flag": 0,
                },
            )
            self._emit_msg(now_ns, "PlantStatus", msg)

    _now_ns = 0


def _wrap(a: float) -> float:
    w = math.remainder(a, 2.0 * math.pi)
    return max(-3.1415, min(3.1415, w)) if abs(w) > 3.1415 else w
