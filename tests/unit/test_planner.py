"""Reference trajectory and velocity planner (afc_embedded.planning)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afc_embedded.planning import (
    BUILTIN_NAMES,
    PlannerParams,
    PlanningError,
    Trajectory,
    TrajectoryArrays,
    Waypoint,
    WaypointError,
    WaypointFileError,
    builtin,
    from_waypoints_file,
    load_waypoints_file,
)
from afc_embedded.planning.spline import QuinticSegment, antifragile_eta
from afc_embedded.planning.velocity import FivePhaseProfile
from afc_embedded.planning.waypoints import ARTEMIC_WAYPOINTS

AW_LIMIT = 0.20
CASES = [(name, af) for name in BUILTIN_NAMES for af in (False, True)]
CASE_IDS = [f"{n}-{'af' if af else 'default'}" for n, af in CASES]


def wrap(a: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.remainder(a + math.pi, 2 * math.pi) - math.pi
    return out


@pytest.fixture(scope="module", params=CASES, ids=CASE_IDS)
def traj(request: pytest.FixtureRequest) -> Trajectory:
    name, af = request.param
    return builtin(name, params=PlannerParams(antifragile=af))


@pytest.fixture(scope="module")
def arrays(traj: Trajectory) -> TrajectoryArrays:
    return traj.as_arrays()


def join_mask(traj: Trajectory, t: np.ndarray, rows: int) -> np.ndarray:
    """True for table rows within ``rows`` rows of a segment join (where omega' may jump)."""
    near = np.zeros(t.shape, dtype=bool)
    for tj in traj.waypoint_times_s:
        near |= np.abs(t - tj) <= rows * traj.table_dt_s
    return near


# --- the ARTEMIC circuit against its published figures --------------------------------------


def test_artemic_matches_paper_notes_figures() -> None:
    tr = builtin("artemic")
    assert tr.length_m == pytest.approx(13.6, abs=0.15)
    assert tr.duration_s == pytest.approx(64.6, abs=1.0)
    assert tr.v_max_mps == pytest.approx(0.37, abs=0.01)
    assert tr.omega_max_radps == pytest.approx(0.56, abs=0.03)
    assert len(tr.segments) == len(ARTEMIC_WAYPOINTS) - 1


def test_figure_eight_is_similar_in_duration() -> None:
    tr = builtin("figure-eight")
    assert 50.0 < tr.duration_s < 80.0


def test_unknown_builtin_is_rejected() -> None:
    with pytest.raises(ValueError, match="figure-eight"):
        builtin("square")


# --- continuity ---------------------------------------------------------------------------


def test_position_and_heading_continuous(traj: Trajectory, arrays: TrajectoryArrays) -> None:
    dt = np.diff(arrays.t)
    step = np.hypot(np.diff(arrays.x), np.diff(arrays.y))
    # No row-to-row step longer than top speed times the step (1 % slack for rounding).
    assert np.all(step <= 1.01 * traj.v_max_mps * dt + 1e-12)
    assert np.abs(wrap(np.diff(arrays.phi))).max() <= 1.01 * traj.omega_max_radps * dt.max() + 1e-9


def test_velocity_matches_finite_difference_of_position(arrays: TrajectoryArrays) -> None:
    t, x, y = arrays.t, arrays.x, arrays.y
    vx = np.gradient(x, t)
    vy = np.gradient(y, t)
    ref_vx = arrays.v * np.cos(arrays.phi)
    ref_vy = arrays.v * np.sin(arrays.phi)
    assert np.abs(vx - ref_vx)[1:-1].max() < 1e-5
    assert np.abs(vy - ref_vy)[1:-1].max() < 1e-5


def test_speed_and_acceleration_have_bounded_jumps(
    traj: Trajectory, arrays: TrajectoryArrays
) -> None:
    dt = traj.table_dt_s
    a_max = max(s.a_max_mps2 for s in traj.segments)
    j_max = max(s.jerk_max_mps3 for s in traj.segments)
    # |dv| <= a_max dt and |da| <= j_max dt everywhere, joins included: v and a continuous.
    assert np.abs(np.diff(arrays.v)).max() <= a_max * dt * 1.001 + 1e-12
    assert np.abs(np.diff(arrays.a)).max() <= j_max * dt * 1.001 + 1e-12
    # And a is the derivative of v.
    assert np.abs(np.gradient(arrays.v, arrays.t) - arrays.a)[1:-1].max() <= j_max * dt


def test_quantities_continuous_across_joins(traj: Trajectory) -> None:
    eps = 1e-6
    for tj in traj.waypoint_times_s[1:-1]:
        before, after = traj.sample(tj - eps), traj.sample(tj + eps)
        assert after.x_m == pytest.approx(before.x_m, abs=1e-5)
        assert after.y_m == pytest.approx(before.y_m, abs=1e-5)
        assert abs(wrap(np.array(after.phi_rad - before.phi_rad))) < 1e-4
        assert after.v_mps == pytest.approx(before.v_mps, abs=1e-4)
        assert after.a_mps2 == pytest.approx(before.a_mps2, abs=1e-4)
        assert after.omega_radps == pytest.approx(before.omega_radps, abs=1e-3)
        assert after.kappa_1pm == pytest.approx(before.kappa_1pm, abs=1e-3)


def test_waypoints_have_zero_curvature_and_acceleration(traj: Trajectory) -> None:
    for tj in traj.waypoint_times_s:
        s = traj.sample(tj)
        assert abs(s.kappa_1pm) < 5e-2
        assert abs(s.a_mps2) < 1e-3


# --- kinematic consistency ------------------------------------------------------------------


def test_heading_is_atan2_of_path_tangent(arrays: TrajectoryArrays) -> None:
    dx = np.gradient(arrays.x)
    dy = np.gradient(arrays.y)
    moving = arrays.v > 0.02
    err = wrap(np.arctan2(dy, dx) - arrays.phi)[moving]
    assert np.abs(err).max() < 2e-3


def test_omega_is_kappa_times_v(arrays: TrajectoryArrays) -> None:
    np.testing.assert_allclose(arrays.omega, arrays.kappa * arrays.v, atol=1e-12)


def test_omega_dot_matches_finite_difference(traj: Trajectory, arrays: TrajectoryArrays) -> None:
    fd = np.gradient(arrays.omega, arrays.t)
    inner = ~join_mask(traj, arrays.t, rows=2)
    inner[[0, -1]] = False
    err = np.abs(fd - arrays.alpha)[inner]
    assert err.max() < 0.01 * max(1.0, np.abs(arrays.alpha).max())
    # The ARTEMIC bug (v * omega stored as omega') would fail the check above.
    assert np.abs(arrays.alpha - arrays.v * arrays.omega).max() > 0.05


def test_dkappa_dt_matches_finite_difference(traj: Trajectory, arrays: TrajectoryArrays) -> None:
    fd = np.gradient(arrays.kappa, arrays.t)
    inner = ~join_mask(traj, arrays.t, rows=2)
    inner[[0, -1]] = False
    err = np.abs(fd - arrays.dkappa)[inner]
    assert err.max() < 0.01 * max(1.0, np.abs(arrays.dkappa).max())


def test_curvature_is_eq5_of_the_sampled_path(arrays: TrajectoryArrays) -> None:
    t = arrays.t
    xd, yd = np.gradient(arrays.x, t), np.gradient(arrays.y, t)
    xdd, ydd = np.gradient(xd, t), np.gradient(yd, t)
    fast = arrays.v > 0.1
    kappa_fd = (xd * ydd - xdd * yd) / (xd**2 + yd**2) ** 1.5
    inner = fast.copy()
    inner[:3] = inner[-3:] = False
    assert np.abs(kappa_fd - arrays.kappa)[inner].max() < 0.02 * np.abs(arrays.kappa).max() + 1e-3


# --- comfort and limits ---------------------------------------------------------------------


def test_comfort_limit_holds_per_segment(traj: Trajectory, arrays: TrajectoryArrays) -> None:
    bounds = traj.waypoint_times_s
    for seg in traj.segments:
        assert seg.a_w_mps2 <= AW_LIMIT
        rows = (arrays.t >= bounds[seg.index]) & (arrays.t <= bounds[seg.index + 1])
        a_t = arrays.a[rows]
        a_l = (arrays.v * arrays.omega)[rows]
        a_w = 1.4 * math.hypot(np.sqrt(np.mean(a_t**2)), np.sqrt(np.mean(a_l**2)))
        assert a_w <= AW_LIMIT * 1.005, f"segment {seg.index}: a_w {a_w:.4f}"
        assert a_w == pytest.approx(seg.a_w_mps2, rel=0.01)


def test_speed_never_negative_and_within_caps(traj: Trajectory, arrays: TrajectoryArrays) -> None:
    assert arrays.v.min() >= 0.0
    assert arrays.v.max() <= traj.params.v_max_mps
    assert np.abs(arrays.omega).max() <= traj.params.omega_max_radps


def test_tight_caps_are_respected_by_stretching() -> None:
    p = PlannerParams(v_max_mps=0.25, omega_max_radps=0.35)
    tr = builtin("artemic", params=p)
    arr = tr.as_arrays()
    assert arr.v.max() <= 0.25 + 1e-9
    assert np.abs(arr.omega).max() <= 0.35 + 1e-9
    assert tr.duration_s > builtin("artemic").duration_s


def test_impossible_limits_raise_planning_error() -> None:
    with pytest.raises(PlanningError, match="segment 1"):
        builtin("artemic", params=PlannerParams(omega_max_radps=0.01, max_stretch=2.0))


def test_comfort_stretch_kicks_in_for_a_tight_limit() -> None:
    loose = builtin("artemic")
    tight = builtin("artemic", params=PlannerParams(aw_limit_mps2=0.1))
    assert sum(s.stretches for s in tight.segments) > sum(s.stretches for s in loose.segments)
    assert tight.a_w_max_mps2 <= 0.1
    assert tight.duration_s > loose.duration_s


# --- ends, closure, waypoints ---------------------------------------------------------------


def test_starts_and_ends_at_rest(traj: Trajectory, arrays: TrajectoryArrays) -> None:
    for i in (0, -1):
        assert arrays.v[i] == 0.0
        assert arrays.omega[i] == 0.0
        assert arrays.a[i] == 0.0
        assert arrays.alpha[i] == 0.0
    assert traj.segments[0].v_start_mps == 0.0
    assert traj.segments[-1].v_end_mps == 0.0


def test_closed_circuits_return_to_start(traj: Trajectory) -> None:
    start, end = traj.sample(0.0), traj.sample(traj.duration_s)
    assert end.x_m == pytest.approx(start.x_m, abs=1e-9)
    assert end.y_m == pytest.approx(start.y_m, abs=1e-9)
    if traj.name == "figure-eight":  # ARTEMIC's circuit ends facing the other way
        assert abs(wrap(np.array(end.phi_rad - start.phi_rad))) < 1e-9


def test_waypoints_are_passed_through(traj: Trajectory) -> None:
    assert len(traj.waypoint_times_s) == len(traj.waypoints)
    for wp, tw in zip(traj.waypoints, traj.waypoint_times_s, strict=True):
        s = traj.sample(tw)
        assert s.x_m == pytest.approx(wp.x_m, abs=1e-6)
        assert s.y_m == pytest.approx(wp.y_m, abs=1e-6)
        assert abs(wrap(np.array(s.phi_rad - wp.theta_rad))) < 1e-6


def test_flows_through_interior_waypoints_by_default() -> None:
    tr = builtin("artemic")
    assert all(s.v_end_mps > 0.05 for s in tr.segments[:-1])


def test_stop_at_waypoints_option() -> None:
    tr = builtin("artemic", params=PlannerParams(stop_at_waypoints=True))
    for tw in tr.waypoint_times_s:
        assert tr.sample(tw).v_mps == pytest.approx(0.0, abs=1e-6)
    assert tr.duration_s > builtin("artemic").duration_s


# --- sampling -------------------------------------------------------------------------------


def test_clamped_outside_the_time_range(traj: Trajectory) -> None:
    for t in (-1.0, -1e-9, 0.0, -math.inf):
        s = traj.sample(t)
        assert (s.x_m, s.y_m, s.phi_rad) == (
            traj.start_pose.x_m,
            traj.start_pose.y_m,
            traj.start_pose.phi_rad,
        )
        assert (s.v_mps, s.omega_radps, s.a_mps2, s.alpha_radps2, s.dkappa_dt_1pms) == (0,) * 5
        assert s.t_s == t
    for t in (traj.duration_s, traj.duration_s + 10.0, math.inf):
        s = traj.sample(t)
        assert (s.x_m, s.y_m) == (traj.end_pose.x_m, traj.end_pose.y_m)
        assert (s.v_mps, s.omega_radps, s.a_mps2, s.alpha_radps2, s.dkappa_dt_1pms) == (0,) * 5
    with pytest.raises(ValueError, match="NaN"):
        traj.sample(math.nan)


def test_sample_agrees_with_table(traj: Trajectory, arrays: TrajectoryArrays) -> None:
    rng = np.random.default_rng(0)
    for i in rng.integers(1, len(arrays.t) - 1, 200):
        s = traj.sample(float(arrays.t[i]))
        assert s.x_m == pytest.approx(arrays.x[i], abs=1e-9)
        assert s.v_mps == pytest.approx(arrays.v[i], abs=1e-9)
        assert s.alpha_radps2 == pytest.approx(arrays.alpha[i], abs=1e-6)
        assert abs(wrap(np.array(s.phi_rad - arrays.phi[i]))) < 1e-9
        assert -math.pi < s.phi_rad <= math.pi


def test_sample_between_rows_is_accurate() -> None:
    tr = builtin("artemic")
    coarse = builtin("artemic", params=PlannerParams(table_dt_s=0.01))
    for t in np.linspace(0.0, tr.duration_s, 997):
        a, b = tr.sample(float(t)), coarse.sample(float(t))
        assert math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) < 1e-4


# --- scale ----------------------------------------------------------------------------------


@pytest.mark.parametrize("scale", [0.5, 2.0, 4.0])
def test_scale_scales_length_and_keeps_comfort(scale: float) -> None:
    base = builtin("artemic")
    tr = builtin("artemic", scale=scale)
    assert tr.length_m == pytest.approx(scale * base.length_m, rel=1e-9)
    assert tr.a_w_max_mps2 <= AW_LIMIT
    assert tr.v_max_mps <= 1.7
    assert tr.omega_max_radps <= tr.params.omega_max_radps
    assert tr.end_pose.x_m == pytest.approx(scale * base.end_pose.x_m)


@pytest.mark.parametrize("scale", [0.0, -1.0, math.nan, math.inf])
def test_bad_scale_rejected(scale: float) -> None:
    with pytest.raises(ValueError, match="scale"):
        builtin("artemic", scale=scale)


# --- the antifragile option -----------------------------------------------------------------


def test_antifragile_lowers_curvature_variation_at_segment_ends() -> None:
    off = builtin("artemic")
    on = builtin("artemic", params=PlannerParams(antifragile=True))
    for s_off, s_on in zip(off.segments, on.segments, strict=True):
        assert s_on.end_dkappa_ds_max_1pm2 <= s_off.end_dkappa_ds_max_1pm2 + 1e-9
        assert s_on.kappa_max_1pm <= 1.1 * s_off.kappa_max_1pm + 1e-6
    worst_off = max(s.end_dkappa_ds_max_1pm2 for s in off.segments)
    worst_on = max(s.end_dkappa_ds_max_1pm2 for s in on.segments)
    assert worst_on < 0.5 * worst_off
    assert np.abs(on.as_arrays().alpha).max() < np.abs(off.as_arrays().alpha).max()


def test_antifragile_keeps_straight_segments_straight() -> None:
    a, b = Waypoint(0.0, 0.0, 0.0), Waypoint(2.0, 0.0, 0.0)
    assert antifragile_eta(a, b) == (2.0, 2.0, 0.0, 0.0)


# --- spline and velocity profile units ------------------------------------------------------


def test_quintic_segment_end_conditions() -> None:
    a, b = Waypoint(0.5, 0.0, 0.0), Waypoint(1.0, 0.5, math.pi / 2)
    for eta in (None, (0.9, 0.6, -0.5, 0.7)):
        seg = QuinticSegment(a, b, eta)
        g = seg.at_arclength(np.array([0.0, seg.length_m]))
        assert (g.x[0], g.y[0]) == pytest.approx((a.x_m, a.y_m), abs=1e-12)
        assert (g.x[1], g.y[1]) == pytest.approx((b.x_m, b.y_m), abs=1e-12)
        assert g.heading[0] == pytest.approx(a.theta_rad, abs=1e-12)
        assert g.heading[1] == pytest.approx(b.theta_rad, abs=1e-12)
        assert np.abs(g.kappa).max() < 1e-9
    # Quarter-turn of chord 0.707 m: longer than the chord, shorter than the two legs.
    assert math.hypot(0.5, 0.5) < QuinticSegment(a, b).length_m < 1.0


@settings(max_examples=200, deadline=None)
@given(
    length=st.floats(0.05, 20.0),
    duration=st.floats(0.5, 60.0),
    v_start=st.floats(0.0, 1.0),
    v_end=st.floats(0.0, 1.0),
)
def test_five_phase_profile_properties(
    length: float, duration: float, v_start: float, v_end: float
) -> None:
    prof = FivePhaseProfile(length, duration, v_start, v_end)
    t = np.linspace(0.0, duration, 2001)
    s, v, a = prof.evaluate(t)
    assert s[0] == 0.0
    assert s[-1] == pytest.approx(length, rel=1e-9, abs=1e-12)
    assert v[0] == pytest.approx(v_start, abs=1e-12)
    assert v[-1] == pytest.approx(v_end, abs=1e-9)
    assert abs(a[0]) < 1e-12
    assert abs(a[-1]) < 1e-9 * max(1.0, prof.a_max_mps2)
    dt = t[1] - t[0]
    # Continuity across the phase boundaries: bounded increments.
    assert np.abs(np.diff(v)).max() <= prof.a_max_mps2 * dt * 1.001 + 1e-12
    jmax = max(abs(prof.jerk_up_mps3), abs(prof.jerk_down_mps3))
    assert np.abs(np.diff(a)).max() <= jmax * dt * 1.001 + 1e-12
    if prof.feasible:
        assert v.min() >= -1e-12


# --- waypoints from files -------------------------------------------------------------------


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_csv_with_header_and_comments(tmp_path: Path) -> None:
    p = _write(
        tmp_path,
        "route.csv",
        "# a route\nx, y, theta\n0, 0, 0   # start\n\n1.0, 0.0, 0\n2, 1, 1.5707963267948966\n",
    )
    assert load_waypoints_file(p) == (
        Waypoint(0, 0, 0),
        Waypoint(1, 0, 0),
        Waypoint(2, 1, math.pi / 2),
    )
    tr = from_waypoints_file(p)
    assert tr.end_pose.x_m == 2.0
    assert tr.name == "route.csv"
    assert Trajectory.from_waypoints_file(p).duration_s == tr.duration_s


def test_toml_both_forms(tmp_path: Path) -> None:
    a = _write(tmp_path, "a.toml", 'name = "x"\nwaypoints = [[0, 0, 0], [1, 0, 0.0]]\n')
    b = _write(
        tmp_path,
        "b.toml",
        "[[waypoints]]\nx = 0\ny = 0\ntheta = 0\n[[waypoints]]\nx = 1.0\ny = 0\ntheta = 0\n",
    )
    assert (
        load_waypoints_file(a) == load_waypoints_file(b) == (Waypoint(0, 0, 0), Waypoint(1, 0, 0))
    )


def test_builtin_round_trips_through_a_csv_file(tmp_path: Path) -> None:
    text = "x_m,y_m,theta_rad\n" + "".join(
        f"{w.x_m!r},{w.y_m!r},{w.theta_rad!r}\n" for w in ARTEMIC_WAYPOINTS
    )
    tr = from_waypoints_file(_write(tmp_path, "artemic.csv", text))
    assert tr.duration_s == builtin("artemic").duration_s


@pytest.mark.parametrize(
    ("text", "line", "match"),
    [
        ("x,y,theta\n0,0,0\n1,abc,0\n", 3, "y is not a number: 'abc'"),
        ("0,0,0\n1,0\n", 2, "got 2 field"),
        ("0,0,0\n1,0,0,5\n", 2, "got 4 field"),
        ("0,0,0\n1,nan,0\n", 2, "y is not finite"),
        ("0,0,0\n1,0,inf\n", 2, "theta is not finite"),
        ("# only one\n0,0,0\n", None, "at least 2 waypoints, found 1"),
        ("x,y,theta\n", None, "found 0"),
        ("0,0,0\n1,1,0\n1,1,0.5\n", 3, "duplicate consecutive point"),
    ],
)
def test_csv_errors_name_file_line_and_reason(
    tmp_path: Path, text: str, line: int | None, match: str
) -> None:
    p = _write(tmp_path, "bad.csv", text)
    with pytest.raises(WaypointFileError, match=match) as info:
        load_waypoints_file(p)
    assert info.value.path == str(p)
    assert info.value.line == line
    assert str(p) in str(info.value)
    if line is not None:
        assert f"bad.csv:{line}:" in str(info.value)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("waypoints = [[0, 0, 0], [1, 0]]\n", r"waypoints\[1\]: expected \[x_m, y_m, theta_rad\]"),
        ('waypoints = [[0, 0, 0], [1, "a", 0]]\n', r"waypoints\[1\]: expected a number"),
        ("waypoints = [[0, 0, 0], [1, nan, 0]]\n", "finite"),
        ("waypoints = [[0, 0, 0]]\n", "at least 2 waypoints"),
        ("waypoints = [[0, 0, 0], [0, 0, 1]]\n", r"waypoints\[1\]: duplicate"),
        ("points = [[0, 0, 0], [1, 0, 0]]\n", "unknown key"),
        ("waypoints = [[0, 0, 0], [1, 0, 0]]\nname = \n", "not valid TOML.*line 2"),
        ('name = "no points"\n', "expected 'waypoints = "),
    ],
)
def test_toml_errors(tmp_path: Path, text: str, match: str) -> None:
    p = _write(tmp_path, "bad.toml", text)
    with pytest.raises(WaypointFileError, match=match) as info:
        load_waypoints_file(p)
    assert str(p) in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(WaypointFileError, match="cannot read"):
        from_waypoints_file(tmp_path / "nope.csv")


def test_waypoint_validation_in_code() -> None:
    with pytest.raises(WaypointError, match="at least 2"):
        Trajectory([Waypoint(0, 0, 0)])
    with pytest.raises(WaypointError, match="not finite"):
        Trajectory.from_waypoints([(0, 0, 0), (1, math.nan, 0)])
    with pytest.raises(WaypointError, match="same point"):
        Trajectory.from_waypoints([(0, 0, 0), (1, 0, 0), (1, 0, 1)])


def test_planner_params_validated() -> None:
    with pytest.raises(ValueError, match="v_max_mps"):
        PlannerParams(v_max_mps=0.0)
    with pytest.raises(ValueError, match="stretch_factor"):
        PlannerParams(stretch_factor=1.0)
