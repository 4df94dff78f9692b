"""``afc-controller --check --jog``: the encoder direction and scale, by a short, bounded jog.

With the wheels lifted, each wheel in turn (left first) is driven forward at ``JOG_SPEED_RADPS``
for ``JOG_TIME_S`` while the other is held at zero, then stopped by the node's own controlled
stop (``stop_ramp``: the targets ramp to zero at ``safety.safe_stop_decel_mps2``, then BRAKE)
and the drives disabled again. The drives are armed (``NodeState.RUNNING`` at the drive
interface) only for the enable, run and ramp phases of one wheel; between wheels and at the end
they get the BRAKE/disable frames of a stopped node.

What is measured, per wheel, from the wheel feedback in the controller's wheel coordinates
(after ``drive.direction``, ``gear_ratio`` and ``geometry.encoder_counts_per_rev``), over the
settled part of the run (from ``MEASURE_FROM_S`` to ``JOG_TIME_S``):

- direction: the counts run forward (OK), backward ("reversed": a sign error in the wiring or
  in ``drive.direction``), or hardly at all ("no motion");
- scale: counts per wheel revolution as measured = configured x (measured speed / commanded
  speed). Within +-``SCALE_TOLERANCE`` is OK: the errors this is for are factors (x2, x4
  quadrature decoding, a wrong gear ratio on the encoder side), not percents;
- the other wheel's encoder must stay (nearly) still: if it moves, wheels or node ids are
  swapped.

The reference for the speed: with ``--drive odrive`` or ``cia402`` the drive's own speed loop
(so a scale error between the drive's command and feedback units shows; a gear ratio that is
wrong on both sides cancels and only the eye sees it); with ``--drive afc`` (voltage
amplifiers) an open-loop voltage, the inner loop's back-EMF feed-forward
(``ff_v_per_radps`` x speed), so the encoder is checked against the motor constant, and a
reversed encoder cannot make a speed loop run away. Watch the wheels: the encoder cannot tell
which way the tyre really turned.

Bounds (each ends the jog at once, with the controlled stop when the feedback is still
trustworthy, else BRAKE): a measured wheel speed over ``OVERSPEED_RADPS``, travel over
``MAX_TRAVEL_RAD`` on either wheel, no feedback sample for ``safety.encoder_timeout_s``, a drive
fault or lost heartbeat, a drive not enabled within ``drive.enable_timeout_s``, a
``DriveCommand`` stop request, Ctrl-C. At 1.0 rad/s for 1.5 s plus the ramp a wheel turns about
1.6 rad (a quarter revolution, 0.5 m of tyre at 0.30 m radius).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from afc_embedded.config import ControllerConfig
from afc_embedded.control.types import WheelSpeeds
from afc_embedded.drives.base import COUNT_MODULUS, DriveAdapter, DriveCommandTick
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.bringup import Verdict
from afc_embedded.runtime.clock import Clock
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from afc_embedded.runtime.receive import drain
from afc_embedded.runtime.scheduler import FixedRateScheduler, PeriodicTask
from afc_embedded.runtime.stop_ramp import StopRamp, ramp_done, ramp_targets, start_ramp

JOG_SPEED_RADPS = 1.0  # wheel speed commanded (0.3 m/s of rim speed at 0.30 m radius)
JOG_TIME_S = 1.5  # at that speed, per wheel
MEASURE_FROM_S = 0.5  # the measurement window starts once the speed has settled
SCALE_TOLERANCE = 0.20  # measured counts/rev within +-20 % of the configured value
OVERSPEED_RADPS = 2.5  # a measured wheel speed above this ends the jog (runaway)
MAX_TRAVEL_RAD = 3.0  # either wheel turning more than this ends the jog
BRAKE_S = 0.3  # BRAKE/disable frames after each wheel's stop, before the next wheel
STILL_SHARE = 0.25  # the other wheel may turn at most this share of the jogged wheel
WHEELS = ("left", "right")


class Phase(enum.Enum):
    PREPARE = "prepare"  # before the first wheel: BRAKE frames, as from a stopped node
    ENABLE = "enable"  # armed, target 0, until the drives report enabled
    RUN = "run"  # armed, the jog speed on one wheel
    RAMP = "ramp"  # the controlled stop: targets ramp to zero
    BRAKE = "brake"  # stopped: BRAKE, drives disabled
    DONE = "done"


@dataclass
class WheelResult:
    wheel: str
    commanded_radps: float
    window_rad: float = 0.0  # the jogged wheel's turn in the measurement window
    window_s: float = 0.0
    jogged_rad: float = 0.0  # the jogged wheel's turn over the whole run
    other_rad: float = 0.0  # the other wheel's turn over the whole run
    abort: str = ""

    @property
    def measured_radps(self) -> float:
        return self.window_rad / self.window_s if self.window_s > 0 else 0.0


@dataclass
class _Run:
    wheel: int
    phase: Phase
    since_ns: int
    result: WheelResult
    travel: list[float] = field(default_factory=lambda: [0.0, 0.0])
    ramp: StopRamp | None = None


class JogCheck:
    """A small node that jogs each wheel in turn; hand ``scheduler`` to an Executor and run it
    until ``done``. Uses the node's drive adapter and codec (their state carries over)."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: WheelchairCodec,
        drive: DriveAdapter,
        cfg: ControllerConfig,
        clock: Clock,
        volts_per_radps: float,
        should_abort: Callable[[], bool] | None = None,
    ) -> None:
        self.bus, self.codec, self.drive, self.cfg, self.clock = bus, codec, drive, cfg, clock
        self._volts_per_radps = volts_per_radps
        self._should_abort = should_abort
        self._foreign = codec.foreign_ids(("DriveCommand", *drive.consumed))
        self._cpr = cfg.geometry.encoder_counts_per_rev
        self._speed = min(JOG_SPEED_RADPS, cfg.safety.max_wheel_target_radps)
        self._stale_ns = int(cfg.safety.encoder_timeout_s * 1e9)
        self._enable_ns = int(cfg.drive.enable_timeout_s * 1e9)
        self._last_counts: tuple[int, int] | None = None
        self._last_sample_ns: int | None = None
        self._t0_ns = 0
        self._wheel_radps = [0.0, 0.0]
        self._stop_request = False
        self._started = False
        self.frames_received = 0
        self.frames_foreign = 0
        self.frames_sent = 0
        self.results: list[WheelResult] = []
        self._run: _Run | None = None
        period_ns = round(cfg.rates.control_period_s * 1e9)
        self.scheduler = FixedRateScheduler("jog", [PeriodicTask("jog", period_ns, self._tick)])

    @property
    def done(self) -> bool:
        return self._run is not None and self._run.phase is Phase.DONE

    # ----------------------------------------------------------------- the tick
    def _tick(self, now_ns: int) -> None:
        if self._run is None:
            self._t0_ns = now_ns
            self._run = self._begin(0, now_ns)
            self._run.phase = Phase.PREPARE
        run = self._run
        if run.phase is Phase.DONE:
            return
        self._read(now_ns, run)
        reason, brake = self._abort_reason(now_ns, run)
        if reason and not run.result.abort and run.phase is not Phase.BRAKE:
            run.result.abort = reason
            if brake or run.phase is Phase.PREPARE:  # the ramp needs trustworthy feedback
                self._enter(run, Phase.BRAKE, now_ns)
            elif run.phase is not Phase.RAMP:
                self._stop(now_ns, run)
        self._advance(now_ns, run)
        self._send(now_ns, run)

    def _begin(self, wheel: int, now_ns: int) -> _Run:
        return _Run(wheel, Phase.ENABLE, now_ns, WheelResult(WHEELS[wheel], self._speed))

    def _read(self, now_ns: int, run: _Run) -> None:
        drv = self.drive
        got = drain(
            self.bus, self.codec, self._foreign, self, None, lambda m: drv.intercept(m, now_ns)
        )
        for d in got.accepted:
            assert d.name is not None
            if drv.on_decoded(d.name, d.signals, now_ns):
                continue
            if d.name == "DriveCommand" and int(d.signals.get("StopRequest", 0)):
                self._stop_request = True
        for s in drv.take_samples():
            self._on_sample(s.counts, s.steps, now_ns, run)

    def _on_sample(self, counts: tuple[int, int], steps: int, now_ns: int, run: _Run) -> None:
        prev, self._last_counts = self._last_counts, counts
        self._last_sample_ns = now_ns
        if prev is None:
            return
        dt = max(steps, 1) * self.drive.feedback_period_s
        rad = [
            _wrapped(c - p) * 2.0 * math.pi / self._cpr for c, p in zip(counts, prev, strict=True)
        ]
        self._wheel_radps = [r / dt for r in rad]
        if run.phase is Phase.DONE:
            return
        for i in (0, 1):
            run.travel[i] += rad[i]
        run.result.jogged_rad += rad[run.wheel]
        run.result.other_rad += rad[1 - run.wheel]
        elapsed = (now_ns - run.since_ns) / 1e9
        if run.phase is Phase.RUN and elapsed > MEASURE_FROM_S:
            run.result.window_rad += rad[run.wheel]
            run.result.window_s += dt

    def _abort_reason(self, now_ns: int, run: _Run) -> tuple[str, bool]:
        """Why the jog must end now ("" if it need not), and whether at once (BRAKE, no
        ramp: the feedback a ramp needs cannot be trusted)."""
        if self._should_abort is not None and self._should_abort():
            return "interrupted", False
        if self._stop_request:
            return "stop request on DriveCommand", False
        if run.phase in (Phase.BRAKE, Phase.PREPARE):
            return "", False
        fault = self.drive.fault(now_ns, NodeState.RUNNING)
        if fault is not StopReason.NONE:
            return f"drive {fault.name}", False
        last = self._last_sample_ns if self._last_sample_ns is not None else self._t0_ns
        feedback_due = run.phase is not Phase.ENABLE or self.drive.kind == "afc"
        if feedback_due and now_ns - last >= self._stale_ns:  # stale at the timeout, as Port.fresh
            return f"no wheel feedback for {self.cfg.safety.encoder_timeout_s:g} s", True
        fast = max(abs(w) for w in self._wheel_radps)
        if fast > OVERSPEED_RADPS:
            return f"wheel speed {fast:.2f} rad/s over {OVERSPEED_RADPS:g}", True
        far = max(abs(t) for t in run.travel)
        if far > MAX_TRAVEL_RAD:
            return f"wheel turned {far:.2f} rad, over {MAX_TRAVEL_RAD:g}", False
        return "", False

    def _enter(self, run: _Run, phase: Phase, now_ns: int) -> None:
        run.phase, run.since_ns = phase, now_ns

    def _stop(self, now_ns: int, run: _Run) -> None:
        fresh = self._last_sample_ns is not None and now_ns - self._last_sample_ns < self._stale_ns
        if not fresh:
            self._enter(run, Phase.BRAKE, now_ns)
            return
        s, g = self.cfg.safety, self.cfg.geometry
        # From the set-point, not the measured speed: a reversed encoder must not turn the
        # ramp into a command backwards.
        w = [self._speed if run.phase is Phase.RUN and i == run.wheel else 0.0 for i in (0, 1)]
        run.ramp = start_ramp(
            now_ns,
            WheelSpeeds(w[0], w[1]),
            s.safe_stop_decel_mps2,
            g.wheel_radius_m,
            s.stop_ramp_margin_s,
            s.max_wheel_target_radps,
        )
        self._enter(run, Phase.RAMP, now_ns)

    def _advance(self, now_ns: int, run: _Run) -> None:
        elapsed = (now_ns - run.since_ns) / 1e9
        if run.phase is Phase.PREPARE:
            if elapsed >= BRAKE_S:
                self._enter(run, Phase.ENABLE, now_ns)
        elif run.phase is Phase.ENABLE:
            if all(h.enabled for h in self.drive.health(now_ns)):
                self._enter(run, Phase.RUN, now_ns)
            elif now_ns - run.since_ns >= self._enable_ns:
                run.result.abort = "drives not enabled in time"
                self._enter(run, Phase.BRAKE, now_ns)
        elif run.phase is Phase.RUN and elapsed >= JOG_TIME_S:
            self._stop(now_ns, run)
        elif run.phase is Phase.RAMP:
            assert run.ramp is not None
            w = self._wheel_radps
            if ramp_done(run.ramp, now_ns, WheelSpeeds(w[0], w[1])):
                self._enter(run, Phase.BRAKE, now_ns)
        elif run.phase is Phase.BRAKE and elapsed >= BRAKE_S:
            enabled = any(h.enabled for h in self.drive.health(now_ns))
            if enabled and elapsed < BRAKE_S + 1.0:
                return  # keep sending the disable frames until the drives show it
            self.results.append(run.result)
            if run.result.abort or run.wheel == 1:
                self._enter(run, Phase.DONE, now_ns)
            else:
                self._run = self._begin(1, now_ns)

    # ----------------------------------------------------------------- frames out
    def _send(self, now_ns: int, run: _Run) -> None:
        msgs: list[can.Message] = []
        if not self._started:
            self._started = True
            msgs += self.drive.start()  # a listen-only check never sent these (NMT start)
        targets = [0.0, 0.0]
        if run.phase is Phase.RUN:
            targets[run.wheel] = self._speed
        elif run.phase is Phase.RAMP and run.ramp is not None:
            t = ramp_targets(run.ramp, now_ns)
            targets = [t.left_radps, t.right_radps]
        state, brake = {
            Phase.ENABLE: (NodeState.RUNNING, False),
            Phase.RUN: (NodeState.RUNNING, False),
            Phase.RAMP: (NodeState.SAFE_STOP, False),
        }.get(run.phase, (NodeState.DISARMED, True))
        if not self.drive.velocity_setpoints:
            targets = [self._volts_per_radps * t for t in targets]
        msgs += self.drive.commands(DriveCommandTick(state, brake, targets[0], targets[1], now_ns))
        for m in msgs:
            self.bus.send(m)
            self.frames_sent += 1

    def shutdown(self) -> None:
        """The drives' shutdown frames (zero set-points, disabled), as the node sends them."""
        for m in self.drive.shutdown():
            self.bus.send(m)
            self.frames_sent += 1

    # ----------------------------------------------------------------- the report
    def verdicts(self) -> list[Verdict]:
        out = [wheel_verdict(r, self._cpr) for r in self.results]
        done = {r.wheel for r in self.results}
        out += [
            Verdict(f"encoder {w} (jog)", False, "not jogged (an earlier wheel's jog ended it)")
            for w in WHEELS
            if w not in done
        ]
        return out


def wheel_verdict(r: WheelResult, cpr: int) -> Verdict:
    """The one-line verdict of one wheel's jog."""
    item = f"encoder {r.wheel} (jog)"
    if r.abort:
        return Verdict(item, False, f"jog ended: {r.abort}")
    cmd, meas = r.commanded_radps, r.measured_radps
    if r.window_s <= 0.0:
        return Verdict(item, False, "no feedback in the measurement window")
    measured_cpr = cpr * abs(meas) / cmd
    scale = f"{measured_cpr:.0f} counts/rev measured, {cpr} configured"
    head = f"commanded {cmd:+.2f} rad/s, measured {meas:+.2f} rad/s"
    if abs(meas) < 0.2 * cmd:
        return Verdict(item, False, f"no motion: {head}")
    if meas < 0:
        return Verdict(item, False, f"REVERSED: {head}; {scale}")
    if abs(r.other_rad) > STILL_SHARE * abs(r.jogged_rad):
        other = WHEELS[1 - WHEELS.index(r.wheel)]
        return Verdict(
            item,
            False,
            f"the {other} encoder moved too ({r.other_rad:+.2f} rad): wheels or node ids swapped?",
        )
    off = measured_cpr / cpr - 1.0
    if abs(off) > SCALE_TOLERANCE:
        return Verdict(item, False, f"SCALE off by {off:+.0%}: {scale}; forward, {head}")
    return Verdict(item, True, f"forward, {scale} ({off:+.0%}); {head}")


def _wrapped(delta: int) -> int:
    """A count difference modulo 2**24 as the shortest signed step."""
    d = delta % COUNT_MODULUS
    return d - COUNT_MODULUS if d >= COUNT_MODULUS // 2 else d


def jog_volts_per_radps(cfg: ControllerConfig) -> float:
    """The open-loop voltage per rad/s for ``--drive afc``: the inner loop's back-EMF
    feed-forward constant (``ff_v_per_radps``)."""
    from afc_embedded.control.registry import build_cascade

    inner = build_cascade(cfg, cfg.controller).inner
    return float(inner.params.ff_v_per_radps)
