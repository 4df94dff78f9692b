"""Speed supervision: the cascade never commands a wheel target above the configured maximum
(2.5 rad/s by default), however far the reference runs ahead."""

from __future__ import annotations

import math
from typing import Any

import pytest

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


# ---------------- A5: the body speed within the route's planned top speed x 1.05 (default)
PLAN_MARGIN = 0.05  # docs/safety.md A5, stated here


def _bodies(cfg: ControllerConfig, v_plan: float, ahead_m: float) -> list[float]:
    """Commanded body speeds while a reference ``ahead_m`` away (straight ahead, or behind
    for a negative value) keeps the law asking for more than the route's plan."""
    c = build_cascade(cfg)
    s = c.initial_state()
    ref = ReferenceSample(0.0, ahead_m, 0.0, 0.0, 0.3, 0.0, v_plan_max_mps=v_plan)
    meas = Measured(Pose(0.0, 0.0, 0.0), 0.0, 0.0)
    out = []
    for _ in range(400):  # 4 s: the limiter's ramp has long reached the cap
        s, _volts, _status = c.step(s, ref, meas, WheelSpeeds(0.0, 0.0))
        out.append(s.body.v_mps)
    return out


def test_the_default_margin_over_the_planned_top_speed_is_5_percent() -> None:
    assert SafetyConfig().plan_speed_margin == PLAN_MARGIN
    vs = _bodies(ControllerConfig(), 0.3, 5.0)
    assert max(vs) == 0.3 * (1.0 + PLAN_MARGIN)  # reached and never exceeded


class _Asks:
    """An outer law that asks for one fixed body command, whatever the reference."""

    def __init__(self, v: float) -> None:
        self.v = v

    def initial_state(self) -> None:
        return None

    def step(self, s: None, ref: object, meas: object, dt: float) -> tuple[None, Any, Any]:
        from afc_embedded.control.types import BodyCommand, LawStatus

        return None, BodyCommand(self.v, 0.1), LawStatus()

    def engage(self, body: object) -> None:
        return None


def _asked(v: float, v_plan: float, margin: float = PLAN_MARGIN) -> tuple[float, int]:
    """The body speed a cascade commands after 4 s of a law asking for ``v``, and the
    clamped count of the last step."""
    from afc_embedded.control.cascade import TrackingCascade
    from afc_embedded.control.inner_pid import SingularPerturbationPid

    c = TrackingCascade(_Asks(v), SingularPerturbationPid(), 0.3, 0.3, 0.01, 1,
                        plan_speed_margin=margin)  # fmt: skip
    s = c.initial_state()
    ref = ReferenceSample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, v_plan_max_mps=v_plan)
    meas = Measured(Pose(0.0, 0.0, 0.0), 0.0, 0.0)
    st: Any = None
    for _ in range(400):
        s, _volts, st = c.step(s, ref, meas, WheelSpeeds(0.0, 0.0))
    return s.body.v_mps, st.clamped


@pytest.mark.parametrize(("asked", "expected"), [(0.5, 0.315), (-0.45, -0.315), (0.2, 0.2)])
def test_the_law_s_request_is_capped_both_ways_and_counted(asked: float, expected: float) -> None:
    v, clamped = _asked(asked, 0.3)
    assert v == pytest.approx(expected, abs=1e-12)
    # One more clamp than the same request without a plan (the inner loops saturate too:
    # the wheels stand still here).
    base = _asked(asked, math.inf)[1]
    assert clamped == base + (0 if asked == 0.2 else 1)


def test_a_configured_margin_of_zero_caps_at_the_plan_itself() -> None:
    assert _asked(0.5, 0.3, margin=0.0)[0] == pytest.approx(0.3, abs=1e-12)


def test_a_non_finite_request_is_not_turned_into_the_cap() -> None:
    # The limiter turns a NaN request into a stop; the cap must not make it a full speed.
    assert _asked(math.nan, 0.3)[0] == 0.0


def test_every_sample_of_a_route_carries_its_planned_top_speed() -> None:
    from afc_embedded.runtime.trajectories import TrajectoryProvider

    traj = TrajectoryProvider(ControllerConfig()).default
    for t in (-1.0, 0.0, 10.0, traj.duration_s, traj.duration_s + 5.0):
        assert traj.sample(t).v_plan_max_mps == traj.v_max_mps


@pytest.mark.parametrize("bad", [-0.01, 1.5, math.nan, math.inf, True, "0.05"])
def test_a_bad_margin_is_refused_naming_the_key(bad: object) -> None:
    from afc_embedded.errors import ConfigError

    with pytest.raises(ConfigError, match=r"safety\.plan_speed_margin: expected a number"):
        ControllerConfig(safety=SafetyConfig(plan_speed_margin=bad)).validate("chair.toml")  # type: ignore[arg-type]


def test_a_margin_of_zero_is_accepted() -> None:
    ControllerConfig(safety=SafetyConfig(plan_speed_margin=0.0)).validate("chair.toml")
