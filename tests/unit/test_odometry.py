"""Odometry from wrapping encoder counts."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from afc_embedded.control.types import Pose
from afc_embedded.estimation.odometry import (
    OdometryParams,
    OdometryState,
    update_odometry,
    wrapped_delta,
)

P = OdometryParams()


@given(st.integers(0, (1 << 24) - 1), st.integers(-(1 << 22), 1 << 22))
def test_wrapped_delta_recovers_any_step_across_the_wrap(old: int, step: int) -> None:
    new = (old + step) % (1 << 24)
    assert wrapped_delta(new, old, 1 << 24) == step


def test_straight_line_and_speed() -> None:
    s = OdometryState(Pose(0.0, 0.0, 0.0))
    s = update_odometry(P, s, (0, 0), 0.01)
    per_step = 100  # counts per 10 ms on both wheels
    for k in range(1, 101):
        s = update_odometry(P, s, (k * per_step, k * per_step), 0.01)
    dist = 100 * per_step * 2 * math.pi / P.counts_per_rev * P.wheel_radius_m
    assert abs(s.pose.x_m - dist) < 1e-9
    assert abs(s.pose.y_m) < 1e-12 and abs(s.pose.phi_rad) < 1e-12
    assert abs(s.v_mps - dist / 1.0) < 1e-9


def test_turn_in_place_and_counter_wrap() -> None:
    start = (1 << 24) - 500
    s = OdometryState(Pose(1.0, 2.0, 0.0), counts=(start, start))
    n = 1000
    s = update_odometry(P, s, ((start - n) % (1 << 24), (start + n) % (1 << 24)), 0.1)
    dphi = 2 * n * 2 * math.pi / P.counts_per_rev * P.wheel_radius_m / (2 * P.half_track_m)
    assert abs(s.pose.phi_rad - dphi) < 1e-12
    assert abs(s.pose.x_m - 1.0) < 1e-12 and abs(s.pose.y_m - 2.0) < 1e-12
    assert abs(s.omega_radps - dphi / 0.1) < 1e-9


def test_a_quarter_circle_ends_where_geometry_says() -> None:
    # Constant curvature: radius R, right wheel on R + b, left on R - b.
    R = 1.0
    s = OdometryState(Pose(0.0, 0.0, 0.0), counts=(0, 0))
    steps = 200
    arc = math.pi / 2 * R
    cpm = P.counts_per_rev / (2 * math.pi * P.wheel_radius_m)
    for k in range(1, steps + 1):
        f = k / steps
        left = round(f * arc * (R - P.half_track_m) / R * cpm)
        right = round(f * arc * (R + P.half_track_m) / R * cpm)
        s = update_odometry(P, s, (left, right), 0.01)
    assert math.hypot(s.pose.x_m - 1.0, s.pose.y_m - 1.0) < 2e-3
    assert abs(s.pose.phi_rad - math.pi / 2) < 1e-3
