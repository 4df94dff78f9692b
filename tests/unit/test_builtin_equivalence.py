"""The tick's written-out min()/max() give what the builtins give, for every float: NaN,
infinities, signed zeros and ties included (the value, its sign and its type)."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from afc_embedded.control.cascade import _clamp
from afc_embedded.control.limits import clamp
from afc_embedded.control.types import WheelSpeeds
from afc_embedded.runtime.controller_node import _clip
from afc_embedded.runtime.plausibility import PlausibilityState, Verdict, check_sample
from afc_embedded.runtime.resume import ReferenceClock
from tests.unit.test_plausibility import DT, P

ANY = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from(
    [0.0, -0.0, 24.0, -24.0, 24, -24, 8, math.nan, math.inf, -math.inf]
)
LIMITS = st.floats(min_value=0.0, max_value=1e6) | st.sampled_from([24, 8, 32.0, math.pi])


def _same(a: float, b: float) -> bool:
    """Equal as the bus would see them and as Python would: type, NaN-ness, sign, value."""
    if type(a) is not type(b):
        return False
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


@given(ANY, LIMITS)
def test_limit_is_max_of_min(x: float, lim: float) -> None:
    assert _same(clamp(x, lim), max(-lim, min(lim, x)))


@given(ANY, LIMITS)
def test_clip_is_zero_for_non_finite_else_max_of_min(x: float, lim: float) -> None:
    want = max(-lim, min(lim, x)) if math.isfinite(x) else 0.0
    assert _same(_clip(x, lim), want)


def test_a_tie_returns_the_limit_itself_as_the_builtins_do() -> None:
    # An integer limit from a TOML file: the builtins return that int at a tie.
    assert type(clamp(24.0, 24)) is int and type(clamp(-24.0, 24)) is int
    assert type(clamp(24, 24.0)) is float


@given(ANY, ANY, LIMITS)
def test_cascade_clamp_is_max_of_min(left: float, right: float, lim: float) -> None:
    got = _clamp(WheelSpeeds(left, right), lim)
    assert _same(got.left_radps, max(-lim, min(lim, left)))
    assert _same(got.right_radps, max(-lim, min(lim, right)))


@given(ANY)
def test_reference_clock_is_max_and_min(elapsed: float) -> None:
    clock = ReferenceClock(tau0_s=1.0, ramp_s=2.0)
    e = max(0.0, elapsed)
    want_tau = 1.0 + 0.5 * e * e / 2.0 if e < 2.0 else 1.0 + 0.5 * 2.0 + (e - 2.0)
    assert _same(clock.tau(elapsed), want_tau)
    assert _same(clock.rate(elapsed), min(1.0, max(0.0, elapsed) / 2.0))


def test_plausibility_acceleration_takes_the_builtin_max_of_the_two_wheels() -> None:
    # max(a, b) keeps a unless b > a: with a NaN in the remembered sample the order decides
    # (a state the node never stores; the rule is the builtin's all the same).
    def verdict(last: tuple[float, float], wheels: tuple[float, float]) -> Verdict:
        return check_sample(P, PlausibilityState(last), wheels, DT, None, (0.0, 0.0))[1]

    assert verdict((math.nan, 0.0), (0.0, 5.0)) is Verdict.OK  # max(nan, 5) is nan
    assert verdict((0.0, math.nan), (5.0, 0.0)) is Verdict.ACCELERATION  # max(5, nan) is 5
    assert verdict((1.0, 1.0), (1.0, 1.0 + 61.0 * DT)) is Verdict.ACCELERATION
    assert verdict((1.0, 1.0), (1.0 + 61.0 * DT, 1.0)) is Verdict.ACCELERATION
