"""Scenario files: the built-ins, and clear errors for bad files."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sim_plant.faults import FaultFlag, FaultType, Wheel
from sim_plant.model import ChairParams, initial_state
from sim_plant.scenario import (
    DEFAULT_SCENARIO,
    ScenarioError,
    builtin_names,
    load_scenario,
)

EXPECTED_BUILTINS = {
    "fault-free",
    "bump-left",
    "bump-right",
    "flat-left",
    "flat-right",
    "cascade",
    "encoder-dropout",
    "encoder-stuck",
    "encoder-spike",
    "gyro-bias",
    "frame-loss-1pct",
    "plant-silent",
}


def test_builtins_present_and_all_load() -> None:
    names = set(builtin_names())
    assert names >= EXPECTED_BUILTINS
    for name in names:
        sc = load_scenario(name)
        assert sc.name == name
        assert sc.description
        sc.fault_set()  # binds to the nominal chair without error


def test_default_is_fault_free() -> None:
    sc = load_scenario()
    assert DEFAULT_SCENARIO == "fault-free"
    assert sc.faults == ()
    assert sc.fault_set().active_flags(30.0) == 0


@pytest.mark.parametrize(
    ("name", "ftype", "wheel", "flag"),
    [
        ("flat-left", FaultType.FLAT, Wheel.LEFT, FaultFlag.FLAT_LEFT),
        ("flat-right", FaultType.FLAT, Wheel.RIGHT, FaultFlag.FLAT_RIGHT),
        ("bump-left", FaultType.BUMP, Wheel.LEFT, FaultFlag.BUMP_LEFT),
        ("bump-right", FaultType.BUMP, Wheel.RIGHT, FaultFlag.BUMP_RIGHT),
    ],
)
def test_paper_scenarios(name: str, ftype: FaultType, wheel: Wheel, flag: FaultFlag) -> None:
    sc = load_scenario(name)
    (f,) = sc.faults
    assert (f.type, f.wheel, f.onset_s, f.duration_s) == (ftype, wheel, 20.0, 0.0)
    assert f.amplitude == (0.04 if ftype is FaultType.FLAT else 0.015)
    fs = sc.fault_set()
    assert fs.active_flags(19.9) == 0
    assert fs.active_flags(20.0) == flag


def test_cascade_timeline() -> None:
    fs = load_scenario("cascade").fault_set()
    s = initial_state()
    assert fs.active_flags(5.0) == 0
    assert fs.active_flags(10.0) == FaultFlag.SLIP
    assert fs.effects(15.0, s).slip_left == pytest.approx(0.15)
    assert fs.active_flags(28.0) == FaultFlag.FLAT_LEFT
    assert fs.effects(33.0, s).radius_left_m == pytest.approx(0.26 + 0.04 / math.e)
    assert fs.effects(33.0, s).slip_left == 0.0
    assert fs.active_flags(46.0) == FaultFlag.BUMP_LEFT
    assert fs.active_flags(61.99) == FaultFlag.BUMP_LEFT
    assert fs.active_flags(62.0) == 0
    assert fs.effects(70.0, s) == fs.effects(0.0, s)


def test_frame_loss_scenario() -> None:
    sc = load_scenario("frame-loss-1pct")
    plan = sc.fault_set().frame_plan
    drops = sum(plan.action(k * 0.01, "WheelEncoders").drop for k in range(20000))
    assert 140 < drops < 260
    assert sc.seed == 42


def test_load_from_path_and_fault_set_params(tmp_path: Path) -> None:
    p = tmp_path / "mine.toml"
    p.write_text(
        'seed = 9\n[[fault]]\ntype = "slip"\nwheel = "both"\nonset_s = 1\nduration_s = 2\n'
        '[[fault]]\ntype = "bump"\nwheel = "right"\nperiod_s = 0.1\n'
    )
    sc = load_scenario(p)
    assert sc.name == "mine" and sc.seed == 9
    assert sc.faults[0].amplitude == 0.15  # default slip ratio
    assert sc.faults[1].amplitude == 0.015 and sc.faults[1].period_s == 0.1
    assert load_scenario(str(p)) == sc
    sc.fault_set(ChairParams(wheel_radius_m=0.2))


def write(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(body)
    return p


@pytest.mark.parametrize(
    ("body", "pattern"),
    [
        ('[[fault]]\ntype = "wobble"\n', r"fault\[0\]\.type: unknown fault type 'wobble'"),
        ('[[fault]]\nwheel = "left"\n', r"fault\[0\]\.type: missing"),
        (
            '[[fault]]\ntype = "gyro_bias"\n[[fault]]\ntype = "flat"\nwheel = "left"\n'
            "amplitude = -0.01\n",
            r"fault\[1\]\.amplitude: expected >= 0",
        ),
        ('[[fault]]\ntype = "flat"\nwheel = "left"\namplitude = nan\n', r"amplitude: .*finite"),
        ('[[fault]]\ntype = "flat"\nwheel = "left"\nonset_s = inf\n', r"onset_s: .*finite"),
        ('[[fault]]\ntype = "flat"\nwheel = "left"\nonset_s = "20"\n', r"onset_s: .*number"),
        ('[[fault]]\ntype = "flat"\nwheel = "middle"\n', r"fault\[0\]\.wheel: expected left"),
        ('[[fault]]\ntype = "flat"\n', r"fault\[0\]\.wheel: expected left, right or both"),
        ('[[fault]]\ntype = "flat"\nwheel = "left"\nonset = 3\n', r"unknown key\(s\) \['onset'\]"),
        ('[[fault]]\ntype = "slip"\nwheel = "left"\namplitude = 1.2\n', r"slip ratio"),
        ('[[fault]]\ntype = "frame_drop"\nprobability = 2\n', r"probability: expected 0 < p"),
        ("seed = -1\n", r"seed: expected an integer"),
        ("seeds = 1\n", r"unknown top-level key"),
        ("fault = 3\n", r"fault: expected an array"),
        ("[[fault]\n", r"not valid TOML"),
        (
            '[[fault]]\ntype = "flat"\nwheel = "left"\namplitude = 0.35\n',
            r"fault\[0\]\.amplitude: flat",
        ),
    ],
)
def test_errors_name_file_fault_and_field(tmp_path: Path, body: str, pattern: str) -> None:
    p = write(tmp_path, body)
    with pytest.raises(ScenarioError, match=pattern) as exc:
        load_scenario(p).fault_set()
    assert str(p) in str(exc.value)
    assert "\n" not in str(exc.value)


def test_unknown_builtin_lists_the_names() -> None:
    with pytest.raises(ScenarioError, match=r"unknown scenario 'nope'.*cascade"):
        load_scenario("nope")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"missing\.toml: cannot read"):
        load_scenario(tmp_path / "missing.toml")
