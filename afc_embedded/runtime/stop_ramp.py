"""The controlled stop as a pure function of time: wheel targets ramp to zero, bounded.

A controlled stop starts from the wheel speeds measured at the stop and lowers each wheel's
target toward zero at the configured deceleration, as a function of the node's own clock
(elapsed time since the stop, not a count of ticks, so a late tick does not stretch it). It
ends with BRAKE when the targets are zero and the measured wheels are at standstill, or at
its time bound, whichever comes first:

    bound = v0 / safe_stop_decel_mps2 + stop_ramp_margin_s

with v0 the faster wheel's rim speed at the stop. At the bound the node brakes whatever the
encoders say (a slope, a wrong encoder sign or a dead inner loop cannot keep it ramping).
"""

from __future__ import annotations

from dataclasses import dataclass

from afc_embedded.control.types import WheelSpeeds

# Measured wheel speed below which the chair counts as standing still (0.03 m/s at r=0.3 m).
STANDSTILL_RADPS = 0.1


@dataclass(frozen=True, slots=True)
class StopRamp:
    start_ns: int
    left0_radps: float
    right0_radps: float
    decel_radps2: float  # wheel angular deceleration: decel_mps2 / r
    bound_ns: int  # elapsed time at which the ramp brakes regardless


def start_ramp(
    now_ns: int,
    wheels: WheelSpeeds,
    decel_mps2: float,
    wheel_radius_m: float,
    margin_s: float,
    max_target_radps: float,
) -> StopRamp:
    """A ramp from the measured ``wheels`` (each clamped to ``max_target_radps``)."""
    left = max(-max_target_radps, min(max_target_radps, wheels.left_radps))
    right = max(-max_target_radps, min(max_target_radps, wheels.right_radps))
    v0 = max(abs(left), abs(right)) * wheel_radius_m
    bound_s = v0 / decel_mps2 + margin_s
    return StopRamp(now_ns, left, right, decel_mps2 / wheel_radius_m, round(bound_s * 1e9))


def ramp_targets(ramp: StopRamp, now_ns: int) -> WheelSpeeds:
    """Wheel targets ``now_ns``: each start speed moved toward zero by decel x elapsed."""
    drop = ramp.decel_radps2 * max(0, now_ns - ramp.start_ns) / 1e9
    return WheelSpeeds(_toward_zero(ramp.left0_radps, drop), _toward_zero(ramp.right0_radps, drop))


def ramp_done(ramp: StopRamp, now_ns: int, wheels: WheelSpeeds) -> bool:
    """True when the ramp must end in BRAKE: standstill at zero targets, or the time bound."""
    if now_ns - ramp.start_ns >= ramp.bound_ns:
        return True
    t = ramp_targets(ramp, now_ns)
    still = max(abs(wheels.left_radps), abs(wheels.right_radps)) < STANDSTILL_RADPS
    return t.left_radps == 0.0 and t.right_radps == 0.0 and still


def _toward_zero(x: float, step: float) -> float:
    if abs(x) <= step:
        return 0.0
    return x - step if x > 0 else x + step
