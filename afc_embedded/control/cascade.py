"""The two nested loops of the paper's Fig. 3 as one pure law.

Outer loop (kinematic, eqs. 9-15) every ``n_outer`` control ticks gives (v_c, omega_c);
eq. 18 turns that into wheel-speed targets; the inner loop (a singular-perturbation PID per
wheel, eqs. 6-7) runs every tick and gives motor voltages. Time-scale separation is literal
here: the inner loop runs ``n_outer`` times per outer step.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

from afc_embedded.config import ControllerConfig
from afc_embedded.control.antifragile import (
    AntifragileOuterLoop,
    AntifragileParams,
    AntifragileState,
)
from afc_embedded.control.inner_pid import (
    PidState,
    SingularPerturbationPid,
    SingularPerturbationPidParams,
)
from afc_embedded.control.kinematics import wheel_setpoints, wheel_setpoints_for
from afc_embedded.control.types import (
    BodyCommand,
    LawStatus,
    Measured,
    ReferenceSample,
    WheelGeometry,
    WheelSpeeds,
)
from afc_embedded.errors import ConfigError


@dataclass(frozen=True, slots=True)
class CascadeState:
    outer: AntifragileState
    left: PidState
    right: PidState
    targets: WheelSpeeds = field(default_factory=lambda: WheelSpeeds(0.0, 0.0))
    body: BodyCommand = field(default_factory=lambda: BodyCommand(0.0, 0.0))
    ticks: int = 0
    outer_status: LawStatus = field(default_factory=LawStatus)


class TrackingCascade:
    def __init__(
        self,
        outer: AntifragileOuterLoop,
        inner: SingularPerturbationPid,
        wheel_radius_m: float,
        half_track_m: float,
        control_period_s: float,
        n_outer: int,
    ) -> None:
        self.outer = outer
        self.inner = inner
        self.r = wheel_radius_m
        self.b = half_track_m
        self.dt = control_period_s
        self.n_outer = n_outer
        self.outer_dt = control_period_s * n_outer

    def initial_state(self) -> CascadeState:
        return CascadeState(
            self.outer.initial_state(), self.inner.initial_state(), self.inner.initial_state()
        )

    def step(
        self,
        s: CascadeState,
        ref: ReferenceSample,
        meas: Measured,
        wheels: WheelSpeeds,
        geometry: WheelGeometry | None = None,
    ) -> tuple[CascadeState, tuple[float, float], LawStatus]:
        """``geometry``: the estimated wheel radii and track for eq. 18 (fault
        compensation); None uses the nominal ones."""
        outer_state, targets, body, ostatus = s.outer, s.targets, s.body, s.outer_status
        if s.ticks % self.n_outer == 0:
            outer_state, body, ostatus = self.outer.step(s.outer, ref, meas, self.outer_dt)
            targets = (
                wheel_setpoints(body, self.r, self.b)
                if geometry is None
                else wheel_setpoints_for(body, geometry)
            )
        left, ul, sl = self.inner.step(s.left, targets.left_radps, wheels.left_radps, self.dt)
        right, ur, sr = self.inner.step(s.right, targets.right_radps, wheels.right_radps, self.dt)
        status = LawStatus(
            clamped=ostatus.clamped + sl.clamped + sr.clamped,
            finite=ostatus.finite and sl.finite and sr.finite,
            regime=ostatus.regime,
            values=ostatus.values,
        )
        new = CascadeState(outer_state, left, right, targets, body, s.ticks + 1, ostatus)
        return new, (ul, ur), status

    def hold(
        self, s: CascadeState, targets: WheelSpeeds, wheels: WheelSpeeds
    ) -> tuple[CascadeState, tuple[float, float]]:
        """Inner loop only, on given wheel targets: the quick-stop ramp of a safe stop."""
        left, ul, _ = self.inner.step(s.left, targets.left_radps, wheels.left_radps, self.dt)
        right, ur, _ = self.inner.step(s.right, targets.right_radps, wheels.right_radps, self.dt)
        return replace(s, left=left, right=right, targets=targets), (ul, ur)


def _override(cls: type[Any], values: dict[str, Any], section: str) -> Any:
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(
            f"[{section}]: unknown key(s) {', '.join(unknown)}; expected {', '.join(sorted(known))}"
        )
    try:
        return replace(cls(), **values)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"[{section}]: {e}") from None


def build_cascade(cfg: ControllerConfig) -> TrackingCascade:
    outer_params = _override(AntifragileParams, dict(cfg.antifragile), "antifragile")
    pid_params = _override(SingularPerturbationPidParams, dict(cfg.inner_pid), "inner_pid")
    n_outer = round(cfg.rates.outer_period_s / cfg.rates.control_period_s)
    return TrackingCascade(
        AntifragileOuterLoop(outer_params),
        SingularPerturbationPid(pid_params),
        cfg.geometry.wheel_radius_m,
        cfg.geometry.half_track_m,
        cfg.rates.control_period_s,
        n_outer,
    )
