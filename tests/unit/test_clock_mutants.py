"""The clocks' sleep never wakes before its deadline (``Clock.sleep_until``: "block until
deadline_ns"), down to the last nanosecond and over long sleeps. Real time and sleep are
replaced by a fake that moves only when slept on. Each test kills a surviving mutant."""

from __future__ import annotations

import pytest

from afc_embedded.runtime import clock as clock_mod
from afc_embedded.runtime.clock import MonotonicClock, ScaledClock


class FakeTime:
    """Stands in for the ``time`` module: monotonic nanoseconds that move only in sleep."""

    def __init__(self, t_ns: int) -> None:
        self.t_ns = t_ns
        self.sleeps: list[float] = []

    def monotonic_ns(self) -> int:
        return self.t_ns

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.t_ns += round(s * 1e9)


START = 7_000_000_000


@pytest.mark.parametrize("remaining_ns", [1, 10_000_000, 10_000_000_000])
def test_monotonic_clock_sleeps_until_the_deadline(
    monkeypatch: pytest.MonkeyPatch, remaining_ns: int
) -> None:
    fake = FakeTime(START)
    monkeypatch.setattr(clock_mod, "time", fake)
    clock = MonotonicClock()
    deadline = START + remaining_ns
    clock.sleep_until(deadline)
    assert clock.now_ns() == deadline  # 1 ns short is early; 10 s asks for exactly 10.0 s
    assert fake.sleeps == [remaining_ns / 1e9]
    clock.sleep_until(deadline - 5)  # a past deadline: no sleep
    assert fake.sleeps == [remaining_ns / 1e9]


@pytest.mark.parametrize("scale", [1.0, 3.0])
def test_scaled_clock_wakes_at_the_last_wall_nanosecond(scale: float) -> None:
    fake = FakeTime(START)
    clock = ScaledClock(scale, fake.monotonic_ns, fake.sleep)
    deadline = START + 1_000_000  # 1 ms of node time
    fake.t_ns = clock.wall_at(deadline) - 1  # one wall nanosecond before it
    assert clock.now_ns() < deadline
    clock.sleep_until(deadline)
    assert fake.sleeps == [1e-9]
    assert clock.now_ns() == deadline


@pytest.mark.parametrize("scale", [1.0, 3.0])
def test_scaled_clock_long_sleep_is_not_cut_short(scale: float) -> None:
    fake = FakeTime(START)
    clock = ScaledClock(scale, fake.monotonic_ns, fake.sleep)
    deadline = START + 10_000_000_000  # 10 s of node time = 10 s x scale of wall time
    clock.sleep_until(deadline)
    assert fake.sleeps == [10.0 * scale]
    assert clock.now_ns() == deadline
