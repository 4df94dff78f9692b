"""Plain kinematic tracking law (Kanayama et al. 1990): the ANTIFRAGILE ablation without the
variable-structure outer loop, and the ADAPTIVE law's last-resort fallback.

With the errors of eq. 2 (actual minus desired, desired frame):
    v_c     = v_d cos(phi_e) - k_x x_e
    omega_c = omega_d - v_d (k_y y_e + k_phi sin(phi_e))
(Kanayama's errors are desired minus actual in the *robot* frame; to first order they are
the negatives of ours, which is how the signs above come out.) Memoryless: no state. Pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from afc_embedded.control.kinematics import tracking_errors
from afc_embedded.control.types import BodyCommand, LawStatus, Measured, ReferenceSample

__all__ = ["KinematicTrackingLaw", "KinematicTrackingParams", "NoState"]


@dataclass(frozen=True, slots=True)
class KinematicTrackingParams:
    k_x: float = 2.0  # 1/s
    k_y: float = 16.0  # 1/m^2
    k_phi: float = 8.0  # 1/m (2 sqrt(k_y): critically damped heading)
    v_max_mps: float = 1.7
    omega_max_radps: float = 2.0

    def __post_init__(self) -> None:
        for name in ("k_x", "k_y", "k_phi", "v_max_mps", "omega_max_radps"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(
                    f"KinematicTrackingParams.{name} must be finite and > 0, got {value!r}"
                )


@dataclass(frozen=True, slots=True)
class NoState:
    """State of a memoryless law."""


_ZERO = BodyCommand(0.0, 0.0)


class KinematicTrackingLaw:
    """``step(state, ref, meas, dt_s) -> (state, BodyCommand, LawStatus)``."""

    __slots__ = ("params",)

    def __init__(self, params: KinematicTrackingParams | None = None) -> None:
        self.params = params if params is not None else KinematicTrackingParams()

    def initial_state(self) -> NoState:
        return NoState()

    def engage(self, body: BodyCommand) -> NoState:
        return NoState()

    def command(self, ref: ReferenceSample, meas: Measured) -> tuple[BodyCommand, int, bool]:
        p = self.params
        x_e, y_e, phi_e = tracking_errors(ref.pose, meas.pose)
        v = ref.v_mps * math.cos(phi_e) - p.k_x * x_e
        w = ref.omega_radps - ref.v_mps * (p.k_y * y_e + p.k_phi * math.sin(phi_e))
        if not (math.isfinite(v) and math.isfinite(w)):
            return _ZERO, 0, False
        clamped = 0
        if abs(v) > p.v_max_mps:
            v, clamped = math.copysign(p.v_max_mps, v), clamped + 1
        if abs(w) > p.omega_max_radps:
            w, clamped = math.copysign(p.omega_max_radps, w), clamped + 1
        return BodyCommand(v, w), clamped, True

    def step(
        self, state: NoState, ref: ReferenceSample, meas: Measured, dt_s: float
    ) -> tuple[NoState, BodyCommand, LawStatus]:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
        cmd, clamped, ok = self.command(ref, meas)
        if not ok:
            return state, cmd, LawStatus(finite=False, regime="invalid")
        return state, cmd, LawStatus(clamped=clamped, regime="kinematic")
