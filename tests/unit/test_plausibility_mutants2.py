"""Plausibility edges found by the mutation run: a yaw-rate disagreement of exactly the
0.25 rad/s tolerance is tolerated, and when the measured interval and its alternative fit
the previous sample equally well, the measured one is kept."""

from __future__ import annotations

from afc_embedded.runtime.plausibility import PlausibilityState, Verdict, check_sample

from .test_plausibility import P


def test_a_yaw_difference_of_exactly_the_tolerance_never_trips() -> None:
    s = PlausibilityState()
    for _ in range(30):  # 0.3 s, three times the 0.10 s persistence
        s, v = check_sample(P, s, (0.0, 0.0), 0.01, 0.25, (0.0, 0.0))
        assert v is Verdict.OK
        assert s.yaw_bad_s == 0.0


def test_on_a_tie_the_measured_interval_is_remembered() -> None:
    # 1 rad/s over the measured 0.25 s, after 3 rad/s: 8 rad/s^2. Over the alternative
    # 0.125 s the same counts are 2 rad/s: also 8 rad/s^2. No better fit: keep 1 rad/s.
    s0 = PlausibilityState(last_wheels=(3.0, 3.0))
    s, v = check_sample(P, s0, (1.0, 1.0), 0.25, None, (0.0, 0.0), (0.125,))
    assert v is Verdict.OK
    assert s.last_wheels == (1.0, 1.0)
    _, v = check_sample(P, s, (1.0, 1.0), 0.01, None, (0.0, 0.0))
    assert v is Verdict.OK
