"""The encoder plausibility monitor, pure: each check with its documented threshold."""

from __future__ import annotations

from collections.abc import Sequence

import pytest

from afc_embedded.config import SafetyConfig
from afc_embedded.runtime.plausibility import (
    PlausibilityParams,
    PlausibilityState,
    Verdict,
    check_sample,
)

# The documented defaults (docs/safety.md), stated literally.
P = PlausibilityParams(
    wheel_radius_m=0.30,
    half_track_m=0.30,
    max_wheel_speed_radps=8.0,
    max_wheel_accel_radps2=60.0,
    yaw_rate_tolerance_radps=0.25,
    yaw_rate_persist_s=0.10,
    effort_volts=12.0,
    stall_speed_radps=0.2,
    effort_persist_s=0.20,
    effort_speed_radps=0.5,
    speed_command=False,
)
DT = 0.01


def test_documented_defaults_are_the_config_defaults() -> None:
    s = SafetyConfig()
    assert (
        s.max_wheel_speed_radps,
        s.max_wheel_accel_radps2,
        s.yaw_rate_tolerance_radps,
        s.yaw_rate_persist_s,
        s.effort_volts,
        s.stall_speed_radps,
        s.effort_persist_s,
    ) == (8.0, 60.0, 0.25, 0.10, 12.0, 0.2, 0.20)


def _run(
    samples: Sequence[tuple[tuple[float, float], float | None, tuple[float, float]]],
    state: PlausibilityState | None = None,
) -> list[Verdict]:
    s = state or PlausibilityState()
    out = []
    for wheels, gyro, volts in samples:
        s, v = check_sample(P, s, wheels, DT, gyro, volts)
        out.append(v)
    return out


def test_consistent_straight_driving_is_ok() -> None:
    v = _run([((1.2, 1.2), 0.0, (5.0, 5.0))] * 100)
    assert set(v) == {Verdict.OK}


def test_turning_consistent_with_the_gyro_is_ok() -> None:
    # (wr - wl) r / 2b = (1.4 - 1.0) * 0.3 / 0.6 = 0.2 rad/s
    assert set(_run([((1.0, 1.4), 0.2, (5.0, 5.0))] * 50)) == {Verdict.OK}


@pytest.mark.parametrize(("speed", "verdict"), [(8.0, Verdict.OK), (8.01, Verdict.OVERSPEED)])
def test_speed_limit_8_radps(speed: float, verdict: Verdict) -> None:
    # Reached gradually (no acceleration trip), the gyro agrees (both wheels equal).
    s = PlausibilityState(last_wheels=(speed - 0.1, speed - 0.1))
    _, v = check_sample(P, s, (speed, speed), DT, 0.0, (0.0, 0.0))
    assert v is verdict


def test_non_finite_speed_is_overspeed() -> None:
    _, v = check_sample(P, PlausibilityState(), (float("nan"), 0.0), DT, 0.0, (0.0, 0.0))
    assert v is Verdict.OVERSPEED


@pytest.mark.parametrize(("dw", "verdict"), [(0.59, Verdict.OK), (0.61, Verdict.ACCELERATION)])
def test_acceleration_bound_60_radps2(dw: float, verdict: Verdict) -> None:
    # 60 rad/s^2 is 0.6 rad/s in 10 ms: 0.59 passes, 0.61 trips. Both wheels, gyro agrees.
    s = PlausibilityState(last_wheels=(1.0, 1.0))
    _, v = check_sample(P, s, (1.0 + dw, 1.0 + dw), DT, 0.0, (0.0, 0.0))
    assert v is verdict


def test_acceleration_uses_the_sample_interval() -> None:
    # The same change over two periods (a lost frame) is half the acceleration.
    s = PlausibilityState(last_wheels=(1.0, 1.0))
    _, v = check_sample(P, s, (1.9, 1.9), 2 * DT, 0.0, (0.0, 0.0))
    assert v is Verdict.OK
    _, v = check_sample(P, s, (2.3, 2.3), 2 * DT, 0.0, (0.0, 0.0))
    assert v is Verdict.ACCELERATION


def test_frozen_encoder_at_speed_trips_at_once() -> None:
    s = PlausibilityState(last_wheels=(1.2, 1.2))
    _, v = check_sample(P, s, (1.2, 0.0), DT, 0.0, (5.0, 5.0))
    assert v is Verdict.ACCELERATION


def test_yaw_disagreement_needs_10_periods_beyond_0_25() -> None:
    # A slow stuck right encoder: enc yaw = (0 - 0.6) * 0.5 = -0.3, gyro 0: off by 0.3.
    bad = ((0.6, 0.0), 0.0, (3.0, 3.0))
    v = _run([((0.6, 0.6), 0.0, (3.0, 3.0))] + [bad] * 10)
    assert v[:10] == [Verdict.OK] * 10  # 9 bad periods: 90 ms, not yet
    assert v[10] is Verdict.YAW_RATE  # the 10th: 100 ms


def test_yaw_tolerance_0_25_is_not_tripped_at_0_24() -> None:
    # enc yaw (1.48 - 1.0) * 0.5 = 0.24 against a gyro at 0
    assert set(_run([((1.0, 1.48), 0.0, (5.0, 5.0))] * 50)) == {Verdict.OK}


def test_yaw_timer_resets_when_they_agree_again() -> None:
    bad = ((0.6, 0.0), 0.0, (3.0, 3.0))
    good = ((0.6, 0.6), 0.0, (3.0, 3.0))
    v = _run([good] + ([bad] * 9 + [good]) * 5)
    assert set(v) == {Verdict.OK}


def test_no_gyro_skips_the_cross_check() -> None:
    assert set(_run([((0.6, 0.0), None, (3.0, 3.0))] * 50)) == {Verdict.OK}


def test_stalled_wheel_under_12_volts_for_200_ms() -> None:
    stalled = ((0.0, 0.0), 0.0, (12.0, 12.0))
    v = _run([stalled] * 20)
    assert v[:19] == [Verdict.OK] * 19
    assert v[19] is Verdict.STALLED


def test_below_12_volts_a_still_wheel_is_not_stalled() -> None:
    assert set(_run([((0.0, 0.0), 0.0, (11.9, 11.9))] * 50)) == {Verdict.OK}


def test_stall_speed_0_2_radps() -> None:
    # 0.2 rad/s counts as turning: not stalled.
    assert set(_run([((0.2, 0.2), 0.0, (12.0, 12.0))] * 50)) == {Verdict.OK}
    v = _run([((0.19, 0.19), 0.0, (12.0, 12.0))] * 20)
    assert v[-1] is Verdict.STALLED


def test_wheel_turning_against_a_large_command() -> None:
    # A sign-inverted encoder seen slowly: gyro agrees (both wheels reversed), volts forward.
    rev = ((-0.5, -0.5), 0.0, (12.0, 12.0))
    v = _run([rev] * 20)
    assert v[:19] == [Verdict.OK] * 19
    assert v[19] is Verdict.REVERSED


def test_effort_timer_resets() -> None:
    stalled = ((0.0, 0.0), 0.0, (12.0, 12.0))
    ok = ((0.0, 0.0), 0.0, (0.0, 0.0))
    assert set(_run(([stalled] * 19 + [ok]) * 4)) == {Verdict.OK}


def test_each_wheel_is_checked() -> None:
    v = _run([((1.0, 0.0), 0.5 * (0.0 - 1.0), (5.0, 12.0))] * 20)
    assert v[-1] is Verdict.STALLED
    v = _run([((0.0, 1.0), 0.5, (12.0, 5.0))] * 20)
    assert v[-1] is Verdict.STALLED
