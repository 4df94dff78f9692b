"""Fault compensation against hand calculations: odometry with per-wheel radii and the gyro,
eq. 18 with per-wheel radii, the track scale learnt while NOMINAL, the scenario geometry."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from afc_embedded.config import ControllerConfig, load_config
from afc_embedded.control.kinematics import wheel_setpoints, wheel_setpoints_for
from afc_embedded.control.types import BodyCommand, Pose, WheelGeometry
from afc_embedded.errors import ConfigError
from afc_embedded.estimation.compensation import (
    CompensationParams,
    CompensationState,
    update_compensation,
)
from afc_embedded.estimation.diagnosis import BankOutput
from afc_embedded.estimation.hypotheses import Hypothesis
from afc_embedded.estimation.odometry import OdometryParams, OdometryState, update_odometry
from sim_plant.scenario import ScenarioError, load_scenario

CPR = 32768


def _start() -> OdometryState:
    return OdometryState(Pose(0.0, 0.0, 0.0), counts=(0, 0))


def test_odometry_with_estimated_radii_matches_a_hand_calculation() -> None:
    # Half a turn of each wheel's encoder: left 16384 counts, right 16384 counts.
    # Left radius 0.26 m (flat), right 0.30 m, half-track 0.30 m:
    #   ds_l = pi * 0.26 = 0.816814, ds_r = pi * 0.30 = 0.942478
    #   ds = 0.879646, dphi = (0.942478 - 0.816814) / 0.6 = 0.209440
    #   x = ds cos(dphi / 2) = 0.874827, y = ds sin(dphi / 2) = 0.091948
    g = WheelGeometry(0.26, 0.30, 0.30)
    s = update_odometry(OdometryParams(), _start(), (16384, 16384), 1.0, g)
    assert s.pose.phi_rad == pytest.approx(0.209440, abs=1e-6)
    assert s.pose.x_m == pytest.approx(0.874827, abs=1e-6)
    assert s.pose.y_m == pytest.approx(0.091948, abs=1e-6)
    # Nominal geometry: both wheels roll pi * 0.30, no turn.
    n = update_odometry(OdometryParams(), _start(), (16384, 16384), 1.0)
    assert n.pose.phi_rad == 0.0 and n.pose.x_m == pytest.approx(math.pi * 0.30)


def test_gyro_blend_in_the_heading() -> None:
    # Encoders say no turn; the gyro says 0.1 rad/s for 0.5 s: dphi = w * 0.05.
    for w, want in ((1.0, 0.05), (0.5, 0.025), (0.0, 0.0)):
        s = update_odometry(OdometryParams(), _start(), (1000, 1000), 0.5, None, 0.1, w)
        assert s.pose.phi_rad == pytest.approx(want, abs=1e-12)
    # A non-finite gyro rate is ignored.
    s = update_odometry(OdometryParams(), _start(), (1000, 1000), 0.5, None, math.nan, 1.0)
    assert s.pose.phi_rad == 0.0


def test_eq18_with_per_wheel_radii() -> None:
    cmd = BodyCommand(0.5, 0.4)
    # (0.5 - 0.3 * 0.4) / 0.26 = 1.461538; (0.5 + 0.3 * 0.4) / 0.30 = 2.066667
    w = wheel_setpoints_for(cmd, WheelGeometry(0.26, 0.30, 0.30))
    assert w.left_radps == pytest.approx(1.461538, abs=1e-6)
    assert w.right_radps == pytest.approx(2.066667, abs=1e-6)
    # Equal radii: the same as the nominal eq. 18.
    same = wheel_setpoints_for(cmd, WheelGeometry(0.3, 0.3, 0.3))
    assert same == wheel_setpoints(cmd, 0.3, 0.3)


def _out(h: Hypothesis, rl: float, rr: float, settled: bool = True) -> BankOutput:
    return BankOutput(h, 0.99, (1.0,), rl, rr, 0.0, moving=True, settled=settled)


def test_track_scale_is_learnt_while_nominal_and_frozen_on_a_fault() -> None:
    p = CompensationParams(scale_tau_s=1.0)
    s = CompensationState()
    # The bank sees rho = r * b_nom / b; with a track 3 % wide both rho are 3 % low.
    for _ in range(2000):
        s = update_compensation(p, s, _out(Hypothesis.NOMINAL, 0.3 / 1.03, 0.3 / 1.03), 0.01)
    assert s.scale == pytest.approx(1.03, abs=1e-4)
    assert s.geometry is not None
    assert s.geometry.half_track_m == pytest.approx(0.309, abs=1e-4)
    assert s.geometry.radius_left_m == pytest.approx(0.30, abs=1e-4)
    frozen = s.scale
    # A flat left tyre: the scale stays, the left radius follows the bank.
    s = update_compensation(p, s, _out(Hypothesis.FLAT_LEFT, 0.26 / 1.03, 0.3 / 1.03), 0.01)
    assert s.scale == frozen
    assert s.geometry is not None
    assert s.geometry.radius_left_m == pytest.approx(0.26, abs=1e-4)


def test_no_geometry_before_the_bank_has_settled() -> None:
    s = update_compensation(
        CompensationParams(), CompensationState(), _out(Hypothesis.NOMINAL, 0.2, 0.2, False), 0.01
    )
    assert s.geometry is None and s.scale == 1.0


def test_config_fault_compensation_and_diagnosis_section(tmp_path: Path) -> None:
    assert ControllerConfig().fault_compensation is True
    f = tmp_path / "c.toml"
    f.write_text("fault_compensation = false\n[diagnosis]\ndwell_s = 1.0\n")
    cfg = load_config(f)
    assert cfg.fault_compensation is False and cfg.diagnosis["dwell_s"] == 1.0
    f.write_text("[diagnosis]\ndwel_s = 1.0\n")
    with pytest.raises(ConfigError, match="dwel_s"):
        load_config(f)
    f.write_text('fault_compensation = "yes"\n')
    with pytest.raises(ConfigError, match="fault_compensation"):
        load_config(f)
    with pytest.raises(ConfigError, match="decide_probability"):
        replace(ControllerConfig(), diagnosis={"decide_probability": 2.0}).validate()


def test_miscalibrated_scenario_geometry() -> None:
    sc = load_scenario("miscalibrated")
    assert sc.faults == ()
    assert sc.true_radii() == (0.297, 0.3015)
    chair = sc.chair_params()
    assert chair.half_track_m == 0.309
    fs = sc.fault_set(chair)
    assert fs.base_radii == (0.297, 0.3015)


def test_scenario_chair_keys_are_checked(tmp_path: Path) -> None:
    f = tmp_path / "s.toml"
    f.write_text("[chair]\nradius_left = 0.3\n")
    with pytest.raises(ScenarioError, match="radius_left"):
        load_scenario(f)
    f.write_text("[chair]\nhalf_track_m = -1.0\n")
    with pytest.raises(ScenarioError, match="half_track_m"):
        load_scenario(f)
    f.write_text("[chair]\nencoder_scale = 1.01\n")
    assert load_scenario(f).chair_params().encoder_counts_per_rev == round(CPR * 1.01)


def test_controller_command_line_selects_the_table_1_conditions() -> None:
    from afc_embedded.cli.controller import build_parser, config_from_args

    off = config_from_args(build_parser().parse_args(["--no-fault-compensation"]))
    on = config_from_args(build_parser().parse_args(["--fault-compensation"]))
    default = config_from_args(build_parser().parse_args([]))
    assert (off.fault_compensation, on.fault_compensation, default.fault_compensation) == (
        False,
        True,
        True,
    )
