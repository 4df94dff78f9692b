"""RESILIENT: 4-rule Takagi-Sugeno-Kang fuzzy tracking (paper eq. 21, after Antonelli et al.
2007 and the first author's fuzzy demo).

Inputs: the distance to the reference point d_e (m) and the magnitude of a heading error
theta (rad). Outputs: the two wheel (rim) velocities, eq. 21:
    u_R = k_d d + k_t theta,    u_L = k_d d - k_t theta        (m/s at the rim)
with (k_d, k_t) the TSK weighted average of the four rules' consequents (AND = min):
    d small & |theta| small -> (0.25, 0.12)    d small & |theta| large -> (0.25, 0.25)
    d large & |theta| small -> (0.50, 0.12)    d large & |theta| large -> (0.50, 0.25)
Memberships (d in cm, |theta| in degrees): small(d) = clip((80 - d)/160, 0, 1),
large(d) = 1 - small(d); small(theta) = (180 - |theta|)/180, large = 1 - small.

Our readings (docs/controllers/resilient.md):
- sign: theta is *desired minus actual* (the demo's convention, the opposite of eq. 2), so a
  positive theta turns the chair left (u_R > u_L). theta = -(phi_e + atan(y_e / L)): the
  bearing of a look-ahead point L ahead of the reference on its tangent, so the lateral error
  is corrected too (with theta = -phi_e alone nothing steers y_e back);
- d is signed with the along-track error, d = -sgn(x_e) d_e: behind the reference the chair
  speeds up, ahead of it it slows down (an unsigned d_e would only ever push forward);
- feed-forward: the reference's wheel velocities (v_d -+ b omega_d) are added, so it tracks a
  moving reference; the fuzzy part is the feedback;
- the wheel velocities are turned into (v, omega) by the inverse of eq. 18 so the shared
  limits layer sees every law's output in the same form.
Memoryless; pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from afc_embedded.control.tracking_law import NoState
from afc_embedded.control.types import BodyCommand, LawStatus, Measured, ReferenceSample

__all__ = ["ResilientFuzzy", "ResilientParams"]


@dataclass(frozen=True, slots=True)
class ResilientParams:
    kd_small: float = 0.25
    kd_large: float = 0.50
    kt_small: float = 0.12
    kt_large: float = 0.25
    d_small_cm: float = 80.0  # small(d) = clip((d_small_cm - d)/d_span_cm, 0, 1)
    d_span_cm: float = 160.0
    lookahead_m: float = 0.25  # scripts/tune-gains resilient, fault-free (resilient.md)
    half_track_m: float = 0.30
    feedforward: bool = True
    v_max_mps: float = 1.7
    omega_max_radps: float = 2.0

    def __post_init__(self) -> None:
        for name in (
            "kd_small",
            "kd_large",
            "kt_small",
            "kt_large",
            "d_span_cm",
            "lookahead_m",
            "half_track_m",
            "v_max_mps",
            "omega_max_radps",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"ResilientParams.{name} must be finite and > 0, got {value!r}")
        if not math.isfinite(self.d_small_cm):
            raise ValueError(f"ResilientParams.d_small_cm must be finite, got {self.d_small_cm!r}")


def memberships(d_m: float, theta_abs_rad: float, p: ResilientParams) -> tuple[float, float]:
    """(small(d), small(|theta|)) in [0, 1]; large = 1 - small."""
    d_cm = 100.0 * d_m
    sd = min(max((p.d_small_cm - d_cm) / p.d_span_cm, 0.0), 1.0)
    deg = min(math.degrees(theta_abs_rad), 180.0)
    st = (180.0 - deg) / 180.0
    return sd, st


def tsk_gains(sd: float, st: float, p: ResilientParams) -> tuple[float, float]:
    """Weighted average of the four rules' (k_d, k_t), AND = min."""
    ld, lt = 1.0 - sd, 1.0 - st
    rules = (
        (min(sd, st), p.kd_small, p.kt_small),
        (min(sd, lt), p.kd_small, p.kt_large),
        (min(ld, st), p.kd_large, p.kt_small),
        (min(ld, lt), p.kd_large, p.kt_large),
    )
    wsum = sum(r[0] for r in rules)
    if wsum <= 0.0:  # cannot happen with complementary sets; kept as a guard
        return p.kd_small, p.kt_small
    kd = sum(w * a for w, a, _ in rules) / wsum
    kt = sum(w * b for w, _, b in rules) / wsum
    return kd, kt


_ZERO = BodyCommand(0.0, 0.0)


class ResilientFuzzy:
    """``step(state, ref, meas, dt_s) -> (state, BodyCommand, LawStatus)``."""

    __slots__ = ("params",)

    def __init__(self, params: ResilientParams | None = None) -> None:
        self.params = params if params is not None else ResilientParams()

    def initial_state(self) -> NoState:
        return NoState()

    def engage(self, body: BodyCommand) -> NoState:
        return NoState()

    def step(
        self, state: NoState, ref: ReferenceSample, meas: Measured, dt_s: float
    ) -> tuple[NoState, BodyCommand, LawStatus]:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
        p = self.params
        pose = meas.pose
        cd, sd_ = math.cos(ref.phi_rad), math.sin(ref.phi_rad)
        dx, dy = pose.x_m - ref.x_m, pose.y_m - ref.y_m
        x_e = cd * dx + sd_ * dy
        y_e = -sd_ * dx + cd * dy
        dphi = pose.phi_rad - ref.phi_rad
        if not (math.isfinite(x_e) and math.isfinite(y_e) and math.isfinite(dphi)):
            return state, _ZERO, LawStatus(finite=False, regime="invalid")
        phi_e = math.remainder(dphi, 2.0 * math.pi)
        d_e = math.hypot(x_e, y_e)
        theta = -(phi_e + math.atan(y_e / p.lookahead_m))  # desired minus actual
        theta = math.remainder(theta, 2.0 * math.pi)
        mu_d, mu_t = memberships(d_e, abs(theta), p)
        kd, kt = tsk_gains(mu_d, mu_t, p)
        d_signed = -d_e if x_e > 0.0 else d_e
        u_r = kd * d_signed + kt * theta
        u_l = kd * d_signed - kt * theta
        if p.feedforward:
            u_r += ref.v_mps + p.half_track_m * ref.omega_radps
            u_l += ref.v_mps - p.half_track_m * ref.omega_radps
        v = 0.5 * (u_r + u_l)
        w = 0.5 * (u_r - u_l) / p.half_track_m
        if not (math.isfinite(v) and math.isfinite(w)):
            return state, _ZERO, LawStatus(finite=False, regime="invalid")
        clamped = 0
        if abs(v) > p.v_max_mps:
            v, clamped = math.copysign(p.v_max_mps, v), clamped + 1
        if abs(w) > p.omega_max_radps:
            w, clamped = math.copysign(p.omega_max_radps, w), clamped + 1
        status = LawStatus(
            clamped=clamped,
            regime="fuzzy",
            values={
                "d_e": d_e,
                "theta": theta,
                "k_d": kd,
                "k_t": kt,
                "x_e": x_e,
                "y_e": y_e,
                "phi_e": phi_e,
            },
        )
        return state, BodyCommand(v, w), status
