"""Which trajectory the controller tracks: its configured one, or the one a DriveCommand selects."""

from __future__ import annotations

import functools

from afc_embedded.config import ControllerConfig
from afc_embedded.errors import ConfigError
from afc_embedded.planning import BUILTIN_NAMES, Trajectory, builtin, from_waypoints_file
from afc_embedded.runtime.resume import search_table

SELECT_NAMES = {1: "artemic", 2: "figure-eight"}


@functools.lru_cache(maxsize=16)
def _builtin(name: str, scale: float) -> Trajectory:
    # Planning is pure and a Trajectory immutable: one plan per (name, scale) per process.
    return builtin(name, scale=scale)


class TrajectoryProvider:
    """Builds trajectories once and hands them out by ``TrajectorySelect`` value."""

    def __init__(self, cfg: ControllerConfig) -> None:
        self._cfg = cfg
        self._cache: dict[str, Trajectory] = {}
        self.default = self._build(cfg.trajectory)
        # Every trajectory a DriveCommand can select is planned now, at start-up: planning one
        # takes about 85 ms on a PC, which inside the arming tick would be 8 lost control
        # periods (an OVERRUN stop at the moment of arming), and more on a slow board.
        for name in SELECT_NAMES.values():
            self._build(name)
        if cfg.waypoints_file:
            self._build("waypoints")

    def _build(self, name: str) -> Trajectory:
        if name in self._cache:
            return self._cache[name]
        if name == "waypoints":
            if not self._cfg.waypoints_file:
                raise ConfigError(
                    "trajectory 'waypoints' needs a waypoints file (--waypoints FILE)"
                )
            traj = from_waypoints_file(self._cfg.waypoints_file)
        elif name in BUILTIN_NAMES:
            traj = _builtin(name, self._cfg.trajectory_scale)
        else:
            raise ConfigError(
                f"trajectory: unknown {name!r}; expected one of {', '.join(BUILTIN_NAMES)}"
                " or 'waypoints' with --waypoints FILE"
            )
        search_table(traj)  # built now, at loading: a re-arm mid-route must not pay for it
        self._cache[name] = traj
        return traj

    def __call__(self, select: int) -> Trajectory:
        if select == 3 and self._cfg.waypoints_file:
            return self._build("waypoints")
        name = SELECT_NAMES.get(select)
        return self._build(name) if name else self.default
