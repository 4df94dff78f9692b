"""Wheel odometry from cumulative, wrapping encoder counts (pure).

By default the controller keeps the *nominal* wheel radius: when a tyre goes flat on the real
chair its odometry drifts, exactly as on a real chair. That drift is what the faulted
scenarios score. With fault compensation the node passes the diagnosis bank's geometry (each
wheel's radius, the track) and the gyro's yaw rate, blended into the heading increment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from afc_embedded.control.types import Pose, WheelGeometry


@dataclass(frozen=True, slots=True)
class OdometryParams:
    wheel_radius_m: float = 0.30
    half_track_m: float = 0.30
    counts_per_rev: int = 32768
    # The CAN signal is 24-bit: deltas are taken modulo 2**24.
    count_modulus: int = 1 << 24

    def __post_init__(self) -> None:
        for name in ("wheel_radius_m", "half_track_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"odometry.{name}: expected a finite number > 0, got {v!r}")
        if self.counts_per_rev <= 0 or self.count_modulus <= 0:
            raise ValueError("odometry: counts_per_rev and count_modulus must be > 0")


class OdometryState(NamedTuple):
    """Immutable; a named tuple because one is built every control tick."""

    pose: Pose
    counts: tuple[int, int] | None = None
    v_mps: float = 0.0
    omega_radps: float = 0.0
    wheel_left_radps: float = 0.0
    wheel_right_radps: float = 0.0


def wrapped_delta(new: int, old: int, modulus: int) -> int:
    """Signed difference of two wrapping counters, in [-modulus/2, modulus/2)."""
    half = modulus // 2
    return (new - old + half) % modulus - half


def update_odometry(
    p: OdometryParams,
    s: OdometryState,
    counts: tuple[int, int],
    dt_s: float,
    geometry: WheelGeometry | None = None,
    yaw_rate_radps: float | None = None,
    gyro_weight: float = 0.0,
) -> OdometryState:
    """Integrate one encoder sample taken ``dt_s`` after the previous one.

    ``geometry`` replaces the nominal radius and half-track (fault compensation). With a
    finite ``yaw_rate_radps`` (bias removed) the heading increment is
    ``(1 - gyro_weight) * encoders + gyro_weight * yaw_rate * dt_s``.
    """
    if s.counts is None or dt_s <= 0:
        return OdometryState(s.pose, counts, 0.0, 0.0, 0.0, 0.0)
    rad_per_count = 2.0 * math.pi / p.counts_per_rev
    dl = wrapped_delta(counts[0], s.counts[0], p.count_modulus) * rad_per_count
    dr = wrapped_delta(counts[1], s.counts[1], p.count_modulus) * rad_per_count
    if geometry is None:
        r_l = r_r = p.wheel_radius_m
        b = p.half_track_m
    else:
        r_l, r_r, b = geometry.radius_left_m, geometry.radius_right_m, geometry.half_track_m
    ds_l = dl * r_l
    ds_r = dr * r_r
    ds = 0.5 * (ds_r + ds_l)
    dphi = (ds_r - ds_l) / (2.0 * b)
    if yaw_rate_radps is not None and gyro_weight > 0.0 and math.isfinite(yaw_rate_radps):
        dphi += gyro_weight * (yaw_rate_radps * dt_s - dphi)
    # Midpoint heading: exact for constant-curvature motion to second order.
    mid = s.pose.phi_rad + 0.5 * dphi
    phi = math.remainder(s.pose.phi_rad + dphi, 2.0 * math.pi)
    pose = Pose(s.pose.x_m + ds * math.cos(mid), s.pose.y_m + ds * math.sin(mid), phi)
    return OdometryState(pose, counts, ds / dt_s, dphi / dt_s, dl / dt_s, dr / dt_s)
