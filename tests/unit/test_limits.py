"""The shared limits layer (control/limits.py), including the speed-limiter bugs users of
diff-drive controllers reported: a limit applied for one cycle only, a jerk limit that
overshoots by 2x, a chair that backs up after stopping."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from afc_embedded.control.limits import LimiterState, LimitsParams, limit_axis, limit_body
from afc_embedded.control.types import BodyCommand

DT = 0.05
R, B = 0.30, 0.30
P = LimitsParams(
    v_max=1.7,
    v_min=-0.5,
    v_accel=1.5,
    v_decel=2.0,
    v_jerk=10.0,
    omega_max=2.0,
    omega_accel=4.0,
    omega_decel=6.0,
    omega_jerk=60.0,
    wheel_speed_max_radps=6.0,
)


def run(requests: list[BodyCommand], p: LimitsParams = P) -> list[tuple[LimiterState, BodyCommand]]:
    s = LimiterState()
    out = []
    for req in requests:
        s, cmd, _ = limit_body(s, req, p, DT, R, B)
        out.append((s, cmd))
    return out


def test_acceleration_limit_holds_on_every_cycle_not_just_the_first() -> None:
    no_jerk = LimitsParams(v_jerk=1e6, omega_jerk=1e6)
    out = run([BodyCommand(1.0, 0.0)] * 30, no_jerk)
    v = [c.v_mps for _, c in out]
    # 1.5 m/s^2 for 0.05 s = 0.075 m/s per cycle, cycle after cycle, until 1.0 is reached
    for k in range(13):
        assert math.isclose(v[k], 0.075 * (k + 1), rel_tol=1e-9)
    assert v[13] == 1.0 and v[-1] == 1.0


def test_deceleration_has_its_own_limit() -> None:
    no_jerk = LimitsParams(v_jerk=1e6, omega_jerk=1e6)
    s = LimiterState(v=1.0)
    s, cmd, _ = limit_body(s, BodyCommand(0.0, 0.0), no_jerk, DT, R, B)
    assert math.isclose(cmd.v_mps, 1.0 - 2.0 * DT)  # decel 2.0, not accel 1.5
    s = LimiterState(v=-0.4)
    s, cmd, _ = limit_body(s, BodyCommand(0.0, 0.0), no_jerk, DT, R, B)
    assert math.isclose(cmd.v_mps, -0.4 + 2.0 * DT)  # towards zero from reverse: decel too


def test_jerk_limit_does_not_overshoot_by_two() -> None:
    out = run([BodyCommand(1.5, 0.0)] * 40)
    acc = [s.a_v for s, _ in out]
    prev = 0.0
    for a in acc[:-1]:
        assert a - prev <= 10.0 * DT + 1e-9  # j dt = 0.5 m/s^2 per cycle, never 1.0
        assert a <= 1.5 + 1e-9
        prev = a
    assert math.isclose(acc[0], 0.5) and math.isclose(acc[1], 1.0)


def test_chair_does_not_back_up_after_stopping() -> None:
    # cruise at 1 m/s, then stop: with jerk limits the ramp must land on 0 and stay there
    s = LimiterState(v=1.0, a_v=0.0)
    vs = []
    for _ in range(60):
        s, cmd, _ = limit_body(s, BodyCommand(0.0, 0.0), P, DT, R, B)
        vs.append(cmd.v_mps)
    assert min(vs) >= 0.0
    assert vs[-1] == 0.0 and s.a_v == 0.0
    assert all(b <= a for a, b in itertools.pairwise(vs))  # monotone, no oscillation


def test_wheel_cap_scales_both_wheels_and_keeps_the_curvature() -> None:
    # the request's outer wheel would turn at (1.6 + 0.3 * 2.0) / 0.3 = 7.33 rad/s > 6
    out = run([BodyCommand(1.6, 2.0)] * 60)
    for _, cmd in out:
        assert (abs(cmd.v_mps) + B * abs(cmd.omega_radps)) / R <= 6.0 + 1e-9
    _, cmd = out[-1]
    assert math.isclose((cmd.v_mps + B * cmd.omega_radps) / R, 6.0)
    assert math.isclose(cmd.omega_radps / cmd.v_mps, 2.0 / 1.6)  # the curvature is kept
    _, _, clamped = limit_body(out[-1][0], BodyCommand(1.6, 2.0), P, DT, R, B)
    assert clamped >= 1


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@given(
    v0=st.floats(-0.5, 1.7),
    w0=st.floats(-2.0, 2.0),
    a0=st.floats(-2.0, 1.5),
    v=finite,
    w=finite,
)
def test_output_within_limits_for_any_finite_request(
    v0: float, w0: float, a0: float, v: float, w: float
) -> None:
    s = LimiterState(v0, a0, w0, 0.0)
    _s2, cmd, _ = limit_body(s, BodyCommand(v, w), P, DT, R, B)
    assert math.isfinite(cmd.v_mps) and math.isfinite(cmd.omega_radps)
    assert -0.5 - 1e-12 <= cmd.v_mps <= 1.7 + 1e-12
    assert abs(cmd.omega_radps) <= 2.0 + 1e-12
    assert (abs(cmd.v_mps) + B * abs(cmd.omega_radps)) / R <= 6.0 + 1e-9


def test_top_speed_holds_when_the_request_drops_while_still_accelerating() -> None:
    # Found by the property test above: at 1.6875 m/s, still accelerating at 1.0 m/s^2,
    # a request of 0 must not carry the jerk-limited output past the 1.7 m/s maximum.
    s = LimiterState(1.6875, 1.0, 0.0, 0.0)
    s, cmd, _ = limit_body(s, BodyCommand(0.0, 0.0), P, DT, R, B)
    # The jerk limit alone would give 1.6875 + (1.0 - 10 x 0.05) x 0.05 = 1.7125 m/s: the
    # bound wins, and the applied acceleration is what reaching it takes.
    assert cmd.v_mps == 1.7
    assert s.a_v == pytest.approx((1.7 - 1.6875) / DT)
    for _ in range(5):
        s, cmd, _ = limit_body(s, BodyCommand(0.0, 0.0), P, DT, R, B)
        assert cmd.v_mps <= 1.7
    assert s.v < 1.6875  # and it does come down


def test_non_finite_request_asks_for_zero() -> None:
    s = LimiterState(v=0.05)
    _, cmd, _ = limit_body(s, BodyCommand(math.nan, math.inf), P, DT, R, B)
    # a ramp towards zero under the limits, never a jump and never the non-finite value
    assert 0.0 <= cmd.v_mps < 0.05 and cmd.omega_radps == 0.0


def test_axis_reaches_target_exactly() -> None:
    p = P.v_axis()
    x, a = 0.0, 0.0
    for _ in range(100):
        x, a, _ = limit_axis(x, a, 0.3, p, DT)
    assert x == 0.3
