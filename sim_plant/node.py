"""The PLANT node: the simulated motor drivers, wheel encoders and gyro on a CAN bus.

Per 10 ms tick: drain the bus (MotorCommand, FaultInject), run the driver's command
watchdog, publish the sensors for the current state, then integrate the chair over the
period with the commanded voltages. Bus faults from the scenario act on the outgoing frames
after E2E protection, so receivers see exactly what a faulty bus would deliver.

The drivers protect the chair by themselves: a missing, stale or invalid command stream
brakes the wheels (``COMMAND_TIMEOUT_STOP``), and that stop is latched until a valid BRAKE
command is seen, so a controller that reappears mid-motion cannot jerk the chair.
"""

from __future__ import annotations

import logging
import math
import random
from collections.abc import Callable
from dataclasses import dataclass, replace

import can

from afc_embedded.control.types import Pose
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.receive import drain
from afc_embedded.runtime.scheduler import FixedRateScheduler, PeriodicTask
from sim_plant import model
from sim_plant.faults import FaultSet, FaultSpec, SensorState

log = logging.getLogger("afc.plant")

CONSUMED = ("MotorCommand", "FaultInject")
MODE_BRAKE, MODE_VOLTAGE, MODE_WHEEL_VELOCITY = 0, 1, 2
STATE_OK, STATE_TIMEOUT, STATE_FAULT, STATE_BRAKED = 0, 1, 2, 3
COUNT_MODULUS = 1 << 24
YAW_RATE_LIMIT = 3.2
# Overcurrent protection: a motor current at or above this share of the driver's current
# limit for OVERCURRENT_TICKS consecutive ticks (a blocked wheel under drive) is a FAULT.
OVERCURRENT_FRACTION = 0.9
OVERCURRENT_TICKS = 5


@dataclass
class PlantCounters:
    ticks: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    frames_foreign: int = 0  # other nodes' messages, skipped before decode
    frames_dropped: int = 0
    frames_delayed: int = 0
    frames_corrupted: int = 0
    command_timeouts: int = 0
    missed_activations: int = 0
    send_errors: int = 0
    faults_injected: int = 0


class PlantNode:
    def __init__(
        self,
        bus: can.BusABC,
        codec: WheelchairCodec,
        params: model.ChairParams,
        faults: FaultSet,
        seed: int = 0,
        initial_pose: Pose | None = None,
        command_timeout_s: float = 0.05,
        velocity_gain_V_per_radps: float = 4.0,
    ) -> None:
        if not 0.0 < command_timeout_s <= 1.0:
            raise ValueError(f"command_timeout_s: expected 0 < t <= 1 s, got {command_timeout_s}")
        self.bus = bus
        self.codec = codec
        self._foreign = codec.foreign_ids(CONSUMED)
        self.params = params
        self.faults = faults
        self._scenario_faults = faults.faults
        self.rng = random.Random(seed)
        self.state = model.initial_state(initial_pose)
        self.sensor = SensorState(model.encoder_counts(params, self.state))
        self.counters = PlantCounters()
        self.timeout_ns = int(command_timeout_s * 1e9)
        self._kv = velocity_gain_V_per_radps
        self._dt_s = codec.cycle_time_s("WheelEncoders")
        self._t0_ns: int | None = None
        self._cmd_rx_ns: int | None = None
        self._cmd: tuple[int, float, float] = (MODE_BRAKE, 0.0, 0.0)
        # Latched timeout stop: starts latched (no command yet), cleared by a BRAKE command.
        self._timed_out = True
        self.driver_state = STATE_BRAKED
        self._motion_started_s: float | None = None
        self._overcurrent_ticks = 0
        self._overcurrent = False  # latched FAULT, cleared only by FaultInject ClearAll
        self._pending: list[tuple[int, can.Message]] = []
        self.frame_tap: Callable[[can.Message], None] | None = None
        period_ns = round(self._dt_s * 1e9)
        self._period_ns = period_ns
        self._k: int | None = None
        self._volts: tuple[float, float] = (0.0, 0.0)
        self.scheduler = FixedRateScheduler(
            "plant",
            [
                PeriodicTask("physics", period_ns, self._tick),
                PeriodicTask(
                    "status",
                    int(codec.cycle_time_s("PlantStatus") * 1e9),
                    self._send_status,
                    offset_ns=period_ns // 2,
                ),
            ],
        )

    @property
    def t_s(self) -> float:
        return self.state.t_s

    # ----------------------------------------------------------------- the tick
    def _tick(self, now_ns: int) -> None:
        if self._t0_ns is None:
            self._t0_ns = now_ns
        # The activation's place on the absolute 10 ms grid. The physics catch up with the
        # clock over every period since the last activation (a real chair does not pause
        # while a CPU is busy), and the sensor frames' E2E counters follow the grid, so a
        # missed activation looks to the receiver exactly like a lost frame.
        k = round((now_ns - self._t0_ns) / self._period_ns)
        if self._k is not None:
            steps = k - self._k
            if steps <= 0:
                return
            self.counters.missed_activations += steps - 1
            self.state = model.step(
                self.params, self.state, self._volts, self.faults.effects, steps * self._dt_s
            )
        self._k = k
        self.counters.ticks += 1
        self._drain(now_ns)
        self._volts = self._driver(now_ns)
        self._publish(now_ns)

    def _drain(self, now_ns: int) -> None:
        got_command = False
        try:
            got_command = self._drain_frames(now_ns)
        finally:
            # AUTOSAR NO_NEW_DATA: a tick without a command widens the counter window, so
            # a lost MotorCommand is OK_SOME_LOST (counted), not a WRONG_SEQUENCE error.
            if not got_command:
                self.codec.check_no_data("MotorCommand")

    def _drain_frames(self, now_ns: int) -> bool:
        got_command = False
        got = drain(self.bus, self.codec, self._foreign, self.counters, self.frame_tap)
        for d in got.accepted:
            if d.name == "MotorCommand":
                s = d.signals
                self._cmd = (int(s["Mode"]), float(s["LeftSetpoint"]), float(s["RightSetpoint"]))
                self._cmd_rx_ns = now_ns
                got_command = True
                if self._cmd[0] == MODE_BRAKE:
                    self._timed_out = False
            elif d.name == "FaultInject":
                self._inject(d.signals)
        if got.error is not None:
            log.error("plant: receive failed: %s", got.error)
        return got_command

    def _inject(self, s: dict[str, float]) -> None:
        if int(s.get("ClearAll", 0)) or int(s["FaultType"]) == 0:
            self.faults = self.faults.cleared()
            self._overcurrent = False
            log.info("plant: all faults cleared at t=%.2f s", self.t_s)
            return
        types = self.codec.choices("FaultInject", "FaultType")
        wheels = self.codec.choices("FaultInject", "Wheel")
        try:
            spec = FaultSpec.from_inject(
                types[int(s["FaultType"])],
                wheels.get(int(s["Wheel"]), "LEFT"),
                float(s["Amplitude"]),
                self.t_s + float(s["Onset"]),
                float(s["Duration"]),
            )
        except (KeyError, ValueError) as e:
            log.warning("plant: FaultInject rejected: %s", e)
            return
        self.faults = self.faults.with_fault(spec)
        self.counters.faults_injected += 1
        log.info("plant: fault injected: %s", spec)

    def _driver(self, now_ns: int) -> tuple[float, float]:
        fresh = self._cmd_rx_ns is not None and now_ns - self._cmd_rx_ns < self.timeout_ns
        if not fresh and not self._timed_out:
            self._timed_out = True
            self.counters.command_timeouts += 1
            log.warning("plant: command timeout at t=%.2f s: braking", self.t_s)
        mode, left, right = self._cmd
        if self._driver_faulted():
            self.driver_state = STATE_FAULT
            return 0.0, 0.0
        if self._timed_out or not fresh:
            self.driver_state = STATE_TIMEOUT if self._cmd_rx_ns is not None else STATE_BRAKED
            return 0.0, 0.0
        if mode == MODE_BRAKE:
            self.driver_state = STATE_BRAKED
            return 0.0, 0.0
        self.driver_state = STATE_OK
        if self._motion_started_s is None:
            self._start_scenario_clock()
        vmax = self.params.supply_voltage_V
        if mode == MODE_WHEEL_VELOCITY:
            # The driver's own speed loop: back-EMF feed-forward plus a proportional term.
            nk = self.params.gear_ratio * self.params.motor_constant_Nm_per_A
            left = nk * left + self._kv * (left - self.state.omega_left_radps)
            right = nk * right + self._kv * (right - self.state.omega_right_radps)
        return max(-vmax, min(vmax, left)), max(-vmax, min(vmax, right))

    def _driver_faulted(self) -> bool:
        """Driver FAULT (brakes, reported in PlantStatus): an active ``driver_fault``, or
        overcurrent (latched), which is what a blocked wheel under drive produces."""
        lim = self.params.current_limit_A
        st = self.state
        hot = lim is not None and max(abs(st.i_left_A), abs(st.i_right_A)) >= (
            OVERCURRENT_FRACTION * lim
        )
        self._overcurrent_ticks = self._overcurrent_ticks + 1 if hot else 0
        if self._overcurrent_ticks >= OVERCURRENT_TICKS and not self._overcurrent:
            self._overcurrent = True
            log.warning("plant: overcurrent at t=%.2f s: driver FAULT", self.t_s)
        return self._overcurrent or self.faults.driver_fault(self.t_s)

    def _start_scenario_clock(self) -> None:
        """Scenario onsets count from the start of motion, as the paper's 't = 20 s of
        trajectory tracking' does, not from power-up (the chair may sit disarmed a while)."""
        t = self.t_s
        self._motion_started_s = t
        shifted = tuple(replace(f, onset_s=f.onset_s + t) for f in self._scenario_faults)
        injected = tuple(f for f in self.faults.faults if f not in self._scenario_faults)
        self.faults = replace(self.faults, faults=shifted + injected)

    # ----------------------------------------------------------------- frames out
    def _publish(self, now_ns: int) -> None:
        self._flush_pending(now_ns)
        st = self.state
        counts, self.sensor = self.faults.read_encoders(st, self.sensor, self.rng)
        grid_counter = (self._k or 0) % 16
        if counts is not None:
            self._emit(
                now_ns,
                "WheelEncoders",
                {"LeftCount": counts[0] % COUNT_MODULUS, "RightCount": counts[1] % COUNT_MODULUS},
                counter=grid_counter,
            )
        effects = self.faults.effects(st.t_s, st)
        rate, self.sensor = self.faults.read_gyro(st, effects, self.sensor, self.rng)
        rate = max(-YAW_RATE_LIMIT, min(YAW_RATE_LIMIT, rate))
        self._emit(now_ns, "ImuYawRate", {"YawRate": rate}, counter=grid_counter)
        self._emit(
            now_ns,
            "SimTruth",
            {
                "TruthX": _clip(st.x_m, 32.0),
                "TruthY": _clip(st.y_m, 32.0),
                "TruthHeading": _wrap(st.phi_rad),
            },
        )

    def _send_status(self, now_ns: int) -> None:
        self._emit(
            now_ns,
            "PlantStatus",
            {
                "DriverState": self.driver_state,
                "ActiveFaults": self.faults.active_flags(self.t_s) & 0xFFFF,
                "CommandErrors": min(self.codec.e2e_error_count(), 65535),
            },
        )

    def _emit(
        self, now_ns: int, name: str, values: dict[str, float | int], counter: int | None = None
    ) -> None:
        try:
            msg = self.codec.encode(name, values, counter=counter)
        except ValueError as e:
            log.error("plant: not sending %s: %s", name, e)
            return
        self._emit_msg(now_ns, name, msg)

    def _emit_msg(self, now_ns: int, name: str, msg: can.Message) -> None:
        """Send an encoded frame through the scenario's bus faults for message ``name``."""
        action = self.faults.frame_action(self.t_s, name)
        if action.drop:
            self.counters.frames_dropped += 1
            return
        if action.flip_bits:
            data = bytearray(msg.data)
            for bit in action.flip_bits:
                if bit // 8 < len(data):
                    data[bit // 8] ^= 1 << (bit % 8)
            msg.data = data
            self.counters.frames_corrupted += 1
        for _ in range(action.copies):
            if action.delay_s > 0:
                self._pending.append((now_ns + int(action.delay_s * 1e9), msg))
                self.counters.frames_delayed += 1
            else:
                self._send(msg)

    def _flush_pending(self, now_ns: int) -> None:
        if not self._pending:
            return
        due = [m for t, m in self._pending if t <= now_ns]
        self._pending = [(t, m) for t, m in self._pending if t > now_ns]
        for m in due:
            self._send(m)

    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except (can.CanError, OSError, ValueError) as e:
            self.counters.send_errors += 1
            if self.counters.send_errors == 1:
                log.error("plant: send failed: %s", e)
            return
        self.counters.frames_sent += 1


def _wrap(a: float) -> float:
    w = math.remainder(a, 2.0 * math.pi)
    # The DBC range is [-3.1416, 3.1416]; remainder() may return exactly +-pi.
    return max(-3.1415, min(3.1415, w)) if abs(w) > 3.1415 else w


def _clip(x: float, lim: float) -> float:
    return max(-lim, min(lim, x))
