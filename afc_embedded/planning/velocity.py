"""The 5-phase, jerk-limited velocity profile of one segment (Solea & Nunes 2006; ARTEMIC).

Over a segment of length L and duration T the speed goes from v_start to v_end through
five phases of equal length tau = T/5 (ARTEMIC ``algorith_velo_fin.m``: t1 = t2 = t4 =
t5 = T/5, t3 the rest):

1. jerk +J1 (acceleration rises from 0),   2. jerk -J1 (acceleration back to 0),
3. cruise at v_c,                            4. jerk +J2,   5. jerk -J2,

with J1 = (v_c - v_start)/tau^2, J2 = (v_end - v_c)/tau^2 (signed: phases 4-5 decelerate
when v_end < v_c). Acceleration is zero at both ends of the segment, so speed and
acceleration are continuous across segment joins whatever the neighbours do; the jerk is
piecewise constant. The distance covered is tau (v_start + 3 v_c + v_end), which fixes
v_c in closed form (ARTEMIC searched for it by trial and error, ``vitee_1.m``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from afc_embedded.planning.spline import FloatArray


@dataclass(frozen=True, slots=True)
class FivePhaseProfile:
    """Speed along one segment as a function of the time since the segment began."""

    length_m: float
    duration_s: float
    v_start_mps: float
    v_end_mps: float

    @property
    def tau_s(self) -> float:
        return self.duration_s / 5.0

    @property
    def v_cruise_mps(self) -> float:
        return (self.length_m / self.tau_s - self.v_start_mps - self.v_end_mps) / 3.0

    @property
    def jerk_up_mps3(self) -> float:
        return (self.v_cruise_mps - self.v_start_mps) / self.tau_s**2

    @property
    def jerk_down_mps3(self) -> float:
        return (self.v_end_mps - self.v_cruise_mps) / self.tau_s**2

    @property
    def feasible(self) -> bool:
        """The speed never goes negative (it is monotone within each ramp)."""
        return self.v_cruise_mps >= 0.0

    @property
    def v_max_mps(self) -> float:
        return max(self.v_start_mps, self.v_cruise_mps, self.v_end_mps)

    @property
    def a_max_mps2(self) -> float:
        """Peak |acceleration|: reached at the end of phases 1 and 4."""
        return max(abs(self.jerk_up_mps3), abs(self.jerk_down_mps3)) * self.tau_s

    def evaluate(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Distance along the segment, speed, acceleration at times ``t_s`` in [0, T]."""
        tau = self.tau_s
        t = np.clip(t_s, 0.0, self.duration_s)
        phase = np.minimum((t / tau).astype(np.int64), 4)
        tl = t - phase * tau  # time since the phase began
        vi, vc = self.v_start_mps, self.v_cruise_mps
        j1, j2 = self.jerk_up_mps3, self.jerk_down_mps3
        # Speed and distance at the start of each phase.
        v0 = np.array([vi, vi + 0.5 * j1 * tau**2, vc, vc, vc + 0.5 * j2 * tau**2])
        d0 = np.array(
            [
                0.0,
                vi * tau + j1 * tau**3 / 6.0,
                (vi + vc) * tau,
                (vi + 2.0 * vc) * tau,
                (vi + 3.0 * vc) * tau + j2 * tau**3 / 6.0,
            ]
        )
        # Jerk in the phase and acceleration at its start.
        jk = np.array([j1, -j1, 0.0, j2, -j2])
        a0 = np.array([0.0, j1 * tau, 0.0, 0.0, j2 * tau])
        jp, ap, vp, dp = jk[phase], a0[phase], v0[phase], d0[phase]
        a = ap + jp * tl
        v = vp + ap * tl + 0.5 * jp * tl**2
        s = dp + vp * tl + 0.5 * ap * tl**2 + jp * tl**3 / 6.0
        return s, v, a
