"""Reference trajectory and velocity planner (pure: waypoints in, a sampled reference out).

See docs/planner.md. Typical use::

    traj = builtin("artemic")            # or from_waypoints_file("path.csv")
    ref = traj.sample(t_s)                # ReferenceSample, clamped outside [0, duration_s]
"""

from afc_embedded.planning.trajectory import (
    PlannerParams,
    PlanningError,
    SegmentReport,
    Trajectory,
    TrajectoryArrays,
    builtin,
    from_waypoints_file,
)
from afc_embedded.planning.waypoints import (
    BUILTIN_NAMES,
    Waypoint,
    WaypointError,
    WaypointFileError,
    load_waypoints_file,
)

__all__ = [
    "BUILTIN_NAMES",
    "PlannerParams",
    "PlanningError",
    "SegmentReport",
    "Trajectory",
    "TrajectoryArrays",
    "Waypoint",
    "WaypointError",
    "WaypointFileError",
    "builtin",
    "from_waypoints_file",
    "load_waypoints_file",
]
