"""The speed loop a simulated velocity-mode drive runs (pure): back-EMF feed-forward plus a
PI on the wheel speed, with conditional integration (no wind-up while saturated)."""

from __future__ import annotations

from sim_plant.model import ChairParams


def speed_loop_volts(
    p: ChairParams,
    target_radps: float,
    omega_radps: float,
    integral_V: float,
    kp_V_per_radps: float,
    ki_V_per_rad: float,
    dt_s: float,
) -> tuple[float, float]:
    """(motor voltage, new integral) for one period."""
    vmax = p.supply_voltage_V
    e = target_radps - omega_radps
    u = p.gear_ratio * p.motor_constant_Nm_per_A * target_radps + kp_V_per_radps * e + integral_V
    if abs(u) < vmax:
        integral_V += ki_V_per_rad * e * dt_s
    return max(-vmax, min(vmax, u)), integral_V
