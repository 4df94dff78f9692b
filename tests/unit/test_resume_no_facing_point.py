"""Resuming on a route none of whose points faces the chair's way (mutation testing found
this branch untested): the nearest point overall, not the first point ahead of it."""

from __future__ import annotations

import math

import numpy as np

from afc_embedded.control.types import Pose
from afc_embedded.planning import Trajectory
from afc_embedded.runtime.resume import nearest_ahead


def test_with_no_point_facing_the_chair_it_resumes_at_the_nearest_point() -> None:
    # A hump (up to 1.5 m high) and then a straight line east; the chair stands on the
    # straight part, 2.5 m from the start, facing west: every point of the route faces east.
    deg = math.radians
    traj = Trajectory.from_waypoints([(0, 0, deg(70)), (0.8, 1.5, 0), (1.6, 0, 0), (5, 0, 0)])
    chair = Pose(2.5, 0.0, math.pi)
    arr = traj.as_arrays()
    assert not (np.cos(arr.phi - chair.phi_rad) > 0.0).any()  # the case under test
    p = traj.sample(nearest_ahead(traj, chair))
    # The point beside the chair, not the hump's flank metres behind it (which is the
    # first point "ahead" when the search starts at the route's start).
    assert math.hypot(p.x_m - chair.x_m, p.y_m - chair.y_m) < 0.01
