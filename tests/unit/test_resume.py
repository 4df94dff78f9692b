"""Resuming the reference away from its start: the nearest point ahead, at a ramped rate."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from afc_embedded.control.types import Pose
from afc_embedded.planning import builtin
from afc_embedded.runtime.resume import ReferenceClock, nearest_ahead, resume_clock

TRAJ = builtin("artemic")


def test_at_the_start_the_reference_runs_from_zero_at_full_rate() -> None:
    c = resume_clock(TRAJ, TRAJ.start_pose, 0.2)
    assert c == ReferenceClock(0.0, 0.0)
    assert c.tau(1.5) == 1.5 and c.rate(0.0) == 1.0


@pytest.mark.parametrize("t_on", [5.0, 21.3, 37.0, 50.0])
def test_on_the_path_it_resumes_where_the_chair_is(t_on: float) -> None:
    ref = TRAJ.sample(t_on)
    tau0 = nearest_ahead(TRAJ, ref.pose)
    assert abs(tau0 - t_on) < 0.05


def test_a_point_behind_the_chair_is_skipped() -> None:
    ref = TRAJ.sample(20.0)
    # 5 cm ahead of the reference point, along its heading: the resume point is ahead.
    pose = Pose(ref.x_m + 0.05 * math.cos(ref.phi_rad), ref.y_m + 0.05 * math.sin(ref.phi_rad),
                ref.phi_rad)  # fmt: skip
    tau0 = nearest_ahead(TRAJ, pose)
    p = TRAJ.sample(tau0)
    along = (p.x_m - pose.x_m) * math.cos(p.phi_rad) + (p.y_m - pose.y_m) * math.sin(p.phi_rad)
    assert along >= 0.0 and tau0 > 20.0


def test_a_point_facing_the_other_way_is_not_chosen() -> None:
    ref = TRAJ.sample(20.0)
    turned = Pose(ref.x_m, ref.y_m, ref.phi_rad + math.pi)
    tau0 = nearest_ahead(TRAJ, turned)
    assert math.cos(TRAJ.sample(tau0).phi_rad - turned.phi_rad) > 0.0


def test_the_resumed_reference_starts_at_rest_and_accelerates_at_0_2() -> None:
    ref = TRAJ.sample(20.0)
    c = resume_clock(TRAJ, ref.pose, 0.2)
    assert c.tau0_s == pytest.approx(20.0, abs=0.05)
    v = TRAJ.sample(c.tau0_s).v_mps
    assert c.ramp_s == pytest.approx(v / 0.2)
    s0 = c.sample(TRAJ, 0.0)
    assert s0.v_mps == 0.0 and s0.omega_radps == 0.0
    dt = 0.01
    speeds = [c.sample(TRAJ, k * dt).v_mps for k in range(int(2 * c.ramp_s / dt))]
    accel = max(abs(b - a) / dt for a, b in itertools.pairwise(speeds))
    assert accel <= 0.2 * 1.05  # the comfort limit, with the path's own speed changes
    assert max(speeds) <= TRAJ.v_max_mps + 1e-9


def test_clock_tau_is_continuous_and_then_runs_at_rate_one() -> None:
    c = ReferenceClock(10.0, 2.0)
    assert c.tau(0.0) == 10.0
    assert c.tau(1.0) == pytest.approx(10.25)
    assert c.tau(2.0) == pytest.approx(11.0)
    assert c.tau(3.0) == pytest.approx(12.0)
    assert c.rate(1.0) == 0.5 and c.rate(5.0) == 1.0
    assert c.rate(3.0) == 1.0 and c.rate(2.0) == 1.0  # never above 1, from the ramp's end on
    assert c.tau(-1.0) == 10.0


def _first_ahead(pose: Pose, i0: int) -> float:
    """Brute force: from sample i0 on, the first point not behind the chair."""
    arr = TRAJ.as_arrays()
    for i in range(i0, len(arr.t)):
        along = (arr.x[i] - pose.x_m) * math.cos(arr.phi[i]) + (arr.y[i] - pose.y_m) * math.sin(
            arr.phi[i]
        )
        if along >= 0.0:
            return float(arr.t[i])
    return float(arr.t[-1])


@pytest.mark.parametrize("t_on", [15.0, 30.0, 60.0])
def test_ahead_along_a_steep_heading(t_on: float) -> None:
    """Headings near +-90 degrees (sin dominates): 4 cm ahead of the reference point."""
    ref = TRAJ.sample(t_on)
    pose = Pose(ref.x_m + 0.04 * math.cos(ref.phi_rad), ref.y_m + 0.04 * math.sin(ref.phi_rad),
                ref.phi_rad)  # fmt: skip
    tau0 = nearest_ahead(TRAJ, pose)
    arr = TRAJ.as_arrays()
    d2 = (arr.x - pose.x_m) ** 2 + (arr.y - pose.y_m) ** 2
    facing = np.cos(arr.phi - pose.phi_rad) > 0.0
    i0 = int(np.argmin(np.where(facing, d2, np.inf)))
    assert tau0 == _first_ahead(pose, i0)
    p = TRAJ.sample(tau0)
    assert math.hypot(p.x_m - pose.x_m, p.y_m - pose.y_m) < 0.1


def test_beyond_the_end_resumes_at_the_last_point() -> None:
    e = TRAJ.end_pose
    pose = Pose(e.x_m + 1.0 * math.cos(e.phi_rad), e.y_m + 1.0 * math.sin(e.phi_rad), e.phi_rad)
    assert nearest_ahead(TRAJ, pose) == float(TRAJ.as_arrays().t[-1])


def test_resumed_sample_rates_are_the_time_derivatives() -> None:
    """During the rate ramp, a and alpha of the scaled reference are d/dt of its v and
    omega (finite differences), and dkappa/dt is scaled by the rate."""
    c = ReferenceClock(20.0, 1.5)
    h = 1e-4
    for e in (0.3, 0.75, 1.2):
        s0, s1, s2 = (c.sample(TRAJ, e + d) for d in (-h, 0.0, h))
        assert s1.a_mps2 == pytest.approx((s2.v_mps - s0.v_mps) / (2 * h), abs=2e-3)
        assert s1.alpha_radps2 == pytest.approx(
            (s2.omega_radps - s0.omega_radps) / (2 * h), abs=2e-3
        )
        base = TRAJ.sample(c.tau(e))
        assert s1.dkappa_dt_1pms == pytest.approx(c.rate(e) * base.dkappa_dt_1pms)
        assert s1.kappa_1pm == base.kappa_1pm


def test_at_start_means_near_the_start_pose_and_facing_its_way() -> None:
    from afc_embedded.planning import Trajectory

    # A straight route that starts away from the origin, heading north-east.
    line = Trajectory.from_waypoints([(2.0, 3.0, 0.8), (4.0, 5.0, 0.8), (6.0, 7.0, 0.8)])
    s0 = line.start_pose
    assert resume_clock(line, s0, 0.2) == ReferenceClock(0.0, 0.0)
    assert resume_clock(line, Pose(s0.x_m + 0.03, s0.y_m - 0.03, s0.phi_rad), 0.2).ramp_s == 0.0
    for dx, dy in ((1.0, 0.0), (0.0, 1.0), (0.04, 0.04)):  # beyond 5 cm in x, in y, diagonally
        c = resume_clock(line, Pose(s0.x_m + dx, s0.y_m + dy, s0.phi_rad), 0.2)
        assert c != ReferenceClock(0.0, 0.0), (dx, dy)
    # At the start but facing away: not a start either.
    turned = Pose(s0.x_m, s0.y_m, s0.phi_rad + 2.0)
    assert resume_clock(line, turned, 0.2) != ReferenceClock(0.0, 0.0)
    fig8 = builtin("figure-eight")  # starts at 45 degrees
    assert resume_clock(fig8, fig8.start_pose, 0.2) == ReferenceClock(0.0, 0.0)


def test_short_rate_ramps_are_kept() -> None:
    c = ReferenceClock(10.0, 0.5)
    assert c.rate(0.25) == 0.5
    assert c.tau(0.25) == pytest.approx(10.0625)
    ref = TRAJ.sample(20.0)
    quick = resume_clock(TRAJ, ref.pose, 1.0)  # v ~ 0.21 m/s at 1 m/s^2: 0.21 s
    assert quick.ramp_s == pytest.approx(TRAJ.sample(quick.tau0_s).v_mps / 1.0)
