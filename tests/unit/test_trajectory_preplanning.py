"""Nothing is planned or tabulated inside a control tick: the provider does it at start-up."""

from __future__ import annotations

import pytest

from afc_embedded.config import ControllerConfig
from afc_embedded.control.types import Pose
from afc_embedded.runtime import resume, trajectories
from afc_embedded.runtime.trajectories import TrajectoryProvider


def test_every_selectable_trajectory_is_planned_and_tabulated_at_start(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    provider = TrajectoryProvider(ControllerConfig())

    def no_planning(*_a: object, **_k: object) -> None:
        raise AssertionError("planned after start-up")

    monkeypatch.setattr(trajectories, "builtin", no_planning)
    monkeypatch.setattr(trajectories, "_builtin", no_planning)
    monkeypatch.setattr(resume.SearchTable, "__init__", no_planning)
    for select in (0, 1, 2):  # 0: the configured one; 1 ARTEMIC, 2 figure eight
        traj = provider(select)
        assert traj.duration_s > 30.0
        resume.nearest_ahead(traj, Pose(1.0, 0.5, 0.0))  # its table exists already


def test_nearest_ahead_matches_a_plain_search_of_the_whole_table() -> None:
    # The cached table gives what a search of the trajectory's own table gives.
    import math

    import numpy as np

    traj = TrajectoryProvider(ControllerConfig())(1)
    arr = traj.as_arrays()
    rng = np.random.default_rng(3)
    for _ in range(40):
        pose = Pose(float(rng.uniform(-0.5, 4.5)), float(rng.uniform(-0.5, 1.5)),
                    float(rng.uniform(-math.pi, math.pi)))  # fmt: skip
        dx, dy = arr.x - pose.x_m, arr.y - pose.y_m
        d2 = dx * dx + dy * dy
        facing = np.cos(arr.phi - pose.phi_rad) > 0.0
        i = int(np.argmin(np.where(facing, d2, np.inf) if facing.any() else d2))
        along = dx * np.cos(arr.phi) + dy * np.sin(arr.phi)
        while i < len(arr.t) - 1 and along[i] < 0.0:
            i += 1
        assert resume.nearest_ahead(traj, pose) == pytest.approx(float(arr.t[i]), abs=1e-9)


def test_a_plan_is_shared_not_redone_by_a_second_provider() -> None:
    a = TrajectoryProvider(ControllerConfig())
    b = TrajectoryProvider(ControllerConfig())
    assert a(2) is b(2)
