"""The controlled stop's targets and its time bound, pure, with the documented figures."""

from __future__ import annotations

import pytest

from afc_embedded.config import SafetyConfig
from afc_embedded.control.types import WheelSpeeds
from afc_embedded.runtime.stop_ramp import ramp_done, ramp_targets, start_ramp

MS = 1_000_000
R = 0.30


def _ramp(left: float = 1.2, right: float = 1.0, t0: int = 5 * MS):  # type: ignore[no-untyped-def]
    # 1.0 m/s^2, margin 0.3 s, targets capped at 2.5 rad/s: the documented defaults.
    return start_ramp(t0, WheelSpeeds(left, right), 1.0, R, 0.3, 2.5)


def test_documented_defaults() -> None:
    s = SafetyConfig()
    assert (s.safe_stop_decel_mps2, s.stop_ramp_margin_s, s.max_wheel_target_radps) == (
        1.0,
        0.3,
        2.5,
    )


def test_targets_fall_at_the_configured_deceleration_in_clock_time() -> None:
    r = _ramp()
    assert ramp_targets(r, 5 * MS) == WheelSpeeds(1.2, 1.0)
    # 1 m/s^2 at r = 0.3 m is 3.333 rad/s^2 on each wheel: 0.0333 rad/s per 10 ms.
    t = ramp_targets(r, 15 * MS)
    assert t.left_radps == pytest.approx(1.2 - 1.0 / 0.3 * 0.010)
    assert t.right_radps == pytest.approx(1.0 - 1.0 / 0.3 * 0.010)
    # A late tick (25 ms after the stop) sees the target of its own time, not of a count.
    t = ramp_targets(r, 30 * MS)
    assert t.left_radps == pytest.approx(1.2 - 1.0 / 0.3 * 0.025)


def test_targets_reach_zero_and_stay_there() -> None:
    r = _ramp(-1.2, 0.6)
    t = ramp_targets(r, 5 * MS + round(0.18 * 1e9))  # 0.6 / 3.333 = 0.18 s
    assert t.right_radps == 0.0
    assert t.left_radps == pytest.approx(-1.2 + 0.6)
    assert ramp_targets(r, 10**10) == WheelSpeeds(0.0, 0.0)


def test_start_is_capped_at_the_maximum_target() -> None:
    r = start_ramp(0, WheelSpeeds(5.0, -5.0), 1.0, R, 0.3, 2.5)
    assert (r.left0_radps, r.right0_radps) == (2.5, -2.5)


def test_time_bound_is_v0_over_decel_plus_margin() -> None:
    r = _ramp()  # v0 = 1.2 rad/s x 0.3 m = 0.36 m/s -> 0.36 s + 0.3 s
    assert r.bound_ns == round((0.36 + 0.3) * 1e9)
    moving = WheelSpeeds(1.0, 1.0)  # encoders that never show the chair slowing
    assert not ramp_done(r, 5 * MS + r.bound_ns - 1, moving)
    assert ramp_done(r, 5 * MS + r.bound_ns, moving)


def test_done_at_standstill_only_once_the_targets_are_zero() -> None:
    r = _ramp()
    still = WheelSpeeds(0.05, -0.05)
    assert not ramp_done(r, 5 * MS + 100 * MS, still)  # targets still above zero
    t_zero = 5 * MS + round(0.36 / 1.0 * 1e9) + MS
    assert ramp_done(r, t_zero, still)
    # 0.1 rad/s is not standstill.
    assert not ramp_done(r, t_zero, WheelSpeeds(0.1, 0.0))
    assert ramp_done(r, t_zero, WheelSpeeds(0.099, 0.0))


def test_time_bound_divides_by_the_deceleration() -> None:
    # 2.0 m/s^2 from 0.36 m/s: 0.18 s + 0.3 s (a product would give 1.02 s).
    r = start_ramp(0, WheelSpeeds(1.2, 1.0), 2.0, R, 0.3, 2.5)
    assert r.bound_ns == round((0.18 + 0.3) * 1e9)
