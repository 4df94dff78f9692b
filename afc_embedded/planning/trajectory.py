"""The reference trajectory: waypoints -> quintic path -> per-segment velocity profile -> table.

Planning (``plan``), following the ARTEMIC planner (Solea & Nunes 2006, paper ref. [27]):

1. Each pair of consecutive waypoints is joined by a quintic eta^2 segment with zero
   curvature at both ends (``spline.py``); with ``antifragile=True`` its shape parameters
   minimise the curvature variation max |dkappa/ds| instead of ARTEMIC's eta = (chord,
   chord, 0, 0).
2. A first duration per segment T0 = sqrt(2 L / a_ref), a_ref = 0.11 m/s^2 (ARTEMIC's
   constant). The chair flows through the interior waypoints at the mean speed L/T0 of the
   segment that ends there (ARTEMIC's ``v_fin(g) = L/tfin``) and is at rest at the first
   and last waypoint; acceleration is zero at every waypoint. ``stop_at_waypoints=True``
   makes every segment rest-to-rest instead.
3. Per segment, a 5-phase profile (``velocity.py``); comfort check ISO 2631 style,
   a_w = sqrt(k^2 a_T,rms^2 + k^2 a_L,rms^2), k = 1.4, a_L = v omega = kappa v^2; while
   a_w > 0.20 m/s^2, or v or |omega| exceeds its cap, stretch T by 2.5 % and refit. If a
   segment cannot be fitted (the cruise speed would go negative because its end speeds are
   too high for its length, or the stretch limit is hit), the speeds at its two waypoints
   are lowered by 20 % and the neighbours refitted.
4. The whole trajectory is tabulated on a uniform grid (<= 1 ms) and ``sample`` linearly
   interpolates it: O(1), a few microseconds.

Kinematics in each row: heading = atan2 of the path tangent, omega = kappa v,
omega' = dkappa/ds v^2 + kappa a (the time derivative of kappa v, not v omega),
dkappa/dt = dkappa/ds v.
"""

from __future__ import annotations

import itertools
import math
from array import array
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np

from afc_embedded.control.types import Pose, ReferenceSample
from afc_embedded.planning.spline import (
    Eta,
    FloatArray,
    QuinticSegment,
    antifragile_eta,
)
from afc_embedded.planning.velocity import FivePhaseProfile
from afc_embedded.planning.waypoints import (
    BUILTIN_NAMES,
    Waypoint,
    builtin_waypoints,
    load_waypoints_file,
    validate_waypoints,
)

_TWO_PI = 2.0 * math.pi


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"PlannerParams.{name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class PlannerParams:
    """Planner settings. Defaults reproduce ARTEMIC's planner on the ARTEMIC circuit."""

    # Shape search minimising max |dkappa/ds| per segment (paper-notes 2(c)(iii)). Off by
    # default so the reference matches ARTEMIC's circuit; see docs/planner.md.
    antifragile: bool = False
    # Rest-to-rest at every waypoint instead of flowing through.
    stop_at_waypoints: bool = False
    # First guess of each segment's duration: T0 = sqrt(2 L / a_ref) (ARTEMIC: 0.11).
    a_ref_mps2: float = 0.11
    # ISO 2631 style comfort limit on a_w and the horizontal-axis multiplying factor k.
    aw_limit_mps2: float = 0.20
    iso_k: float = 1.4
    # Refit with T * stretch_factor while a check fails, up to T = max_stretch * T0.
    stretch_factor: float = 1.025
    max_stretch: float = 50.0
    # Caps: the chair's top speed and a comfortable turn rate.
    v_max_mps: float = 1.7
    omega_max_radps: float = 1.0
    # Grid of the sample table and of the comfort check's rms.
    table_dt_s: float = 0.001
    comfort_dt_s: float = 0.005

    def __post_init__(self) -> None:
        for name in (
            "a_ref_mps2",
            "aw_limit_mps2",
            "iso_k",
            "max_stretch",
            "v_max_mps",
            "omega_max_radps",
            "table_dt_s",
            "comfort_dt_s",
        ):
            _positive(name, getattr(self, name))
        if not (math.isfinite(self.stretch_factor) and self.stretch_factor > 1.0):
            raise ValueError(f"PlannerParams.stretch_factor must be > 1, got {self.stretch_factor}")


class PlanningError(ValueError):
    """The waypoints admit no trajectory within the planner's limits."""


@dataclass(frozen=True, slots=True)
class SegmentReport:
    """What the planner decided for one segment, and the resulting figures."""

    index: int
    start: Waypoint
    end: Waypoint
    eta: Eta
    length_m: float
    t_start_s: float
    duration_s: float
    initial_duration_s: float
    stretches: int
    v_start_mps: float
    v_end_mps: float
    v_cruise_mps: float
    a_max_mps2: float
    jerk_max_mps3: float
    a_t_rms_mps2: float
    a_l_rms_mps2: float
    a_w_mps2: float
    omega_max_radps: float
    kappa_max_1pm: float
    dkappa_ds_max_1pm2: float
    end_dkappa_ds_max_1pm2: float


class TrajectoryArrays(NamedTuple):
    """The whole sampled table, one numpy array per quantity (SI; phi wrapped to (-pi, pi])."""

    t: FloatArray
    x: FloatArray
    y: FloatArray
    phi: FloatArray
    v: FloatArray
    omega: FloatArray
    a: FloatArray
    alpha: FloatArray
    kappa: FloatArray
    dkappa: FloatArray  # dkappa/dt, 1/(m s)


@dataclass(frozen=True, slots=True)
class _Comfort:
    a_t_rms: float
    a_l_rms: float
    a_w: float
    omega_max: float


@dataclass(frozen=True, slots=True)
class _Fit:
    profile: FivePhaseProfile
    comfort: _Comfort
    stretches: int


def _comfort(seg: QuinticSegment, prof: FivePhaseProfile, p: PlannerParams) -> _Comfort:
    n = max(51, math.ceil(prof.duration_s / p.comfort_dt_s) + 1)
    t = np.linspace(0.0, prof.duration_s, n)
    s, v, a = prof.evaluate(t)
    kappa = seg.kappa_at_arclength(s)
    a_l = kappa * v * v  # lateral acceleration v * omega
    a_t_rms = float(np.sqrt(np.mean(a * a)))
    a_l_rms = float(np.sqrt(np.mean(a_l * a_l)))
    a_w = math.hypot(p.iso_k * a_t_rms, p.iso_k * a_l_rms)
    return _Comfort(a_t_rms, a_l_rms, a_w, float(np.abs(kappa * v).max()))


def _initial_duration(length_m: float, p: PlannerParams) -> float:
    return math.sqrt(2.0 * length_m / p.a_ref_mps2)


def _fit_segment(
    seg: QuinticSegment, v_start: float, v_end: float, p: PlannerParams
) -> _Fit | None:
    """Stretch the segment's duration until comfort and caps hold; None if impossible."""
    t0 = _initial_duration(seg.length_m, p)
    duration = t0
    stretches = 0
    while True:
        prof = FivePhaseProfile(seg.length_m, duration, v_start, v_end)
        if not prof.feasible:
            return None  # stretching only lowers the cruise speed further
        c = _comfort(seg, prof, p)
        if (
            c.a_w <= p.aw_limit_mps2
            and prof.v_max_mps <= p.v_max_mps
            and c.omega_max <= p.omega_max_radps
        ):
            return _Fit(prof, c, stretches)
        if duration > p.max_stretch * t0:
            return None
        duration *= p.stretch_factor
        stretches += 1


def _segments(points: Sequence[Waypoint], p: PlannerParams) -> list[QuinticSegment]:
    segs = []
    for a, b in itertools.pairwise(points):
        seg = QuinticSegment(a, b)
        if p.antifragile:
            cand = QuinticSegment(a, b, antifragile_eta(a, b))
            # The search scores on a coarser grid; keep it only if it is better on the fine one.
            if cand.merit.dkappa_ds_max_1pm2 < seg.merit.dkappa_ds_max_1pm2:
                seg = cand
        segs.append(seg)
    return segs


def _fit_all(segs: Sequence[QuinticSegment], p: PlannerParams) -> tuple[list[_Fit], list[float]]:
    n = len(segs)
    v_wp = [0.0] * (n + 1)
    if not p.stop_at_waypoints:
        for g in range(n - 1):
            seg = segs[g]
            v_wp[g + 1] = min(seg.length_m / _initial_duration(seg.length_m, p), p.v_max_mps)
    fits: list[_Fit | None] = [None] * n
    pending = set(range(n))
    for _ in range(1000):
        for g in sorted(pending):
            fits[g] = _fit_segment(segs[g], v_wp[g], v_wp[g + 1], p)
        bad = sorted(g for g in pending if fits[g] is None)
        if not bad:
            break
        pending = set()
        for g in bad:
            if v_wp[g] == 0.0 and v_wp[g + 1] == 0.0:
                raise PlanningError(
                    f"segment {g} ({segs[g].a} -> {segs[g].b}) cannot meet the comfort limit "
                    f"{p.aw_limit_mps2} m/s^2 and caps v <= {p.v_max_mps} m/s, "
                    f"|omega| <= {p.omega_max_radps} rad/s even from rest to rest"
                )
            for w in (g, g + 1):
                if v_wp[w] > 0.0:
                    v_wp[w] = v_wp[w] * 0.8 if v_wp[w] > 1e-3 else 0.0
                    pending.update(k for k in (w - 1, w) if 0 <= k < n)
    else:  # pragma: no cover - each pass lowers a speed by 20 %, so this cannot run out
        raise PlanningError("velocity planning did not converge")
    done = [f for f in fits if f is not None]
    assert len(done) == n
    return done, v_wp


# Interpolated columns of the flat table, in this order.
_NCOL = 9  # x, y, phi (unwrapped), v, omega, a, alpha, kappa, dkappa/dt


class Trajectory:
    """A planned reference: sample it at any time, or take the whole table.

    Immutable once built. ``sample`` is O(1): linear interpolation in a table of at most
    ``PlannerParams.table_dt_s`` spacing.
    """

    def __init__(
        self,
        waypoints: Iterable[Waypoint],
        params: PlannerParams | None = None,
        name: str = "waypoints",
    ) -> None:
        p = PlannerParams() if params is None else params
        pts = validate_waypoints(waypoints)
        self.name = name
        self.params = p
        self.waypoints: tuple[Waypoint, ...] = pts
        segs = _segments(pts, p)
        fits, _ = _fit_all(segs, p)
        self._build_table(segs, fits, p)

    # -- construction helpers ---------------------------------------------------------------

    @classmethod
    def from_waypoints(
        cls, waypoints: Iterable[Waypoint | tuple[float, float, float]],
        params: PlannerParams | None = None, name: str = "waypoints",
    ) -> Trajectory:  # fmt: skip
        pts = [w if isinstance(w, Waypoint) else Waypoint(*map(float, w)) for w in waypoints]
        return cls(pts, params, name)

    @classmethod
    def builtin(
        cls, name: str, scale: float = 1.0, params: PlannerParams | None = None
    ) -> Trajectory:
        return builtin(name, scale, params)

    @classmethod
    def from_waypoints_file(
        cls, path: str | Path, params: PlannerParams | None = None
    ) -> Trajectory:
        return from_waypoints_file(path, params)

    def _build_table(
        self, segs: Sequence[QuinticSegment], fits: Sequence[_Fit], p: PlannerParams
    ) -> None:
        durations = np.array([f.profile.duration_s for f in fits])
        bounds = np.concatenate([[0.0], np.cumsum(durations)])
        total = float(bounds[-1])
        n_rows = math.ceil(total / p.table_dt_s - 1e-9) + 1
        t = np.linspace(0.0, total, n_rows)
        seg_of = np.clip(np.searchsorted(bounds, t, side="right") - 1, 0, len(segs) - 1)
        cols = np.empty((n_rows, _NCOL))
        s_base = 0.0
        for g, (seg, fit) in enumerate(zip(segs, fits, strict=True)):
            rows = seg_of == g
            s, v, a = fit.profile.evaluate(t[rows] - bounds[g])
            geo = seg.at_arclength(s)
            cols[rows, 0] = geo.x
            cols[rows, 1] = geo.y
            cols[rows, 2] = geo.heading
            cols[rows, 3] = v
            cols[rows, 4] = geo.kappa * v
            cols[rows, 5] = a
            cols[rows, 6] = geo.dkappa_ds * v * v + geo.kappa * a
            cols[rows, 7] = geo.kappa
            cols[rows, 8] = geo.dkappa_ds * v
            s_base += seg.length_m
        cols[:, 2] = np.unwrap(cols[:, 2])
        # Rest at both ends exactly (the profile gives 0 up to rounding).
        for r in (0, n_rows - 1):
            cols[r, 3:7] = 0.0
            cols[r, 8] = 0.0
        self._t = t
        self._cols = cols
        self._v_plan_max = float(np.abs(cols[:, 3]).max())  # carried by every sample
        self._flat = array("d", cols.ravel().tolist())
        self._inv_dt = (n_rows - 1) / total
        self._last = n_rows - 2
        self.duration_s = total
        self.length_m = float(s_base)
        self.table_dt_s = total / (n_rows - 1)
        self.waypoint_times_s: tuple[float, ...] = tuple(float(b) for b in bounds)
        first, last = self.waypoints[0], self.waypoints[-1]
        self.start_pose = Pose(first.x_m, first.y_m, _wrap(first.theta_rad))
        self.end_pose = Pose(last.x_m, last.y_m, _wrap(last.theta_rad))
        self.segments: tuple[SegmentReport, ...] = tuple(
            SegmentReport(
                index=g,
                start=seg.a,
                end=seg.b,
                eta=seg.eta,
                length_m=seg.length_m,
                t_start_s=float(bounds[g]),
                duration_s=fit.profile.duration_s,
                initial_duration_s=_initial_duration(seg.length_m, p),
                stretches=fit.stretches,
                v_start_mps=fit.profile.v_start_mps,
                v_end_mps=fit.profile.v_end_mps,
                v_cruise_mps=fit.profile.v_cruise_mps,
                a_max_mps2=fit.profile.a_max_mps2,
                jerk_max_mps3=max(abs(fit.profile.jerk_up_mps3), abs(fit.profile.jerk_down_mps3)),
                a_t_rms_mps2=fit.comfort.a_t_rms,
                a_l_rms_mps2=fit.comfort.a_l_rms,
                a_w_mps2=fit.comfort.a_w,
                omega_max_radps=fit.comfort.omega_max,
                kappa_max_1pm=seg.merit.kappa_max_1pm,
                dkappa_ds_max_1pm2=seg.merit.dkappa_ds_max_1pm2,
                end_dkappa_ds_max_1pm2=seg.merit.end_dkappa_ds_max_1pm2,
            )
            for g, (seg, fit) in enumerate(zip(segs, fits, strict=True))
        )

    # -- queries ----------------------------------------------------------------------------

    def sample(self, t_s: float) -> ReferenceSample:
        """The reference at ``t_s``: before 0 the start at rest, after the end the end at rest."""
        if t_s > 0.0:
            if t_s < self.duration_s:
                f = t_s * self._inv_dt
                i = int(f)
                i = min(i, self._last)  # rounding at the very end
                w = f - i
                d = self._flat
                b = i * _NCOL
                n = b + _NCOL
                phi = math.remainder(d[b + 2] + w * (d[n + 2] - d[b + 2]), _TWO_PI)
                if phi == -math.pi:
                    phi = math.pi
                return ReferenceSample(
                    t_s,
                    d[b] + w * (d[n] - d[b]),
                    d[b + 1] + w * (d[n + 1] - d[b + 1]),
                    phi,
                    d[b + 3] + w * (d[n + 3] - d[b + 3]),
                    d[b + 4] + w * (d[n + 4] - d[b + 4]),
                    d[b + 5] + w * (d[n + 5] - d[b + 5]),
                    d[b + 6] + w * (d[n + 6] - d[b + 6]),
                    d[b + 7] + w * (d[n + 7] - d[b + 7]),
                    d[b + 8] + w * (d[n + 8] - d[b + 8]),
                    self._v_plan_max,
                )
            e = self.end_pose
            return ReferenceSample(
                t_s, e.x_m, e.y_m, e.phi_rad, 0.0, 0.0, v_plan_max_mps=self._v_plan_max
            )
        if math.isnan(t_s):
            raise ValueError("Trajectory.sample: t_s is NaN")
        s0 = self.start_pose
        return ReferenceSample(
            t_s, s0.x_m, s0.y_m, s0.phi_rad, 0.0, 0.0, v_plan_max_mps=self._v_plan_max
        )

    def as_arrays(self) -> TrajectoryArrays:
        """Copies of the whole table (t and the nine quantities), for plotting and analysis."""
        c = self._cols
        phi = np.remainder(c[:, 2] + math.pi, _TWO_PI) - math.pi
        phi[phi == -math.pi] = math.pi
        return TrajectoryArrays(
            self._t.copy(), c[:, 0].copy(), c[:, 1].copy(), phi, c[:, 3].copy(),
            c[:, 4].copy(), c[:, 5].copy(), c[:, 6].copy(), c[:, 7].copy(), c[:, 8].copy(),
        )  # fmt: skip

    @property
    def v_max_mps(self) -> float:
        return float(self._cols[:, 3].max())

    @property
    def omega_max_radps(self) -> float:
        return float(np.abs(self._cols[:, 4]).max())

    @property
    def a_w_max_mps2(self) -> float:
        """The largest per-segment comfort figure a_w."""
        return max(s.a_w_mps2 for s in self.segments)

    def __repr__(self) -> str:
        return (
            f"Trajectory({self.name!r}, {len(self.waypoints)} waypoints, "
            f"{self.length_m:.2f} m, {self.duration_s:.2f} s)"
        )


def _wrap(angle: float) -> float:
    out = math.remainder(angle, _TWO_PI)
    return math.pi if out == -math.pi else out


@lru_cache(maxsize=16)
def _builtin_cached(name: str, scale: float, params: PlannerParams) -> Trajectory:
    label = name if scale == 1.0 else f"{name} x{scale:g}"
    return Trajectory(builtin_waypoints(name, scale), params, label)


def builtin(name: str, scale: float = 1.0, params: PlannerParams | None = None) -> Trajectory:
    """A built-in circuit (one of ``BUILTIN_NAMES``), positions multiplied by ``scale``.

    Trajectories are immutable, so repeated calls with the same arguments share one.
    """
    return _builtin_cached(name, float(scale), PlannerParams() if params is None else params)


def from_waypoints_file(path: str | Path, params: PlannerParams | None = None) -> Trajectory:
    """Plan through the waypoints of a CSV or TOML file (see ``load_waypoints_file``)."""
    return Trajectory(load_waypoints_file(path), params, Path(path).name)


__all__ = [
    "BUILTIN_NAMES",
    "PlannerParams",
    "PlanningError",
    "SegmentReport",
    "Trajectory",
    "TrajectoryArrays",
    "builtin",
    "from_waypoints_file",
]
