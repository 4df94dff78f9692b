"""Conventionally tuned PID per wheel: the inner loop of ROBUST, ADAPTIVE and RESILIENT, and
of the ANTIFRAGILE ablation without the singular-perturbation PID.

Same discrete structure as ``inner_pid.py`` (P on the error, filtered D on the measurement,
back-calculation anti-windup, output clamp), so the comparison differs only in the tuning:
here the integral gain is an ordinary one, chosen by IMC (lambda) tuning on the first-order
wheel model K/(tau s + 1) (docs/controllers/pid.md): kp = tau/(K lambda), ki = kp/tau, with
K = 0.26 rad/s per V, tau = 0.10 s for the nominal chair and lambda = 0.05 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from afc_embedded.control.inner_pid import SingularPerturbationPid, SingularPerturbationPidParams

__all__ = ["ConventionalPidParams", "conventional_pid"]


@dataclass(frozen=True, slots=True)
class ConventionalPidParams:
    """kp in V per rad/s, ki in V per rad, kd in V per rad/s^2."""

    kp: float = 7.5
    ki: float = 75.0
    kd: float = 0.0
    derivative_tau_s: float = 0.02
    t_track_s: float = 0.05
    u_max_v: float = 24.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "derivative_tau_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(
                    f"ConventionalPidParams.{name} must be finite and >= 0, got {value!r}"
                )
        for name in ("t_track_s", "u_max_v"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(
                    f"ConventionalPidParams.{name} must be finite and > 0, got {value!r}"
                )


def conventional_pid(p: ConventionalPidParams) -> SingularPerturbationPid:
    """The PID with ordinary gains: epsilon = 1, so the integral gain is ki itself."""
    return SingularPerturbationPid(
        SingularPerturbationPidParams(
            k1=p.kp,
            k2=p.kd,
            k3=p.ki,
            epsilon=1.0,
            derivative_tau_s=p.derivative_tau_s,
            t_track_s=p.t_track_s,
            u_max_v=p.u_max_v,
        )
    )
