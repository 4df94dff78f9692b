"""Fault compensation: the geometry the controller uses, from the diagnosis bank (pure).

The gyro measures yaw, so the bank sees each radius only relative to the track: it
estimates rho_j = r_j * b_nominal / b. Radius and track are told apart by one more fact, the
one a fitter uses when calibrating a chair: while the bank says NOMINAL, the mean of the
two radii is the nominal radius. The ratio s = r_nominal / mean(rho_L, rho_R) learnt then
gives the track (b = s b_nominal) and the radii (r_j = s rho_j); it is frozen while a fault
is decided, so a flat tyre changes the flat wheel's radius and nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from afc_embedded.control.types import WheelGeometry
from afc_embedded.estimation.diagnosis import BankOutput
from afc_embedded.estimation.hypotheses import Hypothesis

__all__ = ["CompensationParams", "CompensationState", "update_compensation"]


@dataclass(frozen=True, slots=True)
class CompensationParams:
    wheel_radius_m: float = 0.30
    half_track_m: float = 0.30
    # Time constant of the track-scale estimate while NOMINAL: short, so that the mean of
    # the two radii used is the nominal one at every instant (the common mode of the two
    # radii is what the gyro sees worst; the track absorbs it, and the heading does not
    # depend on it).
    scale_tau_s: float = 0.1
    # Bounds on the learnt scale: outside them the geometry is not believed (stays nominal).
    max_scale_error: float = 0.10
    # The scale is learnt only while the nominal filter holds at least this share of the
    # probability: a fault developing (its filter rising, not yet decided) must not be
    # absorbed into the track as a common-mode radius change.
    learn_probability: float = 0.9


@dataclass(frozen=True, slots=True)
class CompensationState:
    scale: float = 1.0
    geometry: WheelGeometry | None = None


def update_compensation(
    p: CompensationParams, s: CompensationState, out: BankOutput, dt_s: float
) -> CompensationState:
    """Advance the track-scale estimate by ``dt_s`` and return the geometry to use."""
    rl, rr = out.radius_left_m, out.radius_right_m
    if not out.settled or not (math.isfinite(rl) and math.isfinite(rr) and rl > 0.0 and rr > 0.0):
        return s  # nominal geometry until the bank has settled
    scale = s.scale
    nominal_leads = bool(out.probabilities) and out.probabilities[0] >= p.learn_probability
    if out.hypothesis is Hypothesis.NOMINAL and out.moving and nominal_leads:
        target = p.wheel_radius_m / (0.5 * (rl + rr))
        if abs(target - 1.0) <= p.max_scale_error:
            a = min(1.0, dt_s / p.scale_tau_s)
            scale += a * (target - scale)
    if out.hypothesis is Hypothesis.UNAVAILABLE:
        # A lying sensor: keep the last geometry (or nominal), learn nothing.
        return s
    geometry = WheelGeometry(rl * scale, rr * scale, p.half_track_m * scale)
    return CompensationState(scale, geometry)
