"""Singular-perturbation PID for one wheel motor (paper eqs. 6-7).

Reduced motor model at the wheel (inductance L -> 0, the paper's small parameter eps):
    J_eff Omega' = -(N^2 k^2 / R + c) Omega + (N k / R) u
Control law (our reading of the garbled eq. 7):
    u = (k1 + k2 s + eps k3 / s) e,     e = Omega* - Omega,   eps = L
so Kp = k1, the derivative gain is k2 and the integral gain eps*k3 is small: the integral
acts on the slow time scale, the PD part sets the fast one (k1, k2 chosen so that the PD
loop on the reduced model is Hurwitz; poles in docs/controllers/antifragile.md).

Discretisation at the inner rate (default 100 Hz):
  - P on the error;
  - D on the *measurement* (no derivative kick when the 20 Hz outer loop steps the
    set-point; the closed-loop poles are those of D-on-error, only the zeros differ),
    through a first-order filter tau_d (backward Euler: bounded and non-ringing for any
    tau_d >= 0, which matters on a quantised encoder speed);
  - I by forward Euler with back-calculation anti-windup (tracking time t_track) and a hard
    bound |I| <= u_max;
  - optional back-EMF feed-forward u_ff = N k Omega* (off by default: the paper has a PID);
  - output clamped to the supply, +-u_max.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from afc_embedded.control.types import LawStatus

__all__ = ["PidState", "SingularPerturbationPid", "SingularPerturbationPidParams"]


@dataclass(frozen=True, slots=True)
class SingularPerturbationPidParams:
    """Gains in volts per rad/s (k1), V s/rad... per rad/s^2 (k2), V/rad per henry (k3).

    The integral gain actually applied is ``epsilon * k3`` (V per rad). Defaults are tuned
    for the nominal chair at 100 Hz with a 10 ms measurement delay (see the doc).
    """

    k1: float = 5.0
    k2: float = 0.02
    k3: float = 40000.0
    epsilon: float = 1.0e-3
    derivative_tau_s: float = 0.02
    t_track_s: float = 0.05
    u_max_v: float = 24.0
    feedforward: bool = False
    ff_v_per_radps: float = 32.0 * 0.12

    def __post_init__(self) -> None:
        for name in ("k1", "k2", "k3", "epsilon", "derivative_tau_s", "ff_v_per_radps"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(
                    f"SingularPerturbationPidParams.{name} must be finite and >= 0, got {value!r}"
                )
        for name in ("t_track_s", "u_max_v"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(
                    f"SingularPerturbationPidParams.{name} must be finite and > 0, got {value!r}"
                )

    @property
    def ki(self) -> float:
        """Integral gain applied, eps * k3 (V per rad)."""
        return self.epsilon * self.k3


class PidState(NamedTuple):
    """Integrator (V), filtered measurement derivative (rad/s^2), last measurement.
    Immutable; a named tuple because two are built every control tick."""

    integral_v: float = 0.0
    d_filtered: float = 0.0
    prev_measured_radps: float = 0.0
    primed: bool = False


class SingularPerturbationPid:
    """``step(state, target_radps, measured_radps, dt_s) -> (state, volts, LawStatus)``."""

    __slots__ = ("params",)

    def __init__(self, params: SingularPerturbationPidParams | None = None) -> None:
        self.params = params if params is not None else SingularPerturbationPidParams()

    @staticmethod
    def initial_state() -> PidState:
        return PidState()

    def step(
        self,
        state: PidState,
        target_radps: float,
        measured_radps: float,
        dt_s: float,
    ) -> tuple[PidState, float, LawStatus]:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
        p = self.params
        e = target_radps - measured_radps
        if not math.isfinite(e):
            return PidState(), 0.0, LawStatus(clamped=0, finite=False, regime="invalid")

        # filtered derivative of the measurement; first call: no history, no kick
        dy = measured_radps - state.prev_measured_radps if state.primed else 0.0
        tau = p.derivative_tau_s
        d_f = (tau * state.d_filtered + dy) / (tau + dt_s)

        u_ff = p.ff_v_per_radps * target_radps if p.feedforward else 0.0
        u_p = p.k1 * e
        u_d = -p.k2 * d_f
        u_raw = u_ff + u_p + state.integral_v + u_d
        umax = p.u_max_v
        clamped = 0
        u = u_raw
        if u > umax:
            u = umax
            clamped = 1
        elif u < -umax:
            u = -umax
            clamped = 1
        if not math.isfinite(u_raw):
            return PidState(), 0.0, LawStatus(clamped=0, finite=False, regime="invalid")

        # back-calculation: bleed the integrator by the saturation excess
        gain = dt_s / p.t_track_s
        aw = (1.0 if gain > 1.0 else gain) * (u - u_raw)  # min(gain, 1.0), written out
        integral = state.integral_v + dt_s * p.epsilon * p.k3 * e + aw
        if integral > umax:
            integral = umax
        elif integral < -umax:
            integral = -umax

        status = LawStatus(  # positional (clamped, finite, regime, values): no kwargs dict
            clamped,
            True,
            "",
            {
                "e": e,
                "u_p": u_p,
                "u_i": state.integral_v,
                "u_d": u_d,
                "u_ff": u_ff,
                "u_raw": u_raw,
            },
        )
        return PidState(integral, d_f, measured_radps, True), u, status
