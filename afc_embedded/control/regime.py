"""Curvature-aware gain scheduling for the ANTIFRAGILE outer loop (paper section II.B.3).

The paper (section II.B.3 and the discussion of Fig. 6-7) separates a regime where the
reference is *entering* high curvature ("anticipation") from one where it is *leaving* it
("capacity building", a tolerated overshoot). We read "entering/leaving" from the rate of
change of the curvature *magnitude*, d|kappa|/dt = sgn(kappa) kappa', not from the sign of
kappa' alone: kappa' alone flips between a left and a right bend, which would make the law
treat mirrored paths differently (and break the left/right mirror symmetry of the law).

Two gain sets (plus the nominal one) are *blended* with a weight w in [-1, 1]
(w > 0 entering, w < 0 leaving), not switched, so the gains are continuous in time and the
schedule itself cannot chatter; w is also low-passed (backward Euler, time constant
``tau_s``) because the planner's kappa' can jump at spline-segment joints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = [
    "ENTERING_GAINS",
    "LEAVING_GAINS",
    "NOMINAL_GAINS",
    "CurvatureRegimeParams",
    "ReachingGains",
    "blend_gains",
    "curvature_magnitude_rate",
    "regime_label",
    "regime_weight_target",
    "update_regime_weight",
]


def _check_nonneg(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not math.isfinite(value) or value < 0.0:
            raise ValueError(f"{owner}.{name} must be finite and >= 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class ReachingGains:
    """Gains of the reaching law s' = -Q s - P sat(s/Phi) (paper eq. 11), per surface."""

    q1: float
    q2: float
    p1: float
    p2: float

    def __post_init__(self) -> None:
        # eq. 17: V' <= 0 needs Q_i, P_i >= 0
        _check_nonneg("ReachingGains", q1=self.q1, q2=self.q2, p1=self.p1, p2=self.p2)


# Tuned for the 20 Hz outer loop on the nominal chair (docs/controllers/antifragile.md).
NOMINAL_GAINS = ReachingGains(q1=1.0, q2=5.0, p1=0.3, p2=0.5)
ENTERING_GAINS = ReachingGains(q1=1.0, q2=12.0, p1=0.3, p2=1.0)
LEAVING_GAINS = ReachingGains(q1=1.0, q2=8.0, p1=0.3, p2=0.5)


@dataclass(frozen=True, slots=True)
class CurvatureRegimeParams:
    """Which gains to use, from d|kappa|/dt of the reference.

    ``enabled=False`` pins the nominal set (the ablation "without regime switching").
    The blend weight reaches +-1 at |d|kappa|/dt| >= ``full_rate_1pms`` and is 0 below
    ``deadband_1pms``.
    """

    enabled: bool = True
    nominal: ReachingGains = field(default_factory=lambda: NOMINAL_GAINS)
    entering: ReachingGains = field(default_factory=lambda: ENTERING_GAINS)
    leaving: ReachingGains = field(default_factory=lambda: LEAVING_GAINS)
    deadband_1pms: float = 0.02
    full_rate_1pms: float = 0.3
    tau_s: float = 0.2

    def __post_init__(self) -> None:
        _check_nonneg(
            "CurvatureRegimeParams",
            deadband_1pms=self.deadband_1pms,
            full_rate_1pms=self.full_rate_1pms,
            tau_s=self.tau_s,
        )
        if self.full_rate_1pms <= self.deadband_1pms:
            raise ValueError(
                "CurvatureRegimeParams.full_rate_1pms must exceed deadband_1pms, got "
                f"{self.full_rate_1pms!r} <= {self.deadband_1pms!r}"
            )


def curvature_magnitude_rate(kappa_1pm: float, dkappa_dt_1pms: float) -> float:
    """d|kappa|/dt; at kappa == 0 any change moves |kappa| up, so it is |kappa'|."""
    if kappa_1pm > 0.0:
        return dkappa_dt_1pms
    if kappa_1pm < 0.0:
        return -dkappa_dt_1pms
    return abs(dkappa_dt_1pms)


def regime_weight_target(
    kappa_1pm: float, dkappa_dt_1pms: float, params: CurvatureRegimeParams
) -> float:
    """Un-smoothed blend weight in [-1, 1]: +1 entering, -1 leaving high curvature."""
    if not params.enabled:
        return 0.0
    rate = curvature_magnitude_rate(kappa_1pm, dkappa_dt_1pms)
    mag = (abs(rate) - params.deadband_1pms) / (params.full_rate_1pms - params.deadband_1pms)
    if not mag > 0.0:  # also catches NaN
        return 0.0
    mag = min(mag, 1.0)
    return mag if rate > 0.0 else -mag


def update_regime_weight(
    weight: float,
    kappa_1pm: float,
    dkappa_dt_1pms: float,
    params: CurvatureRegimeParams,
    dt_s: float,
) -> float:
    """One backward-Euler step of the low-passed weight towards its target."""
    target = regime_weight_target(kappa_1pm, dkappa_dt_1pms, params)
    alpha = dt_s / (params.tau_s + dt_s)
    new = weight + alpha * (target - weight)
    return new if math.isfinite(new) else 0.0


def blend_gains(params: CurvatureRegimeParams, weight: float) -> tuple[float, float, float, float]:
    """(q1, q2, p1, p2) for a weight in [-1, 1]: convex blend of nominal and one other set."""
    n = params.nominal
    if weight > 0.0:
        o = params.entering
        w = min(weight, 1.0)
    elif weight < 0.0:
        o = params.leaving
        w = min(-weight, 1.0)
    else:
        return n.q1, n.q2, n.p1, n.p2
    return (
        n.q1 + w * (o.q1 - n.q1),
        n.q2 + w * (o.q2 - n.q2),
        n.p1 + w * (o.p1 - n.p1),
        n.p2 + w * (o.p2 - n.p2),
    )


def regime_label(weight: float, enabled: bool) -> str:
    """Name of the dominant regime, for LawStatus.regime."""
    if not enabled:
        return "fixed"
    if weight > 0.5:
        return "entering"
    if weight < -0.5:
        return "leaving"
    return "nominal"
