"""Unicycle kinematics shared by every controller (paper eqs. 1-3 and 18).

Pure functions, plain ``math`` (they sit on the hot path). SI units: m, rad, s.
Conventions (paper Fig. 2): errors are *actual minus desired*,
expressed in the *desired* frame; ``b`` is half the distance between the driving wheels.
"""

from __future__ import annotations

import math

from afc_embedded.control.types import BodyCommand, Pose, WheelGeometry, WheelSpeeds

_TWO_PI = 2.0 * math.pi

__all__ = [
    "body_from_wheels",
    "error_rates",
    "tracking_errors",
    "wheel_setpoints",
    "wheel_setpoints_for",
    "wrap_angle",
]


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle into (-pi, pi]. Non-finite input gives NaN (callers check finiteness)."""
    if not math.isfinite(angle_rad):
        return math.nan  # math.remainder raises on inf; NaN lets the caller's guard fire
    wrapped = math.remainder(angle_rad, _TWO_PI)  # in [-pi, pi]
    if wrapped <= -math.pi:
        wrapped += _TWO_PI
    return wrapped


def tracking_errors(ref: Pose, pose: Pose) -> tuple[float, float, float]:
    """Eq. 2: (x_e, y_e, phi_e) of ``pose`` (actual) relative to ``ref`` (desired).

    x_e is along the desired heading, y_e to its left, phi_e = wrap(phi_r - phi_d).
    """
    dx = pose.x_m - ref.x_m
    dy = pose.y_m - ref.y_m
    c = math.cos(ref.phi_rad)
    s = math.sin(ref.phi_rad)
    return (c * dx + s * dy, -s * dx + c * dy, wrap_angle(pose.phi_rad - ref.phi_rad))


def error_rates(
    x_e: float,
    y_e: float,
    phi_e: float,
    v_r: float,
    omega_r: float,
    v_d: float,
    omega_d: float,
) -> tuple[float, float, float]:
    """Eq. 3: time derivatives (x_e', y_e', phi_e') for robot rates (v_r, omega_r)."""
    return (
        -v_d + v_r * math.cos(phi_e) + y_e * omega_d,
        v_r * math.sin(phi_e) - x_e * omega_d,
        omega_r - omega_d,
    )


def wheel_setpoints(cmd: BodyCommand, r: float, b: float) -> WheelSpeeds:
    """Eq. 18: wheel angular velocities (rad/s) for a body command; r radius, b half-track."""
    return WheelSpeeds(
        left_radps=(cmd.v_mps - b * cmd.omega_radps) / r,
        right_radps=(cmd.v_mps + b * cmd.omega_radps) / r,
    )


def wheel_setpoints_for(cmd: BodyCommand, g: WheelGeometry) -> WheelSpeeds:
    """Eq. 18 with each wheel's own radius (fault compensation): the contact speeds
    v -+ b omega, divided by the radius that wheel really rolls on."""
    b = g.half_track_m
    return WheelSpeeds(
        left_radps=(cmd.v_mps - b * cmd.omega_radps) / g.radius_left_m,
        right_radps=(cmd.v_mps + b * cmd.omega_radps) / g.radius_right_m,
    )


def body_from_wheels(w: WheelSpeeds, r: float, b: float) -> BodyCommand:
    """Inverse of eq. 18: body (v, omega) from wheel angular velocities."""
    return BodyCommand(
        v_mps=0.5 * r * (w.right_radps + w.left_radps),
        omega_radps=0.5 * r * (w.right_radps - w.left_radps) / b,
    )
