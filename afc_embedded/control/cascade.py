"""The two nested loops of the paper's Fig. 3 as one pure law, for every controller.

Outer loop (the law: ANTIFRAGILE, ROBUST, ADAPTIVE or RESILIENT) every ``n_outer`` control
ticks gives a body command (v, omega); the shared limits layer (``limits.py``) bounds it and
its rates; eq. 18 (``kinematics.wheel_setpoints``, geometry as arguments) turns it into
wheel-speed targets; the inner loop (a PID per wheel: singular-perturbation for ANTIFRAGILE,
conventional for the others) runs every tick and gives motor voltages. Time-scale separation
is literal here: the inner loop runs ``n_outer`` times per outer step.

Which law and which inner loop a controller name means is decided in ``registry.py``.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace
from typing import Any, NamedTuple, Protocol

from afc_embedded.control.inner_pid import PidState, SingularPerturbationPid
from afc_embedded.control.kinematics import wheel_setpoints, wheel_setpoints_for
from afc_embedded.control.limits import LimiterState, LimitsParams, clamp, limit_body
from afc_embedded.control.types import (
    BodyCommand,
    LawStatus,
    Measured,
    ReferenceSample,
    WheelGeometry,
    WheelSpeeds,
)
from afc_embedded.errors import ConfigError

__all__ = ["CascadeState", "OuterLaw", "TrackingCascade", "override"]


class OuterLaw(Protocol):
    """What the cascade needs of an outer law (pure; explicit dt)."""

    def initial_state(self) -> Any: ...

    def engage(self, body: BodyCommand) -> Any:
        """A state whose next command continues from ``body`` (bumpless live switch)."""
        ...

    def step(
        self, state: Any, ref: ReferenceSample, meas: Measured, dt_s: float
    ) -> tuple[Any, BodyCommand, LawStatus]: ...


_STILL = WheelSpeeds(0.0, 0.0)
_NO_BODY = BodyCommand(0.0, 0.0)
_NO_STATUS = LawStatus()
_NO_LIMITER = LimiterState()


class CascadeState(NamedTuple):
    """Immutable; a named tuple because one is built every control tick. The defaults are
    shared instances of immutable types."""

    outer: Any
    left: PidState
    right: PidState
    targets: WheelSpeeds = _STILL
    body: BodyCommand = _NO_BODY
    ticks: int = 0
    outer_status: LawStatus = _NO_STATUS
    limiter: LimiterState = _NO_LIMITER


class TrackingCascade:
    def __init__(
        self,
        outer: OuterLaw,
        inner: SingularPerturbationPid,
        wheel_radius_m: float,
        half_track_m: float,
        control_period_s: float,
        n_outer: int,
        limits: LimitsParams | None = None,
        max_wheel_target_radps: float = math.inf,
        plan_speed_margin: float = math.inf,
    ) -> None:
        self.outer = outer
        self.inner = inner
        self.r = wheel_radius_m
        self.b = half_track_m
        self.dt = control_period_s
        self.n_outer = n_outer
        self.outer_dt = control_period_s * n_outer
        self.limits = limits if limits is not None else LimitsParams()
        # Speed supervision: no wheel target above the configured maximum, ever.
        self.max_target = max_wheel_target_radps
        # ... and no body speed above the route's planned top speed x (1 + margin).
        self.plan_factor = 1.0 + plan_speed_margin

    def initial_state(self) -> CascadeState:
        return CascadeState(
            self.outer.initial_state(), self.inner.initial_state(), self.inner.initial_state()
        )

    def engage_from(self, s: CascadeState) -> CascadeState:
        """Take over from another cascade's state without a step in the set-points.

        The new law starts from a state that reproduces the last (limited) body command, the
        limiter keeps its last output and acceleration (so the next targets move by at most
        one period's allowed change), the wheel PIDs keep their integrators (so the voltages
        do not step either) and the outer-step phase is kept.
        """
        return CascadeState(
            self.outer.engage(s.body),
            s.left,
            s.right,
            s.targets,
            s.body,
            s.ticks,
            LawStatus(),
            s.limiter,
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
        limiter = s.limiter
        fallback = False
        if s.ticks % self.n_outer == 0:
            outer_state, request, ostatus = self.outer.step(s.outer, ref, meas, self.outer_dt)
            cap = self.plan_factor * ref.v_plan_max_mps
            if request.v_mps > cap or request.v_mps < -cap:  # NaN passes: the limiter zeroes it
                request = BodyCommand(math.copysign(cap, request.v_mps), request.omega_radps)
                ostatus = ostatus._replace(clamped=ostatus.clamped + 1)
            limiter, body, lclamped = limit_body(
                s.limiter, request, self.limits, self.outer_dt, self.r, self.b
            )
            if lclamped:
                ostatus = ostatus._replace(clamped=ostatus.clamped + lclamped)
            targets = _clamp(
                wheel_setpoints(body, self.r, self.b)
                if geometry is None
                else wheel_setpoints_for(body, geometry),
                self.max_target,
            )
            fallback = ostatus.fallback
        left, ul, sl = self.inner.step(s.left, targets.left_radps, wheels.left_radps, self.dt)
        right, ur, sr = self.inner.step(s.right, targets.right_radps, wheels.right_radps, self.dt)
        if (
            sl.clamped
            or sr.clamped
            or not (sl.finite and sr.finite)
            or fallback != ostatus.fallback
        ):
            status = LawStatus(
                clamped=ostatus.clamped + sl.clamped + sr.clamped,
                finite=ostatus.finite and sl.finite and sr.finite,
                regime=ostatus.regime,
                values=ostatus.values,
                fallback=fallback,
            )
        else:
            status = ostatus  # the same five fields: the statuses are immutable, reuse it
        new = CascadeState(outer_state, left, right, targets, body, s.ticks + 1, ostatus, limiter)
        return new, (ul, ur), status

    def hold(
        self, s: CascadeState, targets: WheelSpeeds, wheels: WheelSpeeds
    ) -> tuple[CascadeState, tuple[float, float]]:
        """Inner loop only, on given wheel targets: the quick-stop ramp of a safe stop."""
        targets = _clamp(targets, self.max_target)
        left, ul, _ = self.inner.step(s.left, targets.left_radps, wheels.left_radps, self.dt)
        right, ur, _ = self.inner.step(s.right, targets.right_radps, wheels.right_radps, self.dt)
        return s._replace(left=left, right=right, targets=targets), (ul, ur)


def _clamp(t: WheelSpeeds, lim: float) -> WheelSpeeds:
    return WheelSpeeds(clamp(t.left_radps, lim), clamp(t.right_radps, lim))


def override(cls: type[Any], values: dict[str, Any], section: str) -> Any:
    """``cls()`` with the TOML section's values; unknown keys and bad values name the section."""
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
