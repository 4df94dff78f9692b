"""The command-vs-motion check behind a velocity drive: the command is a wheel-speed target
(rad/s), large from 0.5 rad/s (the documented ``effort_speed_radps``), 0.20 s persistence."""

from __future__ import annotations

from dataclasses import replace

from afc_embedded.config import SafetyConfig
from afc_embedded.runtime.plausibility import PlausibilityState, Verdict, check_sample

from .test_plausibility import P as VOLTS

P = replace(VOLTS, speed_command=True)
DT = 0.01


def _run(wheels: tuple[float, float], target: tuple[float, float], n: int) -> list[Verdict]:
    s, out = PlausibilityState(), []
    for _ in range(n):
        s, v = check_sample(P, s, wheels, DT, None, target)
        out.append(v)
    return out


def test_documented_default_is_0_5_radps() -> None:
    assert SafetyConfig().effort_speed_radps == 0.5
    assert P.effort_speed_radps == 0.5


def test_still_wheel_under_a_0_5_radps_target_stalls_after_200_ms() -> None:
    v = _run((0.0, 0.0), (0.5, 0.5), 20)
    assert v[:19] == [Verdict.OK] * 19 and v[19] is Verdict.STALLED


def test_below_0_5_radps_a_still_wheel_is_not_stalled() -> None:
    assert set(_run((0.0, 0.0), (0.49, 0.49), 50)) == {Verdict.OK}


def test_wheel_turning_against_the_target() -> None:
    v = _run((-0.3, -0.3), (0.6, 0.6), 20)
    assert v[:19] == [Verdict.OK] * 19 and v[19] is Verdict.REVERSED


def test_a_velocity_target_is_not_compared_with_volts() -> None:
    """The same 0.5 rad/s target read as volts (a voltage drive) is no large command."""
    s, out = PlausibilityState(), []
    for _ in range(50):
        s, v = check_sample(VOLTS, s, (0.0, 0.0), DT, None, (0.5, 0.5))
        out.append(v)
    assert set(out) == {Verdict.OK}
    # ... and 12 (a voltage) as a velocity target is large as well: both trip.
    assert _run((0.0, 0.0), (12.0, 12.0), 20)[-1] is Verdict.STALLED
