"""Speed supervision: the cascade never commands a wheel target above the configured maximum
(2.5 rad/s by default), however far the reference runs ahead."""

from __future__ import annotations

from afc_embedded.config import ControllerConfig, SafetyConfig
from afc_embedded.control.registry import build_cascade
from afc_embedded.control.types import Measured, Pose, ReferenceSample, WheelSpeeds


def _targets(cfg: ControllerConfig) -> list[WheelSpeeds]:
    c = build_cascade(cfg)
    s = c.initial_state()
    # A reference 5 m ahead, moving fast and turning: the law wants far more than allowed.
    ref = ReferenceSample(0.0, 5.0, 1.0, 0.5, 1.5, 0.8)
    meas = Measured(Pose(0.0, 0.0, 0.0), 0.0, 0.0)
    out = []
    for _ in range(50):
        s, _volts, _status = c.step(s, ref, meas, WheelSpeeds(0.0, 0.0))
        out.append(s.targets)
    return out


def test_default_maximum_is_2_5_radps() -> None:
    assert SafetyConfig().max_wheel_target_radps == 2.5
    ts = _targets(ControllerConfig())
    assert max(max(abs(t.left_radps), abs(t.right_radps)) for t in ts) <= 2.5


def test_a_lower_maximum_is_honoured_exactly() -> None:
    cfg = ControllerConfig(safety=SafetyConfig(max_wheel_target_radps=1.0))
    ts = _targets(cfg)
    peak = max(max(abs(t.left_radps), abs(t.right_radps)) for t in ts)
    assert peak == 1.0  # reached (the law asks for more) and never exceeded


def test_hold_targets_are_capped_too() -> None:
    cfg = ControllerConfig(safety=SafetyConfig(max_wheel_target_radps=1.0))
    c = build_cascade(cfg)
    s, _ = c.hold(c.initial_state(), WheelSpeeds(3.0, -3.0), WheelSpeeds(0.0, 0.0))
    assert s.targets == WheelSpeeds(1.0, -1.0)
