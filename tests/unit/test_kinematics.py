"""Eq. 2, 3 and 18 identities (kinematics.py)."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from afc_embedded.control.kinematics import (
    body_from_wheels,
    error_rates,
    tracking_errors,
    wheel_setpoints,
    wrap_angle,
)
from afc_embedded.control.types import BodyCommand, Pose, WheelSpeeds

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
angles = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False)


@given(angles)
def test_wrap_angle_range_and_equivalence(a: float) -> None:
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


def test_wrap_angle_edges() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi) == math.pi
    assert wrap_angle(0.0) == 0.0
    assert math.isnan(wrap_angle(math.inf))
    assert math.isnan(wrap_angle(math.nan))


def test_tracking_errors_in_desired_frame() -> None:
    # desired at origin heading +y; actual 1 m to the desired robot's right (x = +1)
    ref = Pose(0.0, 0.0, math.pi / 2)
    x_e, y_e, phi_e = tracking_errors(ref, Pose(1.0, 0.0, math.pi / 2 + 0.1))
    assert math.isclose(x_e, 0.0, abs_tol=1e-12)
    assert math.isclose(y_e, -1.0)  # right of the desired heading is negative y_e
    assert math.isclose(phi_e, 0.1)
    # ahead of the desired robot: positive x_e
    x_e, y_e, _ = tracking_errors(ref, Pose(0.0, 2.0, math.pi / 2))
    assert math.isclose(x_e, 2.0) and math.isclose(y_e, 0.0, abs_tol=1e-12)


@given(finite, finite, angles, finite, finite, angles)
def test_tracking_errors_preserve_distance(
    xd: float, yd: float, pd: float, xr: float, yr: float, pr: float
) -> None:
    x_e, y_e, _ = tracking_errors(Pose(xd, yd, pd), Pose(xr, yr, pr))
    assert math.isclose(
        math.hypot(x_e, y_e), math.hypot(xr - xd, yr - yd), rel_tol=1e-9, abs_tol=1e-6
    )


def test_error_rates_match_finite_differences_of_eq2() -> None:
    """Eq. 3 is the derivative of eq. 2 along any pair of unicycle motions."""
    dt = 1e-4
    xd, yd, pd = 0.0, 0.0, 0.3
    xr, yr, pr = 0.4, -0.2, -0.5
    worst = 0.0
    for k in range(2000):
        t = k * dt
        v_d, w_d = 0.8 + 0.2 * math.sin(t), 0.5 * math.cos(2 * t)
        v_r, w_r = 0.6 + 0.3 * math.cos(3 * t), -0.4 + 0.1 * t
        e0 = tracking_errors(Pose(xd, yd, pd), Pose(xr, yr, pr))
        rates = error_rates(*e0, v_r, w_r, v_d, w_d)
        # exact-enough midpoint integration of both robots
        xd += dt * v_d * math.cos(pd + 0.5 * dt * w_d)
        yd += dt * v_d * math.sin(pd + 0.5 * dt * w_d)
        pd += dt * w_d
        xr += dt * v_r * math.cos(pr + 0.5 * dt * w_r)
        yr += dt * v_r * math.sin(pr + 0.5 * dt * w_r)
        pr += dt * w_r
        e1 = tracking_errors(Pose(xd, yd, pd), Pose(xr, yr, pr))
        for a, b, r in zip(e0, e1, rates, strict=True):
            worst = max(worst, abs((wrap_angle(b - a)) / dt - r))
    assert worst < 1e-3


def test_error_rates_sign_checks() -> None:
    # on the path, same speed: no error growth
    assert error_rates(0.0, 0.0, 0.0, 1.0, 0.2, 1.0, 0.2) == (0.0, 0.0, 0.0)
    # faster than desired: x_e grows; heading left of desired: y_e grows
    x_dot, y_dot, _ = error_rates(0.0, 0.0, 0.1, 1.2, 0.0, 1.0, 0.0)
    assert x_dot > 0 and y_dot > 0


@given(finite, finite)
def test_wheel_setpoints_round_trip(v: float, w: float) -> None:
    r, b = 0.30, 0.30
    ws = wheel_setpoints(BodyCommand(v, w), r, b)
    back = body_from_wheels(ws, r, b)
    assert math.isclose(back.v_mps, v, rel_tol=1e-9, abs_tol=1e-6)
    assert math.isclose(back.omega_radps, w, rel_tol=1e-9, abs_tol=1e-6)


def test_wheel_setpoints_eq18_values() -> None:
    ws = wheel_setpoints(BodyCommand(0.6, 1.0), 0.30, 0.30)
    assert math.isclose(ws.right_radps, (0.6 + 0.3) / 0.3)
    assert math.isclose(ws.left_radps, (0.6 - 0.3) / 0.3)
    # turning left (omega > 0) needs the right wheel faster
    assert ws.right_radps > ws.left_radps
    cmd = body_from_wheels(WheelSpeeds(1.0, 1.0), 0.30, 0.30)
    assert math.isclose(cmd.v_mps, 0.3) and cmd.omega_radps == 0.0
