"""Encoder plausibility: does each new encoder sample agree with physics and the gyro? (pure)

The odometry believes the encoders. An encoder that sticks, freezes, reverses its sign or
jumps would make the tracking law drive the chair away, so every accepted sample is checked
against three independent witnesses before the node acts on it:

1. **Speed limit** (``max_wheel_speed_radps``): no wheel of this chair turns that fast.
2. **Acceleration bound** (``max_wheel_accel_radps2``): the change of wheel speed between
   two samples cannot exceed what the motor at its current limit can produce. A frozen
   encoder at speed (speed drops to 0 in one period), a sign flip (speed reverses in one
   period) and a count jump all break it at the first sample. Feedback without a sequence
   number (CiA 402, ODrive) has its interval inferred from receive times, which a late
   sender or receiver can make one period off: halving or doubling the speed of that one
   sample, a spurious acceleration of about 50 times the wheel speed that stopped the chair
   at 1.2 rad/s. For such a sample the bound is also checked at the one other interval it
   may span (``inexact_alternative``: one period less after a gap, two periods for one)
   and passes if either fits. The counts themselves are exact, so a reversal and a jump
   still break it at once; a frozen encoder breaks it from 1.2 rad/s instead of 0.6 (0
   over two periods), below that the gyro and effort checks catch it.
3. **Gyro cross-check** (``yaw_rate_tolerance_radps`` for ``yaw_rate_persist_s``): the yaw
   rate the encoders imply, (omega_r - omega_l) r / 2b, must agree with the gyro. This
   catches a stuck or reversed encoder at speeds too low for the acceleration bound.
   The tolerance is wider than what a flat tyre, a bump or wheel slip explains (those
   change the rolling radius by up to 13 %, about 0.1 rad/s of yaw at the circuit's speed),
   so faults of the chair do not trip it: they are the filter bank's job, not a stop.
4. **Command vs motion** (``effort_volts``, ``stall_speed_radps`` for ``effort_persist_s``):
   a wheel that does not turn under a large command, or turns against it, for longer than
   the motor needs to respond. The command is what the node last sent the drive: volts for
   a voltage drive; for a velocity drive (``speed_command``: ODrive, CiA 402, which close
   their own speed loop) the wheel-speed target in rad/s, "large" then meaning at least
   ``effort_speed_radps``. Comparing volts there would never fire: a velocity target never
   reaches 12.

``check_sample`` returns the new state and a verdict; the node maps any verdict but OK to a
stop (``OVERSPEED`` keeps the historic PLAUSIBILITY reason, the others ENCODER_IMPLAUSIBLE)
and brakes at once: a ramp needs trustworthy wheel speeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

# Sums of periods (10 x 0.01 s) fall a few ulp short of the persistence time they reach.
_EPS_S = 1e-9


class Verdict(Enum):
    OK = "ok"
    OVERSPEED = "wheel speed above the physical limit"
    ACCELERATION = "wheel acceleration above the physical limit"
    YAW_RATE = "encoder yaw rate disagrees with the gyro"
    STALLED = "wheel not turning under a large command"
    REVERSED = "wheel turning against a large command"


@dataclass(frozen=True, slots=True)
class PlausibilityParams:
    wheel_radius_m: float
    half_track_m: float
    max_wheel_speed_radps: float
    max_wheel_accel_radps2: float
    yaw_rate_tolerance_radps: float
    yaw_rate_persist_s: float
    effort_volts: float
    stall_speed_radps: float
    effort_persist_s: float
    # Velocity drives: the command is a wheel-speed target (rad/s), large from this value.
    effort_speed_radps: float
    speed_command: bool


class PlausibilityState(NamedTuple):
    """Memory of the monitor: the previous sample's wheel speeds and persistence timers.
    A named tuple: one is built for every encoder sample (a frozen dataclass took three
    times as long)."""

    last_wheels: tuple[float, float] | None = None
    yaw_bad_s: float = 0.0
    effort_bad_s: tuple[float, float] = (0.0, 0.0)


# Read on every sample, as a module name: on Python 3.11 ``Verdict.OK`` goes through
# EnumType.__getattr__ on every read (about 70 ns against 7 ns).
_OK = Verdict.OK


def inexact_alternative(steps: int) -> int:
    """The other interval, in periods, that a receive-time interval of ``steps`` may really
    be: one less after a gap (a late receiver), two for a single period (a sender that
    caught up two periods in one frame)."""
    return steps - 1 if steps >= 2 else 2


def check_sample(
    p: PlausibilityParams,
    s: PlausibilityState,
    wheels: tuple[float, float],
    dt_s: float,
    gyro_radps: float | None,
    volts: tuple[float, float],
    alt_dt_s: tuple[float, ...] = (),
) -> tuple[PlausibilityState, Verdict]:
    """Check one encoder sample (wheel speeds over ``dt_s``) against the previous one, the
    latest gyro rate (None: no fresh gyro, cross-check skipped) and the last command
    (``volts``: volts, or wheel-speed targets in rad/s when ``p.speed_command``).

    ``alt_dt_s``: other intervals the sample may really span (an interval inferred from
    receive times); the acceleration bound uses the one that fits the previous sample best,
    and that interval's speeds are remembered for the next check.
    """
    # max(a, b) is written out as `b if b > a else a`, the builtin's own rule (NaN and ties
    # included): a builtin call costs four times as long.
    wl, wr = wheels
    if not (math.isfinite(wl) and math.isfinite(wr)):
        return s, Verdict.OVERSPEED
    al, ar = abs(wl), abs(wr)
    if (ar if ar > al else al) > p.max_wheel_speed_radps:
        return PlausibilityState(wheels, s.yaw_bad_s, s.effort_bad_s), Verdict.OVERSPEED
    verdict = _OK
    seen = wheels
    if s.last_wheels is not None and dt_s > 0.0:
        l0, r0 = s.last_wheels
        dl, dr = abs(wl - l0), abs(wr - r0)
        accel = (dr if dr > dl else dl) / dt_s
        for dt in alt_dt_s:  # the same counts over another interval
            k = dt_s / dt
            a = max(abs(wl * k - l0), abs(wr * k - r0)) / dt
            if a < accel:
                accel, seen = a, (wl * k, wr * k)
        if accel > p.max_wheel_accel_radps2:
            verdict = Verdict.ACCELERATION
    yaw_bad = 0.0
    if gyro_radps is not None:
        enc_yaw = (wr - wl) * p.wheel_radius_m / (2.0 * p.half_track_m)
        if abs(enc_yaw - gyro_radps) > p.yaw_rate_tolerance_radps:
            yaw_bad = s.yaw_bad_s + dt_s
    if verdict is _OK and yaw_bad >= p.yaw_rate_persist_s - _EPS_S:
        verdict = Verdict.YAW_RATE
    large = p.effort_speed_radps if p.speed_command else p.effort_volts
    timers: list[float] = []
    for w, u, t0 in zip(wheels, volts, s.effort_bad_s, strict=True):
        stalled = abs(w) < p.stall_speed_radps
        against = w * u < 0.0
        bad = abs(u) >= large and (stalled or against)
        t = t0 + dt_s if bad else 0.0
        timers.append(t)
        if verdict is _OK and t >= p.effort_persist_s - _EPS_S:
            verdict = Verdict.STALLED if stalled else Verdict.REVERSED
    new = PlausibilityState(seen, yaw_bad, (timers[0], timers[1]))
    return new, verdict
