"""ANTIFRAGILE outer loop: variable-structure (sliding-mode) kinematic controller.

Axenie & Saveriano 2023, section II.B.5, eqs. 9, 11, 14, 15, 16-17; interpretations in
docs/controllers/antifragile.md. Pure law: no I/O, no clock.

Per outer period (default 20 Hz):
  eq. 2/3   errors and error rates from the odometry pose and measured (v_r, omega_r);
  eq. 9     s1 = x_e' + l1 x_e,  s2 = y_e' + l2 y_e + l0 [sgn(y_e)] phi_e;
  eq. 14    v_c' from s1' = -Q1 s1 - P1 sat(s1/Phi1), integrated over dt to give v_c;
  eq. 15    omega_c = omega_d + (...)/(v_r cos(phi_e) + l0 [sgn(y_e)]);
  regime    (Q, P) blended by d|kappa|/dt of the reference (regime.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from afc_embedded.control.regime import (
    CurvatureRegimeParams,
    blend_gains,
    regime_label,
    update_regime_weight,
)
from afc_embedded.control.types import BodyCommand, LawStatus, Measured, ReferenceSample

__all__ = [
    "AntifragileOuterLoop",
    "AntifragileParams",
    "AntifragileState",
    "LateralSurface",
]

LateralSurface = Literal["symmetric", "paper", "artemic"]
_SURFACES = ("symmetric", "paper", "artemic")


def _sat(x: float) -> float:
    """Boundary-layer replacement of sgn (paper: 'sgn can be replaced by sat')."""
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x


@dataclass(frozen=True, slots=True)
class AntifragileParams:
    """Surfaces, reaching law, limits and guards. Defaults: tuned for 20 Hz on the chair.

    ``lambda_0`` defaults to lambda_2 / (pi/3) (ARTEMIC's ratio: 1 m of lateral error asks
    for a 60 degree approach angle). ``lateral_surface`` selects the reading of eq. 9's
    lambda_0 sgn(y_e) phi_e term (see the doc): "symmetric" (default, odd in the mirror
    image, identical to eq. 9 for y_e >= 0), "paper" (eq. 9 as printed) or "artemic"
    (ARTEMIC's code, which also flips lambda_2 with sgn(y_e)).
    """

    lambda_1: float = 3.0
    lambda_2: float = 20.0
    lambda_0: float = 10.0
    phi1: float = 0.1
    phi2: float = 2.0
    regime: CurvatureRegimeParams = field(default_factory=CurvatureRegimeParams)
    lateral_surface: LateralSurface = "symmetric"
    v_max_mps: float = 1.7
    v_min_mps: float = 0.0
    omega_max_radps: float = 2.0
    accel_max_mps2: float = 1.5
    cos_min: float = 0.2
    denom_min: float = 0.2

    def __post_init__(self) -> None:
        for name in (
            "lambda_1",
            "lambda_2",
            "lambda_0",
            "phi1",
            "phi2",
            "v_max_mps",
            "omega_max_radps",
            "accel_max_mps2",
            "cos_min",
            "denom_min",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"AntifragileParams.{name} must be finite and > 0, got {value!r}")
        if not math.isfinite(self.v_min_mps) or not -self.v_max_mps <= self.v_min_mps <= 0.0:
            raise ValueError(
                f"AntifragileParams.v_min_mps must be in [-v_max_mps, 0], got {self.v_min_mps!r}"
            )
        if self.cos_min >= 1.0:
            raise ValueError(f"AntifragileParams.cos_min must be < 1, got {self.cos_min!r}")
        if self.lateral_surface not in _SURFACES:
            raise ValueError(
                f"AntifragileParams.lateral_surface must be one of {_SURFACES}, "
                f"got {self.lateral_surface!r}"
            )


@dataclass(frozen=True, slots=True)
class AntifragileState:
    """v_c integrator (eq. 14 integrated) and the low-passed regime weight."""

    v_c_mps: float = 0.0
    regime_weight: float = 0.0


_ZERO = BodyCommand(0.0, 0.0)


class AntifragileOuterLoop:
    """``step(state, ref, meas, dt_s) -> (state, BodyCommand, LawStatus)``; immutable."""

    __slots__ = ("params",)

    def __init__(self, params: AntifragileParams | None = None) -> None:
        self.params = params if params is not None else AntifragileParams()

    def initial_state(self, v_c_mps: float = 0.0) -> AntifragileState:
        """Start state; pass the measured speed when engaging a moving chair (bumpless)."""
        p = self.params
        return AntifragileState(min(max(v_c_mps, p.v_min_mps), p.v_max_mps), 0.0)

    def engage(self, body: BodyCommand) -> AntifragileState:
        """Bumpless start of a live switch: the integrator takes the last commanded speed."""
        return self.initial_state(body.v_mps)

    def step(
        self,
        state: AntifragileState,
        ref: ReferenceSample,
        meas: Measured,
        dt_s: float,
    ) -> tuple[AntifragileState, BodyCommand, LawStatus]:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
        p = self.params
        clamped = 0

        # eq. 2: errors in the desired frame (inlined: hot path)
        pose = meas.pose
        cd = math.cos(ref.phi_rad)
        sd = math.sin(ref.phi_rad)
        dx = pose.x_m - ref.x_m
        dy = pose.y_m - ref.y_m
        x_e = cd * dx + sd * dy
        y_e = -sd * dx + cd * dy
        dphi = pose.phi_rad - ref.phi_rad
        if not math.isfinite(dphi):
            return self._non_finite(state)
        phi_e = math.remainder(dphi, 2.0 * math.pi)
        if phi_e <= -math.pi:
            phi_e += 2.0 * math.pi

        v_r = meas.v_mps  # paper's "v_e" in eq. 15 is the measured robot speed
        v_d = ref.v_mps
        w_d = ref.omega_radps
        a_d = ref.a_mps2
        alpha_d = ref.alpha_radps2
        c = math.cos(phi_e)
        s = math.sin(phi_e)

        # eq. 3
        xe_dot = -v_d + v_r * c + y_e * w_d
        ye_dot = v_r * s - x_e * w_d
        phie_dot = meas.omega_radps - w_d

        # curvature regime -> (Q, P) of eq. 11
        weight = update_regime_weight(
            state.regime_weight, ref.kappa_1pm, ref.dkappa_dt_1pms, p.regime, dt_s
        )
        q1, q2, p1, p2 = blend_gains(p.regime, weight)

        # eq. 9 (sgn(0) = +1); the three readings of the lambda_0 term
        sg = 1.0 if y_e >= 0.0 else -1.0
        lam1 = p.lambda_1
        lam2 = p.lambda_2
        if p.lateral_surface == "symmetric":
            lam0 = p.lambda_0
        elif p.lateral_surface == "paper":
            lam0 = p.lambda_0 * sg
        else:  # "artemic"
            lam0 = p.lambda_0 * sg
            lam2 = lam2 * sg
        s1 = xe_dot + lam1 * x_e
        s2 = ye_dot + lam2 * y_e + lam0 * phi_e

        # eq. 14, sat boundary layer in place of sgn; cos(phi_e) kept away from 0, sign kept
        num1 = (
            -q1 * s1
            - p1 * _sat(s1 / p.phi1)
            - lam1 * xe_dot
            - alpha_d * y_e
            - w_d * ye_dot
            + v_r * phie_dot * s
            + a_d
        )
        c_g = c
        if abs(c) < p.cos_min:
            c_g = p.cos_min if c >= 0.0 else -p.cos_min
            clamped += 1
        vc_dot = num1 / c_g
        if not (math.isfinite(vc_dot) and math.isfinite(s2)):
            return self._non_finite(state)

        # integrate v_c' over the period; the *state* is limited (rate, then range) so the
        # integrator cannot wind up beyond what the chair is allowed to do
        dv = vc_dot * dt_s
        dv_max = p.accel_max_mps2 * dt_s
        if dv > dv_max:
            dv = dv_max
            clamped += 1
        elif dv < -dv_max:
            dv = -dv_max
            clamped += 1
        v_c = state.v_c_mps + dv
        if v_c > p.v_max_mps:
            v_c = p.v_max_mps
            clamped += 1
        elif v_c < p.v_min_mps:
            v_c = p.v_min_mps
            clamped += 1
        vc_dot_eff = (v_c - state.v_c_mps) / dt_s  # what the chair is actually asked to do

        # eq. 15 with the leading omega_d (derived from s2' = -Q2 s2 - P2 sat(s2/Phi2))
        num2 = (
            -q2 * s2
            - p2 * _sat(s2 / p.phi2)
            - lam2 * ye_dot
            - vc_dot_eff * s
            + alpha_d * x_e
            + w_d * xe_dot
        )
        den = v_r * c + lam0
        if abs(den) < p.denom_min:
            den = p.denom_min if den >= 0.0 else -p.denom_min
            clamped += 1
        w_c = w_d + num2 / den
        if not (math.isfinite(w_c) and math.isfinite(v_c)):
            return self._non_finite(state)
        if w_c > p.omega_max_radps:
            w_c = p.omega_max_radps
            clamped += 1
        elif w_c < -p.omega_max_radps:
            w_c = -p.omega_max_radps
            clamped += 1

        status = LawStatus(
            clamped=clamped,
            finite=True,
            regime=regime_label(weight, p.regime.enabled),
            values={
                "s1": s1,
                "s2": s2,
                "V": 0.5 * (s1 * s1 + s2 * s2),  # eq. 16
                "v_c_dot": vc_dot,
                "regime": weight,
                "x_e": x_e,
                "y_e": y_e,
                "phi_e": phi_e,
            },
        )
        return AntifragileState(v_c, weight), BodyCommand(v_c, w_c), status

    @staticmethod
    def _non_finite(
        state: AntifragileState,
    ) -> tuple[AntifragileState, BodyCommand, LawStatus]:
        # zero command and an integrator consistent with it; the node decides to stop
        return (
            AntifragileState(0.0, 0.0),
            _ZERO,
            LawStatus(clamped=0, finite=False, regime="invalid", values={}),
        )
