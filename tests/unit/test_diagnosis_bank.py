"""The diagnosis bank on synthetic drives: each hypothesis's decision, hysteresis, gating.

The drive is a chair weaving at about 0.5 m/s; encoder counts are floor-quantised at 32768
counts per turn and the gyro is the true yaw rate plus white noise, as on the simulated
chair. Faults change the true rolling radius (a flat: exponential loss, a bump: one raise per
motor-shaft turn), or the gyro (a bias step), or the encoder (a spike).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable

import numpy as np
import pytest

from afc_embedded.estimation.diagnosis import BankParams, DiagnosisBank
from afc_embedded.estimation.hypotheses import Hypothesis

DT = 0.01
R0 = 0.30
B = 0.30
CPR = 32768
N_SHAFT = 32.0
ONSET = 10.0


def no_fault(t: float, theta: float) -> float:
    return R0


def flat(t: float, theta: float) -> float:
    return R0 if t < ONSET else R0 - 0.04 * (1.0 - math.exp(-(t - ONSET) / 5.0))


def bump(t: float, theta: float) -> float:
    return R0 if t < ONSET else R0 + 0.015 * 0.5 * (1.0 - math.cos(N_SHAFT * theta))


RadiusFn = Callable[[float, float], float]


def drive(
    seconds: float,
    left: RadiusFn = no_fault,
    right: RadiusFn = no_fault,
    bias: Callable[[float], float] = lambda t: 0.0,
    spike: Callable[[int], int] = lambda k: 0,
    seed: int = 1,
) -> list[tuple[tuple[int, int], float, float]]:
    """(counts, gyro, t) per 10 ms tick; standing still for the first 0.5 s."""
    rng = random.Random(seed)
    th_l = th_r = 0.0
    out = []
    for k in range(int(seconds / DT)):
        t = k * DT
        moving = t >= 0.5
        v = (0.5 + 0.1 * math.sin(0.3 * t)) if moving else 0.0
        w = (0.6 * math.sin(0.5 * t)) if moving else 0.0
        r_l, r_r = left(t, th_l), right(t, th_r)  # radius at the start of the tick
        om_l = (v - B * w) / r_l
        om_r = (v + B * w) / r_r
        th_l += om_l * DT
        th_r += om_r * DT
        yaw = (right(t, th_r) * om_r - left(t, th_l) * om_l) / (2 * B)
        gyro = yaw + bias(t) + rng.gauss(0.0, 0.002)
        scale = CPR / (2 * math.pi)
        counts = (math.floor(th_l * scale) + spike(k), math.floor(th_r * scale))
        out.append(((counts[0] % (1 << 24), counts[1] % (1 << 24)), gyro, t))
    return out


def run_bank(
    data: list[tuple[tuple[int, int], float, float]], p: BankParams | None = None
) -> tuple[DiagnosisBank, list[tuple[float, Hypothesis]]]:
    bank = DiagnosisBank(p)
    decisions = []
    for counts, gyro, t in data:
        out = bank.step(counts, gyro)
        decisions.append((t, out.hypothesis))
    return bank, decisions


def changes(decisions: list[tuple[float, Hypothesis]]) -> list[tuple[float, Hypothesis]]:
    out = []
    prev = Hypothesis.NOMINAL
    for t, h in decisions:
        if h is not prev:
            out.append((t, h))
            prev = h
    return out


def test_fault_free_stays_nominal_on_every_seed() -> None:
    for seed in range(1, 4):
        bank, dec = run_bank(drive(40.0, seed=seed))
        assert changes(dec) == [], f"seed {seed}"
        out = bank.output
        assert abs(out.radius_left_m - R0) < 0.002 and abs(out.radius_right_m - R0) < 0.002
        assert sum(out.probabilities) == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("left", "right", "want", "limit_s"),
    [
        (flat, no_fault, Hypothesis.FLAT_LEFT, 5.0),
        (no_fault, flat, Hypothesis.FLAT_RIGHT, 5.0),
        (bump, no_fault, Hypothesis.BUMP_LEFT, 3.0),
        (no_fault, bump, Hypothesis.BUMP_RIGHT, 3.0),
    ],
)
def test_names_the_fault_and_the_wheel_once_and_for_good(
    left: RadiusFn, right: RadiusFn, want: Hypothesis, limit_s: float
) -> None:
    _bank, dec = run_bank(drive(40.0, left, right))
    ch = changes(dec)
    # Hysteresis: one decision, taken once, and held to the end (no flapping).
    assert [h for _, h in ch] == [want], ch
    assert ch[0][0] - ONSET <= limit_s
    assert dec[-1][1] is want


def test_flat_radius_estimate_follows_the_tyre() -> None:
    bank, _ = run_bank(drive(40.0, flat, no_fault))
    true_left = flat(40.0, 0.0)
    assert bank.output.radius_left_m == pytest.approx(true_left, abs=0.002)
    assert bank.output.radius_right_m == pytest.approx(R0, abs=0.002)


def test_gyro_bias_is_not_a_tyre_fault() -> None:
    bank, dec = run_bank(drive(40.0, bias=lambda t: 0.05 if t >= ONSET else 0.0))
    named = {h for _, h in changes(dec)}
    assert not any(h.is_tyre_fault for h in named), named
    assert dec[-1][1] in (Hypothesis.NOMINAL, Hypothesis.UNAVAILABLE)
    assert bank.output.gyro_bias_radps == pytest.approx(0.05, abs=0.005)


def test_encoder_spikes_are_gated_not_diagnosed() -> None:
    rng = random.Random(3)
    spikes = {k for k in range(int(ONSET / DT), 4000) if rng.random() < 0.02}

    def spike(k: int) -> int:
        return 1000 if k in spikes else 0

    bank, dec = run_bank(drive(40.0, spike=spike))
    assert not any(h.is_tyre_fault for _, h in changes(dec))
    assert bank.output.rows_gated > 0


def test_missing_samples_break_the_rows_but_not_the_bank() -> None:
    bank = DiagnosisBank()
    for i, (counts, gyro, _) in enumerate(drive(20.0)):
        bank.step(None if i % 7 == 0 else counts, None if i % 11 == 0 else gyro)
    assert bank.output.hypothesis is Hypothesis.NOMINAL
    assert bank.output.rows_used > 0
    assert math.isfinite(bank.output.radius_left_m)


def test_probabilities_never_collapse_below_the_floor() -> None:
    p = BankParams()
    bank, _ = run_bank(drive(30.0, flat, no_fault), p)
    mu = np.array(bank.output.probabilities)
    assert mu.min() >= p.probability_floor * 0.99
    assert mu.sum() == pytest.approx(1.0)


def test_non_finite_gyro_is_ignored() -> None:
    bank = DiagnosisBank()
    data = drive(5.0)
    for counts, _gyro, _ in data:
        bank.step(counts, math.nan)
    assert bank.output.rows_used == 0
    assert bank.output.hypothesis is Hypothesis.NOMINAL


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("rows_per_update", 0, "rows_per_update"),
        ("decide_probability", 0.3, "decide_probability"),
        ("dwell_s", -1.0, "dwell_s"),
        ("radius_flat_m", math.inf, "radius_flat_m"),
        ("gyro_heading_weight", 1.5, "gyro_heading_weight"),
    ],
)
def test_bad_parameters_are_named(field: str, value: float, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        BankParams(**{field: value})  # type: ignore[arg-type]


def _bias_spread(bank: DiagnosisBank) -> float:
    """Largest distance of a fault filter's gyro-zero estimate from the calibration's."""
    cal = float(bank._calibration[6])
    return max(abs(float(kf.x[6, 0]) - cal) for kf in bank._filters[1:])


def test_no_fault_filter_moves_the_shared_gyro_zero_beyond_2_mrad_s() -> None:
    # While a flat verdict holds, the flat wheel goes on deflating; a filter that cannot
    # follow it on the radius would explain it by a gyro zero of its own (documented bound:
    # 2 mrad/s from the calibration's, outside the 3 s after a step). Without the bound the
    # same run shows a spread over 2 mrad/s, so this run does exercise it.
    data = drive(60.0, no_fault, flat, seed=5)
    for spread_param, within in ((1.0, False), (None, True)):
        p = BankParams() if spread_param is None else BankParams(bias_spread_radps=spread_param)
        bank = DiagnosisBank(p)
        worst = 0.0
        for counts, gyro, t in data:
            bank.step(counts, gyro)
            if t > ONSET + 8.0:  # the flat is named and held; no step is contested
                worst = max(worst, _bias_spread(bank))
        assert (worst <= 2.0e-3 + 1e-12) is within, (spread_param, worst)
