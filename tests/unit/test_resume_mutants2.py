"""Resume edges found by the mutation run: the 0.05 m "at the start" radius is strict, a
chair standing exactly on a reference point resumes at that point, and the search table is
built once per trajectory."""

from __future__ import annotations

import math

from afc_embedded.control.types import Pose
from afc_embedded.planning import builtin
from afc_embedded.runtime.resume import nearest_ahead, resume_clock, search_table

TRAJ = builtin("artemic")


def test_exactly_5_cm_from_the_start_is_not_at_the_start() -> None:
    s0 = TRAJ.start_pose
    at = Pose(s0.x_m + 0.05, s0.y_m, s0.phi_rad)
    assert math.hypot(at.x_m - s0.x_m, at.y_m - s0.y_m) == 0.05  # the case itself
    c = resume_clock(TRAJ, at, 0.2)
    assert c.tau0_s > 0.0 and c.ramp_s > 0.0  # resumed ahead, at a ramped rate
    inside = resume_clock(TRAJ, Pose(s0.x_m + 0.049, s0.y_m, s0.phi_rad), 0.2)
    assert inside.tau0_s == 0.0 and inside.ramp_s == 0.0  # closer: starts from the start


def test_a_chair_exactly_on_a_reference_point_resumes_at_that_point() -> None:
    tab = search_table(TRAJ)
    i = 20_000  # mid-route, moving (the next point is elsewhere)
    assert (tab.x[i + 1], tab.y[i + 1]) != (tab.x[i], tab.y[i])
    pose = Pose(float(tab.x[i]), float(tab.y[i]), math.atan2(tab.sin_phi[i], tab.cos_phi[i]))
    # The point is abreast of the chair (0 along its heading): not behind, so it is the one.
    assert nearest_ahead(TRAJ, pose) == float(tab.t[i])


def test_the_search_table_is_built_once_per_trajectory() -> None:
    # Built when the trajectory is loaded; a re-arm mid-route must not rebuild 64 thousand
    # rows inside the arming tick.
    assert search_table(TRAJ) is search_table(TRAJ)
