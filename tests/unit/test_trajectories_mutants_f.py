"""Which trajectory a ``TrajectorySelect`` value gives (1 artemic, 2 figure-eight, 3 the
waypoints file, anything else the configured one), and the errors for a bad one."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from afc_embedded.config import ControllerConfig
from afc_embedded.errors import ConfigError
from afc_embedded.planning import builtin, from_waypoints_file
from afc_embedded.runtime.trajectories import TrajectoryProvider

CORRIDOR = str(Path(__file__).resolve().parents[2] / "examples" / "corridor.csv")


def test_select_3_is_the_waypoints_file_and_1_2_stay_builtin() -> None:
    p = TrajectoryProvider(replace(ControllerConfig(), waypoints_file=CORRIDOR))
    corridor = from_waypoints_file(CORRIDOR)
    assert p(3).duration_s == corridor.duration_s
    assert p(3) is p(3)  # planned once, at start-up
    assert p(1).duration_s == builtin("artemic").duration_s
    assert p(2).duration_s == builtin("figure-eight").duration_s
    assert p(0) is p.default
    assert p(1).duration_s != corridor.duration_s


def test_select_2_is_the_figure_eight_on_an_artemic_config() -> None:
    p = TrajectoryProvider(ControllerConfig())
    assert p(2).duration_s == builtin("figure-eight").duration_s
    assert p(2).duration_s != p.default.duration_s
    assert p(3) is p.default  # no waypoints file: select 3 keeps the configured one


def test_a_waypoints_trajectory_without_a_file_is_a_clear_error() -> None:
    cfg = replace(ControllerConfig(), trajectory="waypoints")
    with pytest.raises(ConfigError, match="needs a waypoints file"):
        TrajectoryProvider(cfg)


def test_an_unknown_trajectory_names_itself_and_the_choices() -> None:
    with pytest.raises(ConfigError, match=r"unknown 'spiral'.*artemic"):
        TrajectoryProvider(replace(ControllerConfig(), trajectory="spiral"))
