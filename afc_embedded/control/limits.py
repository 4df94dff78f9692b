"""The one limits layer every law goes through, between the law and eq. 18.

In the style of a diff-drive speed limiter, with the bugs its users reported designed out:

- the limiter's state is its own last *output* (not the law's last request), so a limit
  holds on every cycle until the output has really reached the request (a limiter that
  remembers the request applies its limit for one cycle only);
- the jerk limit bounds the change of the *applied* acceleration per step, ``j dt``, and the
  acceleration is derived from the output (``(v - v_prev) / dt``), so it cannot overshoot
  by a factor of two (the reported bug took the acceleration change over two steps);
- the output never passes the request: when the next step would cross it, it lands on it,
  so a chair that stops (request 0) never backs up (a jerk-limited ramp otherwise overshoots
  through zero and reverses);
- acceleration (|v| growing) and deceleration (|v| shrinking) have separate limits;
- a per-wheel speed cap scales v and omega *together*, so the curvature omega/v the law asked
  for is kept (clipping each wheel alone would turn the chair off its path).

Order per step: wheel cap on the request, then for v and for omega: speed bound, jerk bound on
the acceleration, acceleration/deceleration bound, no-overshoot; finally the wheel cap again
on the output (the cap is a safety bound: it wins over the rate limits in the rare step
where both cannot hold). Pure: numbers in, numbers out, explicit dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from afc_embedded.control.types import BodyCommand

__all__ = ["AxisLimits", "LimiterState", "LimitsParams", "limit_axis", "limit_body"]


@dataclass(frozen=True, slots=True)
class AxisLimits:
    """Bounds of one axis (v in m/s or omega in rad/s, and their rates)."""

    max: float
    min: float
    accel: float
    decel: float
    jerk: float

    def __post_init__(self) -> None:
        for name in ("max", "accel", "decel", "jerk"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"AxisLimits.{name} must be finite and > 0, got {value!r}")
        if not math.isfinite(self.min) or not -self.max <= self.min <= 0.0:
            raise ValueError(f"AxisLimits.min must be in [-max, 0], got {self.min!r}")


@dataclass(frozen=True, slots=True)
class LimitsParams:
    """The shared limits (the same for every law, so the comparison stays fair).

    ``v_*`` in m/s, m/s^2, m/s^3; ``omega_*`` in rad/s, rad/s^2, rad/s^3; the wheel cap in
    rad/s. Defaults: the chair's top speed 1.7 m/s, comfortable accelerations.
    """

    v_max: float = 1.7
    v_min: float = -0.5
    v_accel: float = 1.5
    v_decel: float = 2.0
    v_jerk: float = 10.0
    omega_max: float = 2.0
    omega_accel: float = 4.0
    omega_decel: float = 6.0
    omega_jerk: float = 60.0
    wheel_speed_max_radps: float = 6.0

    def __post_init__(self) -> None:
        self.v_axis()  # the axis checks raise on a bad value
        self.omega_axis()
        if not math.isfinite(self.wheel_speed_max_radps) or self.wheel_speed_max_radps <= 0.0:
            raise ValueError(
                "LimitsParams.wheel_speed_max_radps must be finite and > 0, "
                f"got {self.wheel_speed_max_radps!r}"
            )

    def v_axis(self) -> AxisLimits:
        return AxisLimits(self.v_max, self.v_min, self.v_accel, self.v_decel, self.v_jerk)

    def omega_axis(self) -> AxisLimits:
        return AxisLimits(
            self.omega_max,
            -self.omega_max,
            self.omega_accel,
            self.omega_decel,
            self.omega_jerk,
        )


@dataclass(frozen=True, slots=True)
class LimiterState:
    """Last output and its acceleration, per axis."""

    v: float = 0.0
    a_v: float = 0.0
    omega: float = 0.0
    a_omega: float = 0.0


def clamp(x: float, lim: float) -> float:
    """``max(-lim, min(lim, x))`` without the two builtin calls, which cost about four times
    as long on Python 3.11 (the control tick clamps several values every period): the same
    result for every input, NaN included (it becomes ``lim``), and at a tie the limit
    itself, as the builtins return it."""
    m = x if x < lim else lim  # min(lim, x)
    return m if m > -lim else -lim  # max(-lim, m)


def limit_axis(
    x_prev: float, a_prev: float, target: float, lim: AxisLimits, dt_s: float
) -> tuple[float, float, int]:
    """One axis, one step: ``(x, a, clamped)`` from the last output and acceleration."""
    clamped = 0
    t = target
    if t > lim.max:
        t, clamped = lim.max, clamped + 1
    elif t < lim.min:
        t, clamped = lim.min, clamped + 1
    a = (t - x_prev) / dt_s
    # jerk: the applied acceleration moves by at most j dt per step
    da = lim.jerk * dt_s
    if a > a_prev + da:
        a, clamped = a_prev + da, clamped + 1
    elif a < a_prev - da:
        a, clamped = a_prev - da, clamped + 1
    # accelerating while |x| grows, decelerating while it shrinks (towards or through 0)
    hi = lim.accel if x_prev >= 0.0 else lim.decel
    lo = lim.decel if x_prev > 0.0 else lim.accel
    if a > hi:
        a, clamped = hi, clamped + 1
    elif a < -lo:
        a, clamped = -lo, clamped + 1
    x = x_prev + a * dt_s
    # never pass the request (no overshoot, no backing up after a stop)
    if (x - t) * (x_prev - t) < 0.0 or (x_prev == t and x != t):
        x = t
        a = (t - x_prev) / dt_s
    # The bound wins over the jerk limit: still accelerating near the top speed when the
    # request drops, the jerk-limited deceleration would carry x past lim.max for a step.
    if x > lim.max or x < lim.min:
        x = min(lim.max, max(lim.min, x))
        a, clamped = (x - x_prev) / dt_s, clamped + 1
    return x, a, clamped


def _cap(v: float, w: float, half_track_m: float, r: float, cap: float) -> tuple[float, float]:
    worst = (abs(v) + half_track_m * abs(w)) / r
    if worst <= cap:
        return v, w
    k = cap / worst
    return v * k, w * k


def limit_body(
    state: LimiterState,
    request: BodyCommand,
    params: LimitsParams,
    dt_s: float,
    wheel_radius_m: float,
    half_track_m: float,
) -> tuple[LimiterState, BodyCommand, int]:
    """The limited body command for ``request``; geometry as arguments (eq. 18's r, b)."""
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
    v_req, w_req = request.v_mps, request.omega_radps
    if not (math.isfinite(v_req) and math.isfinite(w_req)):
        # a non-finite request is the law's failure: hold nothing, ask for zero
        v_req, w_req = 0.0, 0.0
    cap = params.wheel_speed_max_radps
    v_t, w_t = _cap(v_req, w_req, half_track_m, wheel_radius_m, cap)
    clamped = int((v_t, w_t) != (v_req, w_req))
    v, a_v, c1 = limit_axis(state.v, state.a_v, v_t, params.v_axis(), dt_s)
    w, a_w, c2 = limit_axis(state.omega, state.a_omega, w_t, params.omega_axis(), dt_s)
    v_c, w_c = _cap(v, w, half_track_m, wheel_radius_m, cap)
    if (v_c, w_c) != (v, w):
        clamped += 1
        a_v = (v_c - state.v) / dt_s
        a_w = (w_c - state.omega) / dt_s
    return LimiterState(v_c, a_v, w_c, a_w), BodyCommand(v_c, w_c), clamped + c1 + c2
