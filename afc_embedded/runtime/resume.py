"""Where the reference starts when the chair is armed, and how fast its clock runs (pure).

Armed at the trajectory's start, the reference runs from t = 0 at full rate (the trajectory
itself starts at rest). Armed anywhere else (re-armed mid-route after a stop, or put down
away from the start), the reference does **not** restart at the start: that would make the
tracking law chase a point metres behind the chair. Instead it **resumes at the nearest
point of the reference ahead of the chair**, and its clock rate ramps from 0 to 1 so that
the resumed reference starts at rest and accelerates at most ``resume_accel_mps2`` (the
planner's comfort limit):

    rate(e) = min(1, e / T_r),  T_r = v(tau0) / a,   tau(e) = tau0 + integral of rate

The reference sample at tau is scaled accordingly (v and omega by rate, accelerations by
rate^2 plus the rate's own change), so its speed never exceeds the planned maximum.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np

from afc_embedded.control.types import Pose, ReferenceSample
from afc_embedded.planning import Trajectory

# Closer than this to the start pose (and facing its way), the run starts from the start.
AT_START_M = 0.05


@dataclass(frozen=True, slots=True)
class ReferenceClock:
    tau0_s: float  # reference time at arming
    ramp_s: float  # time for the clock rate to reach 1 (0: full rate at once)

    # max()/min() written out (NaN included): tau and rate run every tick, and a builtin
    # call costs about four times the comparison.
    def tau(self, elapsed_s: float) -> float:
        e = elapsed_s if elapsed_s > 0.0 else 0.0
        if self.ramp_s <= 0.0:
            return self.tau0_s + e
        if e < self.ramp_s:
            return self.tau0_s + 0.5 * e * e / self.ramp_s
        return self.tau0_s + 0.5 * self.ramp_s + (e - self.ramp_s)

    def rate(self, elapsed_s: float) -> float:
        if self.ramp_s <= 0.0:
            return 1.0
        k = (elapsed_s if elapsed_s > 0.0 else 0.0) / self.ramp_s
        return k if k < 1.0 else 1.0

    def sample(self, traj: Trajectory, elapsed_s: float) -> ReferenceSample:
        ref = traj.sample(self.tau(elapsed_s))
        k = self.rate(elapsed_s)
        if k >= 1.0:
            return ref
        dk = 1.0 / self.ramp_s
        return ref._replace(
            v_mps=k * ref.v_mps,
            omega_radps=k * ref.omega_radps,
            a_mps2=k * k * ref.a_mps2 + dk * ref.v_mps,
            alpha_radps2=k * k * ref.alpha_radps2 + dk * ref.omega_radps,
            dkappa_dt_1pms=k * ref.dkappa_dt_1pms,
        )


def resume_clock(traj: Trajectory, pose: Pose, accel_mps2: float) -> ReferenceClock:
    """The reference clock for arming at ``pose``: the start, or the nearest point ahead."""
    s0 = traj.start_pose
    if math.hypot(pose.x_m - s0.x_m, pose.y_m - s0.y_m) < AT_START_M and (
        math.cos(pose.phi_rad - s0.phi_rad) > 0.0
    ):
        return ReferenceClock(0.0, 0.0)
    tau0 = nearest_ahead(traj, pose)
    v = abs(traj.sample(tau0).v_mps)
    return ReferenceClock(tau0, max(v / accel_mps2, 1e-3))


@dataclass(frozen=True, slots=True)
class SearchTable:
    """The reference table ``nearest_ahead`` searches: times, positions and the heading's
    cosine and sine, computed once per trajectory (ARTEMIC's table has 64 thousand rows:
    copying and taking the trigonometry of it on every re-arm cost 5-10 ms on a PC, which
    is the arming tick's whole period, and 10-20 times that on a slow board)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    cos_phi: np.ndarray
    sin_phi: np.ndarray


_TABLES: weakref.WeakKeyDictionary[Trajectory, SearchTable] = weakref.WeakKeyDictionary()


def search_table(traj: Trajectory) -> SearchTable:
    """``traj``'s search table (built on first use; call it when the trajectory is loaded,
    so that no control tick pays for it)."""
    tab = _TABLES.get(traj)
    if tab is None:
        arr = traj.as_arrays()
        tab = SearchTable(arr.t, arr.x, arr.y, np.cos(arr.phi), np.sin(arr.phi))
        _TABLES[traj] = tab
    return tab


def nearest_ahead(traj: Trajectory, pose: Pose) -> float:
    """Reference time of the point nearest to ``pose`` among those facing the chair's way,
    moved forward until the point is not behind the chair (along the reference heading)."""
    tab = search_table(traj)
    dx = tab.x - pose.x_m
    dy = tab.y - pose.y_m
    d2 = dx * dx + dy * dy
    # Points whose heading is within 90 degrees of the chair's: the chair can join them
    # without turning round (else any point: the nearest overall). cos(phi - phi_chair) by
    # the angle-difference identity, on the table's stored cosines and sines.
    facing = tab.cos_phi * math.cos(pose.phi_rad) + tab.sin_phi * math.sin(pose.phi_rad) > 0.0
    cand = np.where(facing, d2, np.inf) if facing.any() else d2
    i = int(np.argmin(cand))
    # Ahead: the reference point's position relative to the chair, along its heading, >= 0:
    # the first such point from i on (the last point if none is).
    along = dx[i:] * tab.cos_phi[i:] + dy[i:] * tab.sin_phi[i:]
    ahead = np.flatnonzero(along >= 0.0)
    n = len(tab.t)
    i = i + int(ahead[0]) if ahead.size else n - 1
    return float(tab.t[i])
