"""Feedback whose interval is inferred from receive times (CiA 402, ODrive) may be one
period off when a sender or the controller runs late: the acceleration bound (60 rad/s^2)
allows for that one period, and nothing more.

Measured in the socketcan tier (CiA 402 drives, a CPU hog on the host): the chair stopped
with "wheel acceleration above the physical limit" while driving at about 1.2 rad/s.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from afc_embedded.runtime.plausibility import (
    PlausibilityState,
    Verdict,
    check_sample,
    inexact_alternative,
)
from tests.unit.test_plausibility import P as DEFAULTS

# The documented defaults, behind a velocity drive (the commands are wheel-speed targets).
P = replace(DEFAULTS, speed_command=True)
T = 0.01
V = 1.5  # rad/s, both wheels: straight driving
CMD = (V, V)


def _run(samples: list[tuple[float, int, tuple[float, ...]]]) -> list[Verdict]:
    """samples: (angle travelled by each wheel, inferred periods, other intervals)."""
    s = PlausibilityState((V, V))
    out = []
    for angle, steps, alt in samples:
        dt = steps * T
        s, v = check_sample(P, s, (angle / dt, angle / dt), dt, 0.0, CMD, alt)
        out.append(v)
    return out


def _alt(steps: int) -> tuple[float, ...]:
    return (inexact_alternative(steps) * T,)


def test_a_late_controller_tick_one_period_counted_as_two() -> None:
    # One period of motion (V T) seen over two periods, then the next period as one.
    seq = [(V * T, 1), (V * T, 2), (V * T, 1), (V * T, 1)]
    assert _run([(a, n, _alt(n)) for a, n in seq]) == [Verdict.OK] * 4
    # Without the allowance the same samples stop the chair: the bound can fail here.
    assert Verdict.ACCELERATION in _run([(a, n, ()) for a, n in seq])


def test_a_sender_catching_up_two_periods_in_one_frame() -> None:
    seq = [(V * T, 1), (2 * V * T, 1), (V * T, 1), (V * T, 1)]
    assert _run([(a, n, _alt(n)) for a, n in seq]) == [Verdict.OK] * 4
    assert Verdict.ACCELERATION in _run([(a, n, ()) for a, n in seq])


@pytest.mark.parametrize(
    "angle",
    [
        0.0,  # frozen at 1.5 rad/s: 0 over two periods is still 75 rad/s^2
        -1.5 * 0.01,  # reversed
        1.5 * 0.01 + 0.05,  # a jump of 0.05 rad (6.5 rad/s: under the speed limit)
    ],
)
def test_frozen_reversed_or_jumping_still_break_the_bound(angle: float) -> None:
    assert _run([(V * T, 1, _alt(1)), (angle, 1, _alt(1))])[-1] is Verdict.ACCELERATION


def test_the_alternatives_are_one_period_less_or_two_for_one() -> None:
    assert [inexact_alternative(n) for n in (1, 2, 3, 7)] == [2, 1, 2, 6]


def test_the_allowance_is_one_period_not_two() -> None:
    # A third of the motion over the inferred period (an error of two periods): caught.
    v = 3.0
    s = PlausibilityState((v, v))
    dt = 3 * T
    angle = v * T  # one period of motion, inferred as three
    _, verdict = check_sample(P, s, (angle / dt, angle / dt), dt, 0.0, (v, v), _alt(3))
    assert verdict is Verdict.ACCELERATION


def test_the_best_fitting_speeds_are_remembered() -> None:
    s = PlausibilityState((V, V))
    s, v = check_sample(P, s, (V / 2, V / 2), 2 * T, 0.0, CMD, (T, 3 * T))
    assert v is Verdict.OK
    assert s.last_wheels == pytest.approx((V, V))  # as if the interval had been one period
    s, v = check_sample(P, s, (V / 2, V / 2), 2 * T, 0.0, CMD, ())
    assert s.last_wheels == (V / 2, V / 2)  # an exact interval is taken as it is


def _node_trips(exact: bool) -> int:
    """The controller node fed one late tick's sample (one period of counts, two periods
    inferred) at about 1.5 rad/s; the plausibility trips it counted."""
    from afc_embedded.drives.base import WheelSample
    from sim_plant.harness import ClosedLoop, LoopOptions

    loop = ClosedLoop(LoopOptions(duration_s=0.1))
    try:
        node = loop.controller
        ms = 1_000_000
        c = 80  # counts per 10 ms: 80 x 2 pi / 32768 / 0.01 s = 1.53 rad/s
        feed = [(0, 0, 1), (10, c, 1), (20, 2 * c, 1), (40, 3 * c, 2), (50, 4 * c, 1)]
        for t, counts, steps in feed:
            node._on_encoders(WheelSample((counts, counts), steps, exact=exact), t * ms)
        return node.counters.plausibility
    finally:
        loop.close()


def test_the_node_allows_the_period_only_for_inexact_intervals() -> None:
    assert _node_trips(exact=False) == 0
    assert _node_trips(exact=True) >= 1  # an E2E counter's interval is taken as it is
