"""ROBUST: sliding-mode control on the dynamic model (paper eq. 19, after Solea & Nunes 2007).

Dynamic model (the controller's belief; the plant may differ):
    v' = alpha u1,  omega' = beta u2,  u1 = tau_R + tau_L,  u2 = tau_R - tau_L,
    alpha = 1/(r m),  beta = b/(r I)        (m mass, I yaw inertia, wheel torques tau).
Separated surfaces, longitudinal and heading:
    s1 = x_e' + k1 x_e
    s2 = theta' + k2 theta,   theta = phi_e + atan(k_y y_e)
The lateral error enters through theta: the heading is asked to follow
phi_d - atan(k_y y_e), which points the chair back onto the path (on s2 = 0, theta -> 0, so
phi_e -> -atan(k_y y_e) and y_e' = v sin(phi_e) ~ -v k_y y_e). Without it the two separated
surfaces leave y_e undriven (docs/controllers/robust.md).
Equivalent control plus switching (sat boundary layer instead of sgn):
    u1 = -(D1 + Q1 s1 + P1 sat(s1/Phi1)) / (alpha cos(phi_e))
    u2 = -(D2 + Q2 s2 + P2 sat(s2/Phi2)) / beta
    D1 = -v_r phi_e' sin(phi_e) + omega_d y_e' + omega_d' y_e - v_d' + k1 x_e'
    D2 = -omega_d' + k2 theta'      (the second derivative of the atan term is left to the
                                     switching term: it is bounded and small)
The torques are bounded by the wheels' torque limit (this is where the mass and inertia
beliefs act: the same torque means a different acceleration), then integrated through the
model to the set-points (v_c, omega_c) the conventional PID inner loop tracks:
    v_c += alpha u1 dt,   omega_c += beta u2 dt.
Pure law: no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from afc_embedded.control.types import BodyCommand, LawStatus, Measured, ReferenceSample

__all__ = ["RobustParams", "RobustSlidingMode", "RobustState"]


def _sat(x: float) -> float:
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


@dataclass(frozen=True, slots=True)
class RobustParams:
    """Surfaces, reaching gains, the model's beliefs and the limits (SI units)."""

    # tuned by scripts/tune-gains robust on the fault-free circuit (docs/controllers/robust.md)
    k1: float = 4.0
    k2: float = 6.0
    k_y: float = 3.0
    q1: float = 3.0
    q2: float = 4.0
    p1: float = 0.2
    p2: float = 0.3
    phi1: float = 0.1
    phi2: float = 0.3
    mass_kg: float = 120.0
    yaw_inertia_kgm2: float = 15.0
    wheel_radius_m: float = 0.30
    half_track_m: float = 0.30
    torque_max_nm: float = 230.0  # per wheel, at the wheel (gear x k x current limit)
    v_max_mps: float = 1.7
    v_min_mps: float = 0.0
    omega_max_radps: float = 2.0
    cos_min: float = 0.2

    def __post_init__(self) -> None:
        for name in (
            "k1",
            "k2",
            "phi1",
            "phi2",
            "mass_kg",
            "yaw_inertia_kgm2",
            "wheel_radius_m",
            "half_track_m",
            "torque_max_nm",
            "v_max_mps",
            "omega_max_radps",
            "cos_min",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"RobustParams.{name} must be finite and > 0, got {value!r}")
        for name in ("k_y", "q1", "q2", "p1", "p2"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"RobustParams.{name} must be finite and >= 0, got {value!r}")
        if not math.isfinite(self.v_min_mps) or not -self.v_max_mps <= self.v_min_mps <= 0.0:
            raise ValueError(
                f"RobustParams.v_min_mps must be in [-v_max_mps, 0], got {self.v_min_mps!r}"
            )
        if self.cos_min >= 1.0:
            raise ValueError(f"RobustParams.cos_min must be < 1, got {self.cos_min!r}")

    @property
    def alpha(self) -> float:
        return 1.0 / (self.wheel_radius_m * self.mass_kg)

    @property
    def beta(self) -> float:
        return self.half_track_m / (self.wheel_radius_m * self.yaw_inertia_kgm2)


@dataclass(frozen=True, slots=True)
class RobustState:
    """The set-points integrated through the model."""

    v_c_mps: float = 0.0
    omega_c_radps: float = 0.0


_ZERO = BodyCommand(0.0, 0.0)


class RobustSlidingMode:
    """``step(state, ref, meas, dt_s) -> (state, BodyCommand, LawStatus)``; immutable."""

    __slots__ = ("_alpha", "_beta", "params")

    def __init__(self, params: RobustParams | None = None) -> None:
        self.params = params if params is not None else RobustParams()
        self._alpha = self.params.alpha
        self._beta = self.params.beta

    def initial_state(self) -> RobustState:
        return RobustState()

    def engage(self, body: BodyCommand) -> RobustState:
        p = self.params
        v = min(max(body.v_mps, p.v_min_mps), p.v_max_mps)
        w = min(max(body.omega_radps, -p.omega_max_radps), p.omega_max_radps)
        return RobustState(v, w)

    def step(
        self, state: RobustState, ref: ReferenceSample, meas: Measured, dt_s: float
    ) -> tuple[RobustState, BodyCommand, LawStatus]:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
        p = self.params
        clamped = 0
        pose = meas.pose
        cd = math.cos(ref.phi_rad)
        sd = math.sin(ref.phi_rad)
        dx = pose.x_m - ref.x_m
        dy = pose.y_m - ref.y_m
        x_e = cd * dx + sd * dy
        y_e = -sd * dx + cd * dy
        dphi = pose.phi_rad - ref.phi_rad
        if not math.isfinite(dphi):
            return RobustState(), _ZERO, LawStatus(finite=False, regime="invalid")
        phi_e = math.remainder(dphi, 2.0 * math.pi)
        v_r, w_r = meas.v_mps, meas.omega_radps
        v_d, w_d, a_d, alpha_d = ref.v_mps, ref.omega_radps, ref.a_mps2, ref.alpha_radps2
        c = math.cos(phi_e)
        s = math.sin(phi_e)
        # eq. 3
        xe_dot = -v_d + v_r * c + y_e * w_d
        ye_dot = v_r * s - x_e * w_d
        phie_dot = w_r - w_d
        # longitudinal surface and its equivalent control
        s1 = xe_dot + p.k1 * x_e
        d1 = -v_r * phie_dot * s + w_d * ye_dot + alpha_d * y_e - a_d + p.k1 * xe_dot
        c_g = c
        if abs(c) < p.cos_min:
            c_g = p.cos_min if c >= 0.0 else -p.cos_min
            clamped += 1
        u1 = -(d1 + p.q1 * s1 + p.p1 * _sat(s1 / p.phi1)) / (self._alpha * c_g)
        # heading surface with the lateral term
        ky_y = p.k_y * y_e
        theta = phi_e + math.atan(ky_y)
        theta_dot = phie_dot + p.k_y * ye_dot / (1.0 + ky_y * ky_y)
        s2 = theta_dot + p.k2 * theta
        d2 = -alpha_d + p.k2 * theta_dot
        u2 = -(d2 + p.q2 * s2 + p.p2 * _sat(s2 / p.phi2)) / self._beta
        if not (math.isfinite(u1) and math.isfinite(u2)):
            return RobustState(), _ZERO, LawStatus(finite=False, regime="invalid")
        # torque limits: |tau_R|, |tau_L| <= tau_max, the longitudinal part first
        tmax2 = 2.0 * p.torque_max_nm
        if abs(u1) > tmax2:
            u1, clamped = math.copysign(tmax2, u1), clamped + 1
        room = tmax2 - abs(u1)
        if abs(u2) > room:
            u2, clamped = math.copysign(room, u2), clamped + 1
        # integrate through the model to the set-points
        v_c = state.v_c_mps + self._alpha * u1 * dt_s
        w_c = state.omega_c_radps + self._beta * u2 * dt_s
        if v_c > p.v_max_mps:
            v_c, clamped = p.v_max_mps, clamped + 1
        elif v_c < p.v_min_mps:
            v_c, clamped = p.v_min_mps, clamped + 1
        if w_c > p.omega_max_radps:
            w_c, clamped = p.omega_max_radps, clamped + 1
        elif w_c < -p.omega_max_radps:
            w_c, clamped = -p.omega_max_radps, clamped + 1
        status = LawStatus(
            clamped=clamped,
            regime="sliding",
            values={
                "s1": s1,
                "s2": s2,
                "u1": u1,
                "u2": u2,
                "x_e": x_e,
                "y_e": y_e,
                "phi_e": phi_e,
            },
        )
        return RobustState(v_c, w_c), BodyCommand(v_c, w_c), status
