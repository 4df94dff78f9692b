"""Wheel odometry from cumulative, wrapping encoder counts (pure).

The controller keeps the *nominal* wheel radius: when a tyre goes flat on the real chair its
odometry drifts, exactly as on a real chair. That drift is what the faulted scenarios score.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from afc_embedded.control.types import Pose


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


@dataclass(frozen=True, slots=True)
class OdometryState:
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
    p: OdometryParams, s: OdometryState, counts: tuple[int, int], dt_s: float
) -> OdometryState:
    """Integrate one encoder sample taken ``dt_s`` after the previous one."""
    if s.counts is None or dt_s <= 0:
        return OdometryState(s.pose, counts, 0.0, 0.0, 0.0, 0.0)
    rad_per_count = 2.0 * math.pi / p.counts_per_rev
    dl = wrapped_delta(counts[0], s.counts[0], p.count_modulus) * rad_per_count
    dr = wrapped_delta(counts[1], s.counts[1], p.count_modulus) * rad_per_count
    ds_l = dl * p.wheel_radius_m
    ds_r = dr * p.wheel_radius_m
    ds = 0.5 * (ds_r + ds_l)
    dphi = (ds_r - ds_l) / (2.0 * p.half_track_m)
    # Midpoint heading: exact for constant-curvature motion to second order.
    mid = s.pose.phi_rad + 0.5 * dphi
    phi = math.remainder(s.pose.phi_rad + dphi, 2.0 * math.pi)
    pose = Pose(s.pose.x_m + ds * math.cos(mid), s.pose.y_m + ds * math.sin(mid), phi)
    return OdometryState(pose, counts, ds / dt_s, dphi / dt_s, dl / dt_s, dr / dt_s)
