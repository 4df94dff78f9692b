"""The AFC controller node: read encoders and gyro, run the tracking law, command the motors.

One control tick (100 Hz by default) does, in this order: drain the bus (decode, E2E check,
update ports), supervise (freshness, plausibility, lifecycle), compute (the cascade when
RUNNING, a ramped or immediate stop otherwise), and send one ``MotorCommand``. Status frames
go out on their own DBC cycle times. The node never trusts the law: a non-finite output
trips a safe stop and a zero command goes out instead.

The motor drives are reached through a drive adapter (``afc_embedded/drives``): it turns the
wheel command into the drive's frames (one ``MotorCommand`` on this project's DBC) and the
drive's feedback into wheel counts, and reports the drives' health.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import can

from afc_embedded.config import ControllerConfig
from afc_embedded.control.cascade import CascadeState, TrackingCascade
from afc_embedded.control.kinematics import tracking_errors
from afc_embedded.control.limits import clamp
from afc_embedded.control.registry import LAWS, build_cascade
from afc_embedded.control.types import Measured, Pose, ReferenceSample, WheelSpeeds
from afc_embedded.drives.afc import AfcDrive
from afc_embedded.drives.base import DriveAdapter, DriveCommandTick, WheelSample
from afc_embedded.estimation.odometry import (
    OdometryParams,
    OdometryState,
    update_odometry,
)
from afc_embedded.planning import Trajectory
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.bus_health import BusHealth
from afc_embedded.runtime.clock import Clock
from afc_embedded.runtime.diagnosis_task import DiagnosisTask
from afc_embedded.runtime.lifecycle import (
    Lifecycle,
    LifecycleInputs,
    NodeState,
    StopReason,
    step_lifecycle,
)
from afc_embedded.runtime.plausibility import (
    PlausibilityParams,
    PlausibilityState,
    Verdict,
    check_sample,
    inexact_alternative,
)
from afc_embedded.runtime.ports import Port
from afc_embedded.runtime.receive import drain
from afc_embedded.runtime.resume import ReferenceClock, resume_clock
from afc_embedded.runtime.scheduler import FixedRateScheduler, PeriodicTask
from afc_embedded.runtime.stop_ramp import StopRamp, ramp_done, ramp_targets, start_ramp
from afc_embedded.runtime.switching import SwitchMonitor, requested_law

log = logging.getLogger("afc.controller")

CONSUMED = ("WheelEncoders", "ImuYawRate", "DriveCommand", "PlantStatus")
MODE_BRAKE, MODE_VOLTAGE = 0, 1
DRIVER_FAULT, DRIVER_TIMEOUT = 2, 1
CONTROLLER_IDS = {name: spec.value for name, spec in LAWS.items()}
# Consecutive agreeing DriveCommand frames (20 ms each) before a run/release counts.
ARM_DEBOUNCE = 3
# Protected streams sent once per control period: NO_NEW_DATA is checked for them per tick.
SENSOR_STREAMS = ("WheelEncoders", "ImuYawRate")
# Stops whose cause leaves the encoders untrustworthy (or the law broken): BRAKE at once,
# no ramp. Every other stop with fresh encoders is a controlled, time-bounded ramp.
BRAKE_AT_ONCE = frozenset(
    {StopReason.NOT_FINITE, StopReason.PLAUSIBILITY, StopReason.ENCODER_IMPLAUSIBLE}
)
# Members read every tick, as module names: on Python 3.11 ``NodeState.RUNNING`` goes
# through EnumType.__getattr__ on every read (about 70 ns; a module global about 7 ns).
_RUNNING, _NO_TRIP, _VERDICT_OK = NodeState.RUNNING, StopReason.NONE, Verdict.OK


@dataclass
class ControllerCounters:
    ticks: int = 0
    frames_received: int = 0
    frames_foreign: int = 0  # other nodes' messages, skipped before decode
    frames_sent: int = 0
    send_errors: int = 0
    not_finite: int = 0
    plausibility: int = 0
    rx_backlog: int = 0
    nonzero_commands: int = 0
    law_fallbacks: int = 0  # outer steps in which the law used its fallback (MPC)
    law_switches: int = 0  # live switches of the control law


class ControllerNode:
    """The controller as a bus node. Construct, then hand ``scheduler`` to an Executor."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: WheelchairCodec,
        config: ControllerConfig,
        clock: Clock,
        trajectory_for: Callable[[int], Trajectory],
        initial_pose: Pose | None = None,
        drive: DriveAdapter | None = None,
    ) -> None:
        self.bus = bus
        # The motor drives' interface (afc_embedded/drives): this project's DBC by default.
        self.drive_if: DriveAdapter = drive if drive is not None else AfcDrive(codec)
        self._drive_started = False
        # Error frames, bus-off / error-passive, ENOBUFS (runtime/bus_health.py).
        self.bus_health = BusHealth()
        self.codec = codec
        self._foreign = codec.foreign_ids(CONSUMED)
        self.cfg = config
        self.clock = clock
        self._trajectory_for = trajectory_for
        self.trajectory = trajectory_for(0)
        g, s, r = config.geometry, config.safety, config.rates
        self._odo_params = OdometryParams(
            g.wheel_radius_m, g.half_track_m, g.encoder_counts_per_rev
        )
        start = initial_pose or self.trajectory.start_pose
        self.odometry = OdometryState(start)
        self._initial_pose = start
        self.encoders = Port(int(s.encoder_timeout_s * 1e9))
        self.gyro = Port(int(s.gyro_timeout_s * 1e9))
        self.drive = Port(int(s.drive_timeout_s * 1e9))
        self.plant_status = Port(int(0.5e9))
        self.lifecycle = Lifecycle()
        self.counters = ControllerCounters()
        # Every registered law is built once (a live switch allocates nothing).
        self.laws: dict[str, TrackingCascade] = {name: build_cascade(config, name) for name in LAWS}
        self.active_law = config.controller
        self._requested_law: str | None = None
        self.switch_monitor = SwitchMonitor(window=self.laws[self.active_law].n_outer * 2)
        self.cascade: TrackingCascade = self.laws[self.active_law]
        self.cascade_state: CascadeState = self.cascade.initial_state()
        self.diagnosis = DiagnosisTask(config)
        # What the last drain brought, per stream: the bank pairs samples one control
        # period apart (the gyro's frames per control period from the DBC's cycle time).
        self._rx_enc_span_s = 0.0
        self._rx_gyro_frames = 0
        gyro_cycle_s = codec.cycle_time_s("ImuYawRate")
        self._gyro_per_tick = max(1, round(config.rates.control_period_s / gyro_cycle_s))
        self._dt_s = r.control_period_s
        self._enc_cycle_s = self.drive_if.feedback_period_s
        self._arm_ns = 0
        self._trip = StopReason.NONE
        self._stop_targets = WheelSpeeds(0.0, 0.0)
        self._consecutive_overruns = 0
        self._seen_overruns = 0
        # Set once a stop has reached BRAKE: from then on only BRAKE until the next arm.
        self._stop_braked = False
        # The controlled stop in progress (None: none, or it has braked); it outlives the
        # state that started it (a release goes DISARMED while the ramp still runs).
        self._ramp: StopRamp | None = None
        self._ref_clock = ReferenceClock(0.0, 0.0)
        self._plaus_params = PlausibilityParams(
            g.wheel_radius_m,
            g.half_track_m,
            s.max_wheel_speed_radps,
            s.max_wheel_accel_radps2,
            s.yaw_rate_tolerance_radps,
            s.yaw_rate_persist_s,
            s.effort_volts,
            s.stall_speed_radps,
            s.effort_persist_s,
            s.effort_speed_radps,  # a velocity drive is sent wheel-speed targets, not volts
            self.drive_if.velocity_setpoints,
        )
        self._plaus = PlausibilityState()
        self.last_reference: ReferenceSample | None = None
        self.last_errors = (0.0, 0.0, 0.0)
        self.last_volts = (0.0, 0.0)
        self._bus_error_logged = False
        self._plant_fault_logged = False  # "not arming: driver FAULT", once per episode
        # LastCycleTime saturates at its DBC maximum: a longer tick is still reported.
        self._cycle_time_max_ms = codec.signal_range("ControllerStatus", "LastCycleTime")[1]
        self._drive_key: tuple[int, int] = (0, 0)
        self._drive_streak = 0
        self._drive_confirmed: tuple[int, int] | None = None
        # Optional observer of every frame received and sent (the --log file).
        self.frame_tap: Callable[[can.Message], None] | None = None
        period_ns = round(r.control_period_s * 1e9)
        self.scheduler = FixedRateScheduler(
            "controller",
            [
                PeriodicTask("control", period_ns, self._control_tick),
                PeriodicTask(
                    "status",
                    int(codec.cycle_time_s("ControllerStatus") * 1e9),
                    self._send_status,
                    offset_ns=period_ns // 2,
                ),
                PeriodicTask(
                    "tracking",
                    int(codec.cycle_time_s("TrackingState") * 1e9),
                    self._send_tracking,
                    offset_ns=period_ns // 2,
                ),
                PeriodicTask(
                    "diagnosis",
                    int(codec.cycle_time_s("FaultDiagnosis") * 1e9),
                    lambda now_ns: self._send("FaultDiagnosis", self.diagnosis.signals(self.codec)),
                    offset_ns=period_ns // 2,
                ),
            ],
        )
        # Looked up once: the control tick reads its own stats every period.
        self._control_task = self.scheduler.task("control")
        # Only a drive with its own protocol (CiA 402, ODrive) is shown every frame first.
        self._own_protocol = type(self.drive_if).intercept is not DriveAdapter.intercept

    # ----------------------------------------------------------------- the control tick
    def _control_tick(self, now_ns: int) -> None:
        self.counters.ticks += 1
        # A trip raised after last tick's lifecycle step (a frame we could not encode) is
        # still pending here: it is consumed, then cleared, by this tick's step.
        self._drain(now_ns)
        self.diagnosis.tick(
            now_ns,
            self.encoders,
            self.gyro,
            self._rx_enc_span_s,
            self._rx_gyro_frames == self._gyro_per_tick,
        )
        self._check_overrun()
        self._check_drive(now_ns)
        prev = self.lifecycle
        self.lifecycle = step_lifecycle(self.lifecycle, self._lifecycle_inputs(now_ns))
        self._trip = _NO_TRIP
        if self.lifecycle.state is not prev.state:
            self._on_transition(prev, now_ns)
        mode, volts = self._command(now_ns)
        self._send_motor(mode, volts, now_ns)

    def _drain(self, now_ns: int) -> None:
        fresh: set[str] = set()
        self._rx_enc_span_s, self._rx_gyro_frames = 0.0, 0  # this tick's, for the bank
        try:
            self._drain_frames(now_ns, fresh)
        finally:
            # AUTOSAR NO_NEW_DATA: a tick without an accepted sensor frame widens the E2E
            # counter window by one, so lost frames show up as OK_SOME_LOST (and are
            # counted) instead of WRONG_SEQUENCE; staleness stays the watchdog's job.
            for name in SENSOR_STREAMS:
                if name not in fresh:
                    self.codec.check_no_data(name)

    def _drain_frames(self, now_ns: int, fresh: set[str]) -> None:
        drv = self.drive_if
        got = drain(
            self.bus,
            self.codec,
            self._foreign,
            self.counters,
            self.frame_tap,
            (lambda m: drv.intercept(m, now_ns)) if self._own_protocol else None,
            self.bus_health.on_error_frame,
        )
        for d in got.accepted:
            assert d.name is not None  # drain returns accepted frames only
            fresh.add(d.name)
            if drv.on_decoded(d.name, d.signals, now_ns):
                pass  # the drive's feedback (WheelEncoders on this project's DBC)
            elif d.name == "ImuYawRate":
                self.gyro.put(d.signals, now_ns)
                self._rx_gyro_frames += 1
            elif d.name == "DriveCommand":
                self._on_drive(d.signals, now_ns)
            elif d.name == "PlantStatus":
                self.plant_status.put(d.signals, now_ns)
        for sample in drv.take_samples():
            self._on_encoders(sample, now_ns)
        bus_trip = self.bus_health.take_trip()
        if bus_trip is not None:
            self._bus_error(f"CAN controller {bus_trip}")
        if got.error is not None:
            self._bus_error(f"receive failed: {got.error}")
        elif got.full:
            self.counters.rx_backlog += 1

    def _on_encoders(self, sample: WheelSample, now_ns: int) -> None:
        if not self.encoders.fresh(now_ns) and self.odometry.counts is not None:
            # After a stale period (a restarted plant counts from 0 again) the first sample
            # is a new reference, not a displacement: keep the pose, drop the old counts.
            self.odometry = OdometryState(self.odometry.pose)
            self._plaus = PlausibilityState()
        counts, steps = sample.counts, sample.steps
        first = self.odometry.counts is None
        dt_s = (1 if steps < 1 else steps) * self._enc_cycle_s  # max(steps, 1)
        self._rx_enc_span_s += dt_s  # this tick's span, for the diagnosis bank
        self.odometry = update_odometry(
            self._odo_params,
            self.odometry,
            counts,
            dt_s,
            self.diagnosis.geometry(),  # fault compensation (None: nominal geometry)
            self.diagnosis.yaw_rate(self.gyro),
            self.diagnosis.gyro_weight,
        )
        if not first:
            # An interval inferred from receive times may be one period off (WheelSample):
            # one period less after a gap (a late tick), one more for a single period (a
            # sender that caught up two periods in one frame).
            alt = () if sample.exact else (inexact_alternative(steps) * self._enc_cycle_s,)
            self._check_plausibility(now_ns, dt_s, alt)
        self.encoders.put({"LeftCount": counts[0], "RightCount": counts[1]}, now_ns)

    def _check_plausibility(
        self, now_ns: int, dt_s: float, alt_dt_s: tuple[float, ...] = ()
    ) -> None:
        o = self.odometry
        gyro = float(self.gyro.values["YawRate"]) if self.gyro.fresh(now_ns) else None
        self._plaus, verdict = check_sample(
            self._plaus_params,
            self._plaus,
            (o.wheel_left_radps, o.wheel_right_radps),
            dt_s,
            gyro,
            self.last_volts,
            alt_dt_s,
        )
        if verdict is _VERDICT_OK:
            return
        self.diagnosis.sensor_anomaly()  # the bank names no tyre on a lying encoder
        self.counters.plausibility += 1
        if self.lifecycle.state is NodeState.RUNNING and self._trip is StopReason.NONE:
            log.error("encoder implausible: %s", verdict.value)
        if self._ramp is not None:
            log.error("encoder implausible during the stop ramp (%s): braking", verdict.value)
            self._ramp = None  # a ramp needs trustworthy wheel speeds
        over = verdict is Verdict.OVERSPEED
        self._raise_trip(StopReason.PLAUSIBILITY if over else StopReason.ENCODER_IMPLAUSIBLE)

    def _on_drive(self, sig: dict[str, float], now_ns: int) -> None:
        # Debounce the arming input: a run/release value counts only after ARM_DEBOUNCE
        # consecutive accepted frames agree, so one random frame that happens to pass the
        # CRC and the counter check (about 1e-4 of random frames) cannot arm the chair.
        # Releasing while RUNNING still stops at once (see _lifecycle_inputs).
        key = (int(sig.get("RunRequest", 0)), int(sig.get("StopRequest", 0)))
        if not self.drive.fresh(now_ns):
            self._drive_confirmed = None  # a stream that comes back starts unconfirmed
            self._drive_streak = 0
        self._drive_streak = self._drive_streak + 1 if key == self._drive_key else 1
        self._drive_key = key
        if self._drive_streak >= ARM_DEBOUNCE:
            self._drive_confirmed = key
        self.drive.put(sig, now_ns)
        self._requested_law = requested_law(int(sig.get("ControllerSelect", 0)), self.active_law)

    def _check_overrun(self) -> None:
        # Activations lost since the last tick, as the scheduler counted them on the node's
        # clock (an over-long tick in real time, a stall in lock-step). CPU time measured by
        # perf_counter is not used: in lock-step it is not the chair's time.
        st = self._control_task.stats
        missed = st.overruns - self._seen_overruns
        self._seen_overruns = st.overruns
        if missed > 0:
            self._consecutive_overruns += missed
        else:
            self._consecutive_overruns = 0
        if self._consecutive_overruns >= self.cfg.safety.overrun_budget:
            self._raise_trip(StopReason.OVERRUN)

    def _check_drive(self, now_ns: int) -> None:
        # The drive's own health (heartbeat, fault, enable state): a trip for this tick.
        reason = self.drive_if.fault(now_ns, self.lifecycle.state)
        if reason is not _NO_TRIP:
            self._raise_trip(reason)

    def _raise_trip(self, reason: StopReason) -> None:
        # One reason per tick: the first trip found wins (docs/safety.md, "Which reason").
        # A lying encoder is found first (in the receive), so its stop brakes at once.
        if self._trip is StopReason.NONE:
            self._trip = reason

    def _lifecycle_inputs(self, now_ns: int) -> LifecycleInputs:
        enc_ok = self.encoders.fresh(now_ns)
        # A chair without a gyro ([drive] gyro = false, docs/drives.md) does not wait for one.
        gyro_ok = self.gyro.fresh(now_ns) or not self.cfg.drive.gyro
        drive_ok = self.drive.fresh(now_ns)
        trip = self._trip
        running = self.lifecycle.state is _RUNNING
        if running:
            if trip is not _NO_TRIP:
                pass  # the first trip found in a tick is the one reported
            elif not enc_ok:
                trip = StopReason.ENCODER_STALE
            elif not gyro_ok:
                trip = StopReason.GYRO_STALE
            elif self._plant_refuses(now_ns):
                trip = StopReason.PLANT_FAULT
        elif self._plant_faulted(now_ns):
            # A driver in FAULT: no arming, and no leaving SAFE_STOP/FAULT, until it clears.
            if trip is StopReason.NONE:
                trip = StopReason.PLANT_FAULT
            if not self._plant_fault_logged:
                log.warning("the motor driver reports FAULT: not arming until it clears")
                self._plant_fault_logged = True
        else:
            self._plant_fault_logged = False
        done = False
        if running:
            t_ref = self._ref_clock.tau((now_ns - self._arm_ns) / 1e9)
            done = t_ref > self.trajectory.duration_s + self.cfg.safety.end_hold_s
        dv = self.drive.values if drive_ok else {}
        run = bool(dv.get("RunRequest", 0))
        if not running:
            # Arming and releasing use the debounced value; an unconfirmed stream counts as
            # absent. While RUNNING the raw value is used: a release stops at once.
            confirmed = self._drive_confirmed
            drive_ok = drive_ok and confirmed is not None
            run = drive_ok and confirmed is not None and bool(confirmed[0])
        # Positional, in the fields' order: keyword arguments make the call build a dict.
        return LifecycleInputs(
            enc_ok and gyro_ok,  # sensors_fresh
            drive_ok,  # drive_fresh
            run,  # run_request
            bool(dv.get("StopRequest", 0)),  # stop_request
            trip,
            done,  # trajectory_done
            self._ramp is None,  # standstill
        )

    def _driver_state(self, now_ns: int) -> int | None:
        """The plant's DriverState, or None without a fresh PlantStatus."""
        if not self.plant_status.fresh(now_ns):
            return None
        return int(self.plant_status.values.get("DriverState", 0))

    def _plant_refuses(self, now_ns: int) -> bool:
        state = self._driver_state(now_ns)
        if state is None:
            return False
        # A timeout stop reported after we armed means our commands are not arriving.
        if state == DRIVER_TIMEOUT and (now_ns - self._arm_ns) > 0.3e9:
            return self.plant_status.rx_ns is not None and self.plant_status.rx_ns > self._arm_ns
        return state == DRIVER_FAULT

    def _plant_faulted(self, now_ns: int) -> bool:
        return self._driver_state(now_ns) == DRIVER_FAULT

    def _on_transition(self, prev: Lifecycle, now_ns: int) -> None:
        new = self.lifecycle
        if new.state is NodeState.RUNNING:
            selected = int(self.drive.values.get("TrajectorySelect", 0))
            self.trajectory = self._trajectory_for(selected)
            self._arm_ns = now_ns
            self._bus_error_logged = False
            self.cascade_state = self.cascade.initial_state()
            self._ramp = None
            self._ref_clock = resume_clock(
                self.trajectory, self.odometry.pose, self.cfg.safety.resume_accel_mps2
            )
            log.info(
                "armed: tracking %s (%.1f s)",
                getattr(self.trajectory, "name", "?"),
                self.trajectory.duration_s,
            )
        elif new.state in (NodeState.SAFE_STOP, NodeState.FAULT):
            o = self.odometry
            self._stop_targets = WheelSpeeds(o.wheel_left_radps, o.wheel_right_radps)
            # A law that failed does not drive the ramp: brake at once.
            self._stop_braked = new.reason is StopReason.NOT_FINITE
            self._begin_stop(new.reason, now_ns)
            log.warning("%s: %s", new.state.name, new.reason.name)
        elif new.state is NodeState.DISARMED and prev.state is NodeState.RUNNING:
            self._begin_stop(new.reason, now_ns)
            log.info("disarmed: %s", new.reason.name)

    def _begin_stop(self, reason: StopReason, now_ns: int) -> None:
        """Leaving RUNNING: a controlled ramp if the encoders can be trusted, else BRAKE."""
        if reason in BRAKE_AT_ONCE or not self.encoders.fresh(now_ns):
            self._ramp = None
            return
        self._stop_braked = False
        o, s = self.odometry, self.cfg.safety
        self._ramp = start_ramp(
            now_ns,
            WheelSpeeds(o.wheel_left_radps, o.wheel_right_radps),
            s.safe_stop_decel_mps2,
            self.cfg.geometry.wheel_radius_m,
            s.stop_ramp_margin_s,
            s.max_wheel_target_radps,
        )
        self._stop_targets = ramp_targets(self._ramp, now_ns)

    # ----------------------------------------------------------------- commands
    def _command(self, now_ns: int) -> tuple[int, tuple[float, float]]:
        state = self.lifecycle.state
        if state is _RUNNING:
            return self._track(now_ns)
        if self._ramp is not None and self.encoders.fresh(now_ns) and not self._stop_braked:
            mode, volts = self._ramp_stop(now_ns)
            self._stop_braked = mode == MODE_BRAKE
            if mode == MODE_VOLTAGE:
                return mode, volts
        # Once braked (ramp done, or no encoder data to ramp on) a stop stays braked: data
        # that comes back later must not restart the ramp from the old speed.
        self._ramp = None
        self._stop_braked = state is not NodeState.INIT
        return MODE_BRAKE, (0.0, 0.0)

    def _switch_law(self, name: str, t_s: float) -> None:
        """Live switch, bumpless: the new law takes over the running cascade's state."""
        new = self.laws[name]
        if self.lifecycle.state is NodeState.RUNNING:
            self.cascade_state = new.engage_from(self.cascade_state)
            self.switch_monitor.switched(t_s, self.active_law, name)
        else:
            self.cascade_state = new.initial_state()
        log.info("control law: %s -> %s", self.active_law, name)
        self.cascade, self.active_law = new, name
        self.counters.law_switches += 1

    def _track(self, now_ns: int) -> tuple[int, tuple[float, float]]:
        elapsed_s = (now_ns - self._arm_ns) / 1e9
        if self._requested_law is not None:
            name, self._requested_law = self._requested_law, None
            if name != self.active_law:
                self._switch_law(name, elapsed_s)
        ref = self._ref_clock.sample(self.trajectory, elapsed_s)
        self.last_reference = ref
        o = self.odometry
        meas = Measured(o.pose, o.v_mps, o.omega_radps)
        wheels = WheelSpeeds(o.wheel_left_radps, o.wheel_right_radps)
        try:
            self.cascade_state, volts, status = self.cascade.step(
                self.cascade_state, ref, meas, wheels, self.diagnosis.geometry()
            )
        except Exception:  # a law must never take the chair down with it
            log.exception("control law raised; safe stop")
            volts, ok = (0.0, 0.0), False
        else:
            ok = status.finite and math.isfinite(volts[0]) and math.isfinite(volts[1])
            self.counters.law_fallbacks += status.fallback
            self.switch_monitor.observe(self.cascade_state.targets, volts)
        self.last_errors = tracking_errors(ref.pose, o.pose)
        if not ok:
            self.counters.not_finite += 1
            self._force_stop(StopReason.NOT_FINITE)
            return MODE_BRAKE, (0.0, 0.0)
        return MODE_VOLTAGE, volts

    def _ramp_stop(self, now_ns: int) -> tuple[int, tuple[float, float]]:
        """Controlled stop: wheel targets ramp to zero under the inner loop, then brake
        (at standstill, or at the ramp's time bound whatever the encoders say)."""
        assert self._ramp is not None
        t = ramp_targets(self._ramp, now_ns)
        self._stop_targets = t
        o = self.odometry
        wheels = WheelSpeeds(o.wheel_left_radps, o.wheel_right_radps)
        if ramp_done(self._ramp, now_ns, wheels):
            return MODE_BRAKE, (0.0, 0.0)
        try:
            self.cascade_state, volts = self.cascade.hold(self.cascade_state, t, wheels)
        except Exception:  # the inner loop is part of the law: never trusted either
            log.exception("control law raised during the stop ramp; braking")
            self.counters.not_finite += 1
            return MODE_BRAKE, (0.0, 0.0)
        if not (math.isfinite(volts[0]) and math.isfinite(volts[1])):
            self.counters.not_finite += 1
            return MODE_BRAKE, (0.0, 0.0)
        return MODE_VOLTAGE, volts

    def _send_motor(self, mode: int, volts: tuple[float, float], now_ns: int = 0) -> None:
        lim = 24.0
        if self.drive_if.velocity_setpoints and mode != MODE_BRAKE:
            # The drive closes its own speed loop: it gets the wheel-speed targets.
            t = self.cascade_state.targets
            volts, lim = (t.left_radps, t.right_radps), self.cfg.safety.max_wheel_speed_radps
        # Last line of defence: clamping a NaN with min/max would yield a full-scale
        # set-point, so anything non-finite becomes a brake command here.
        if mode == MODE_BRAKE or not (math.isfinite(volts[0]) and math.isfinite(volts[1])):
            mode, volts = MODE_BRAKE, (0.0, 0.0)
        left = clamp(volts[0], lim)
        right = clamp(volts[1], lim)
        self.last_volts = (left, right)
        if left != 0.0 or right != 0.0:
            self.counters.nonzero_commands += 1
        self._send_drive(
            DriveCommandTick(self.lifecycle.state, mode == MODE_BRAKE, left, right, now_ns)
        )
        ref = self.last_reference
        if self.lifecycle.state is _RUNNING and ref is not None:
            t_s = ref.t_s
            self._send(
                "ReferenceState",
                {
                    "RefTime": 655.0 if t_s > 655.0 else t_s,  # min(), NaN kept (refused)
                    "RefX": _clip(ref.x_m, 32.0),
                    "RefY": _clip(ref.y_m, 32.0),
                    "RefHeading": _clip(ref.phi_rad, math.pi),
                },
            )

    def _send_drive(self, tick: DriveCommandTick | None) -> None:
        """The drive's frames for this tick (None: the shutdown frames)."""
        drv = self.drive_if
        try:
            msgs = drv.start() if not self._drive_started else []
            self._drive_started = True
            msgs += drv.commands(tick) if tick is not None else drv.shutdown()
        except ValueError as e:  # strict encode: a value we cannot represent is not sent
            log.error("not sending the %s drive command: %s", drv.kind, e)
            self._raise_trip(StopReason.NOT_FINITE)
            return
        for msg in msgs:
            self._send_msg(drv.kind, msg)

    def _send(self, name: str, values: dict[str, float | int]) -> None:
        try:
            msg = self.codec.encode(name, values)
        except ValueError as e:  # strict encode: a value we cannot represent is not sent
            log.error("not sending %s: %s", name, e)
            self._raise_trip(StopReason.NOT_FINITE)
            return
        self._send_msg(name, msg)

    def _send_msg(self, name: str, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except (can.CanError, OSError, ValueError) as e:
            self.counters.send_errors += 1
            # A full TX queue (ENOBUFS) stops only when it persists; other failures at once.
            command = name == self.drive_if.kind
            if self.bus_health.send_failed(e, self.counters.ticks, command):
                self._bus_error(f"send {name} failed: {e}")
            return
        self.counters.frames_sent += 1
        if self.frame_tap is not None:
            msg.timestamp = time.time()
            self.frame_tap(msg)

    def _bus_error(self, text: str) -> None:
        if not self._bus_error_logged:
            log.error("CAN bus error: %s; safe stop", text)
            self._bus_error_logged = True
        self._force_stop(StopReason.BUS_ERROR)

    def _force_stop(self, reason: StopReason) -> None:
        """Trip now, mid-tick, with the same bookkeeping as a trip found by supervision."""
        if self.lifecycle.state is not NodeState.RUNNING:
            return
        prev = self.lifecycle
        self.lifecycle = step_lifecycle(
            self.lifecycle, LifecycleInputs(True, True, True, False, trip=reason)
        )
        if self.lifecycle.state is not prev.state:
            self._on_transition(prev, self.clock.now_ns())

    # ----------------------------------------------------------------- status frames
    def _send_status(self, now_ns: int) -> None:
        st = self._control_task.stats
        self._send(
            "ControllerStatus",
            {
                "NodeState": int(self.lifecycle.state),
                "ActiveController": CONTROLLER_IDS[self.active_law],
                "StopReason": int(self.lifecycle.reason),
                "E2EErrors": min(self.codec.e2e_error_count(), 65535),
                "Overruns": min(self.scheduler.overruns(), 255),
                "LawFallbacks": min(self.counters.law_fallbacks, 15),
                "LastCycleTime": min(st.exec_last_ns / 1e6, self._cycle_time_max_ms),
            },
        )

    def _send_tracking(self, now_ns: int) -> None:
        p = self.odometry.pose
        x_e, y_e, phi_e = self.last_errors
        self._send(
            "TrackingState",
            {
                "Page": 0,
                "PoseX": _clip(p.x_m, 32.0),
                "PoseY": _clip(p.y_m, 32.0),
                "Heading": _clip(p.phi_rad, math.pi),
            },
        )
        self._send(
            "TrackingState",
            {
                "Page": 1,
                "XError": _clip(x_e, 32.0),
                "YError": _clip(y_e, 32.0),
                "HeadingError": _clip(phi_e, math.pi),
            },
        )

    # ----------------------------------------------------------------- shutdown
    def shutdown(self, frames: int = 3) -> None:
        """Send brake commands before the process goes away (Ctrl-C, end of run). A node
        that was driving records the stop (SAFE_STOP, STOP_REQUEST), so what it reports
        afterwards matches the BRAKE frames it sent."""
        self._force_stop(StopReason.STOP_REQUEST)
        self._ramp = None
        for _ in range(frames):
            self._send_drive(None)


def _clip(x: float, lim: float) -> float:
    if not math.isfinite(x):
        return 0.0
    return clamp(x, lim)
