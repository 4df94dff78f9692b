"""The trajectory provider's documented values, pinned for its mutation-test survivors.

``DriveCommand.TrajectorySelect``: 0 KEEP (the configured trajectory), 1 ARTEMIC,
2 FIGURE_EIGHT, 3 WAYPOINTS (the ``waypoints_file``); every trajectory is planned at
``trajectory_scale`` once, at start-up, and handed out as the same object each time.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from afc_embedded.config import ControllerConfig
from afc_embedded.planning import Trajectory, builtin, from_waypoints_file
from afc_embedded.runtime.trajectories import TrajectoryProvider


def _same(a: Trajectory, b: Trajectory) -> bool:
    x, y = a.as_arrays(), b.as_arrays()
    return len(x.t) == len(y.t) and bool(np.array_equal(x.x, y.x) and np.array_equal(x.y, y.y))


def _route(tmp_path: Path) -> Path:
    p = tmp_path / "route.csv"
    p.write_text("x, y, theta\n0, 0, 0\n2, 0, 0\n3, 1, 1.5708\n")
    return p


def test_select_1_is_artemic_2_the_figure_eight_0_the_configured_one() -> None:
    cfg = replace(ControllerConfig(), trajectory="figure-eight")
    p = TrajectoryProvider(cfg)
    assert _same(p(1), builtin("artemic"))
    assert _same(p(2), builtin("figure-eight"))
    assert _same(p(0), builtin("figure-eight"))
    assert not _same(p(1), p(2))


def test_the_trajectories_are_planned_at_the_configured_scale() -> None:
    p = TrajectoryProvider(replace(ControllerConfig(), trajectory_scale=2.0))
    assert _same(p(1), builtin("artemic", scale=2.0))
    assert _same(p(0), builtin("artemic", scale=2.0))  # the default config's trajectory
    assert not _same(p(1), builtin("artemic"))


def test_each_select_hands_out_the_same_plan_every_time() -> None:
    p = TrajectoryProvider(ControllerConfig())
    assert p(1) is p(1) is p(0)  # the default config's trajectory is artemic
    assert p(2) is p(2)


def test_select_3_is_the_waypoints_file_and_0_still_keeps_the_configured(tmp_path: Path) -> None:
    route = _route(tmp_path)
    p = TrajectoryProvider(replace(ControllerConfig(), waypoints_file=str(route)))
    assert _same(p(3), from_waypoints_file(route))
    assert p(3) is p(3)
    assert _same(p(0), builtin("artemic"))  # KEEP is not the waypoints
    assert _same(p(1), builtin("artemic"))


def test_a_configured_waypoints_trajectory_is_the_default(tmp_path: Path) -> None:
    route = _route(tmp_path)
    cfg = replace(ControllerConfig(), trajectory="waypoints", waypoints_file=str(route))
    p = TrajectoryProvider(cfg)
    assert p(0) is p(3)
    assert _same(p(0), from_waypoints_file(route))
