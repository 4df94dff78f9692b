"""The plausibility monitor's memory: what it keeps from one sample to the next (mutation
testing found it unchecked), and a sample with no elapsed time."""

from __future__ import annotations

from afc_embedded.runtime.plausibility import PlausibilityState, Verdict, check_sample

from .test_plausibility import P

DT = 0.01


def test_each_sample_is_remembered_for_the_next_acceleration_check() -> None:
    s, v = check_sample(P, PlausibilityState(), (1.0, 1.0), DT, 0.0, (5.0, 5.0))
    assert v is Verdict.OK and s.last_wheels == (1.0, 1.0)
    # 1.0 -> 0.0 rad/s in 10 ms: 100 rad/s^2, above the 60 rad/s^2 bound.
    _, v = check_sample(P, s, (0.0, 0.0), DT, 0.0, (0.0, 0.0))
    assert v is Verdict.ACCELERATION


def test_an_overspeed_sample_keeps_the_timers_and_is_remembered() -> None:
    s0 = PlausibilityState((7.9, 7.9), 0.05, (0.1, 0.12))
    s, v = check_sample(P, s0, (8.1, 8.1), DT, 0.0, (5.0, 5.0))
    assert v is Verdict.OVERSPEED
    assert s == PlausibilityState((8.1, 8.1), 0.05, (0.1, 0.12))


def test_a_sample_with_no_elapsed_time_is_no_acceleration() -> None:
    s = PlausibilityState(last_wheels=(1.0, 1.0))
    _, v = check_sample(P, s, (1.5, 1.5), 0.0, 0.0, (5.0, 5.0))
    assert v is Verdict.OK


def test_velocity_drive_wheel_following_its_target_is_ok() -> None:
    """Behind a velocity drive a wheel at its 0.6 rad/s target is neither stalled nor
    turning against it (the product of speed and target is positive, not "small")."""
    from dataclasses import replace

    pv = replace(P, speed_command=True)
    s = PlausibilityState()
    for _ in range(50):
        s, v = check_sample(pv, s, (0.6, 0.6), DT, 0.0, (0.6, 0.6))
        assert v is Verdict.OK
