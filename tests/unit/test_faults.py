"""Fault models: each fault's effect, combination, flags, sensor and frame faults."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np
import pytest

from sim_plant.faults import (
    FaultFlag,
    FaultSet,
    FaultSpec,
    FaultType,
    FrameAction,
    FrameFaultPlan,
    SensorState,
    Wheel,
)
from sim_plant.model import (
    ChairParams,
    PlantState,
    WheelEffects,
    encoder_counts,
    initial_state,
    nominal_effects,
    step,
)

P = ChairParams()
L, R, B = Wheel.LEFT, Wheel.RIGHT, Wheel.BOTH


def at(t: float, **kw: float) -> PlantState:
    return replace(initial_state(), t_s=t, **kw)


def run(fs: FaultSet, u: tuple[float, float], seconds: float) -> PlantState:
    s = initial_state()
    for _ in range(round(seconds / 0.01)):
        s = step(P, s, u, fs.effects, 0.01)
    return s


# -- physical faults --------------------------------------------------------------------


def test_flat_tyre_radius_decay() -> None:
    fs = FaultSet(P, (FaultSpec(type=FaultType.FLAT, wheel=L, amplitude=0.04, onset_s=20.0),))
    assert fs.effects(19.99, at(19.99)).radius_left_m == 0.30
    assert fs.effects(20.0, at(20.0)).radius_left_m == pytest.approx(0.30)
    e = fs.effects(25.0, at(25.0))
    assert e.radius_left_m == pytest.approx(0.26 + 0.04 / math.e, rel=1e-9)
    assert e.radius_right_m == 0.30
    assert fs.effects(100.0, at(100.0)).radius_left_m == pytest.approx(0.26, abs=1e-6)


def test_flat_tyre_custom_tau_and_right_wheel() -> None:
    spec = FaultSpec(type=FaultType.FLAT, wheel=R, amplitude=0.04, onset_s=1.0, tau_s=2.0)
    fs = FaultSet(P, (spec,))
    e = fs.effects(3.0, at(3.0))
    assert e.radius_right_m == pytest.approx(0.26 + 0.04 / math.e)
    assert e.radius_left_m == 0.30


def test_bump_follows_motor_shaft() -> None:
    fs = FaultSet(P, (FaultSpec(type=FaultType.BUMP, wheel=L, amplitude=0.015),))
    n = P.gear_ratio
    radii = []
    for k in range(200):
        th = k * 2 * math.pi / n / 50  # 4 shaft turns in 200 samples
        radii.append(fs.effects(1.0, at(1.0, theta_left_rad=th)).radius_left_m)
    assert max(radii) == pytest.approx(0.315, abs=1e-5)
    assert min(radii) == pytest.approx(0.300, abs=1e-9)
    assert all(0.3 - 1e-12 <= r <= 0.315 + 1e-12 for r in radii)
    # Peak once per shaft turn: half a shaft turn -> full raise.
    half = fs.effects(1.0, at(1.0, theta_left_rad=math.pi / n))
    assert half.radius_left_m == pytest.approx(0.315)
    assert fs.effects(1.0, at(1.0, theta_left_rad=2 * math.pi / n)).radius_left_m == (
        pytest.approx(0.300)
    )
    assert half.radius_right_m == 0.30


def test_bump_with_time_period() -> None:
    spec = FaultSpec(type=FaultType.BUMP, wheel=R, amplitude=0.015, onset_s=2.0, period_s=0.1)
    fs = FaultSet(P, (spec,))
    assert fs.effects(2.05, at(2.05)).radius_right_m == pytest.approx(0.315)
    assert fs.effects(2.10, at(2.10)).radius_right_m == pytest.approx(0.300)
    assert fs.effects(2.025, at(2.025)).radius_right_m == pytest.approx(0.3075)


def test_bump_changes_the_ride() -> None:
    fs = FaultSet(P, (FaultSpec(type=FaultType.BUMP, wheel=L, amplitude=0.015),))
    s = run(fs, (10.0, 10.0), 3.0)
    # The left wheel rolls further on average (mean raise a/2): the chair veers right.
    assert s.phi_rad < -0.02
    assert s.y_m < 0.0


def test_slip_reduces_distance_by_one_minus_s() -> None:
    base = run(FaultSet(P), (10.0, 10.0), 4.0)
    fs = FaultSet(P, (FaultSpec(type=FaultType.SLIP, wheel=B, amplitude=0.2),))
    slipped = run(fs, (10.0, 10.0), 4.0)
    assert slipped.x_m == pytest.approx(0.8 * base.x_m, rel=1e-9)
    # Slip is kept out of the wheel dynamics: the wheels spin the same.
    assert slipped.theta_left_rad == pytest.approx(base.theta_left_rad, rel=1e-12)


def test_slip_window_and_composition() -> None:
    specs = (
        FaultSpec(type=FaultType.SLIP, wheel=L, amplitude=0.1, onset_s=1.0, duration_s=2.0),
        FaultSpec(type=FaultType.SLIP, wheel=B, amplitude=0.2, onset_s=1.5, duration_s=1.0),
    )
    fs = FaultSet(P, specs)
    assert fs.effects(0.5, at(0.5)).slip_left == 0.0
    assert fs.effects(1.2, at(1.2)).slip_left == pytest.approx(0.1)
    e = fs.effects(2.0, at(2.0))
    assert e.slip_left == pytest.approx(1 - 0.9 * 0.8)
    assert e.slip_right == pytest.approx(0.2)
    assert fs.effects(3.0, at(3.0)).slip_left == 0.0  # window is [onset, onset + duration)


def test_fault_ends_at_once() -> None:
    spec = FaultSpec(type=FaultType.FLAT, wheel=L, amplitude=0.04, onset_s=28.0, duration_s=18.0)
    fs = FaultSet(P, (spec,))
    assert fs.effects(45.99, at(45.99)).radius_left_m < 0.27
    assert fs.effects(46.0, at(46.0)).radius_left_m == 0.30


def test_flat_and_bump_add() -> None:
    specs = (
        FaultSpec(type=FaultType.FLAT, wheel=L, amplitude=0.04, onset_s=0.0),
        FaultSpec(type=FaultType.BUMP, wheel=L, amplitude=0.015, period_s=1.0),
    )
    e = FaultSet(P, specs).effects(1000.5, at(1000.5))
    assert e.radius_left_m == pytest.approx(0.26 + 0.015)


def test_nominal_effects_object_reused() -> None:
    fs = FaultSet(P, (FaultSpec(type=FaultType.GYRO_BIAS, amplitude=0.1),))
    assert fs.effects(0.0, at(0.0)) is fs.effects(1.0, at(1.0))
    assert fs.effects(0.0, at(0.0)) == nominal_effects(P)


def test_blocked_wheel() -> None:
    fs = FaultSet(P, (FaultSpec(type=FaultType.BLOCKED, wheel=R, onset_s=0.5),))
    s = run(fs, (10.0, 10.0), 1.0)
    assert s.omega_right_radps == 0.0
    assert s.omega_left_radps > 0.5
    assert fs.active_flags(0.6) == FaultFlag.BLOCKED


# -- flags --------------------------------------------------------------------------------


def test_active_flags_bits() -> None:
    specs = (
        FaultSpec(type=FaultType.FLAT, wheel=L, onset_s=1.0, amplitude=0.04),
        FaultSpec(type=FaultType.FLAT, wheel=R, onset_s=2.0, amplitude=0.04),
        FaultSpec(type=FaultType.BUMP, wheel=B, onset_s=3.0, amplitude=0.01),
        FaultSpec(type=FaultType.SLIP, wheel=L, onset_s=4.0, amplitude=0.1),
        FaultSpec(type=FaultType.ENCODER_NOISE, wheel=L, onset_s=5.0, amplitude=1.0),
        FaultSpec(type=FaultType.GYRO_BIAS, onset_s=6.0, amplitude=-0.1),
        FaultSpec(type=FaultType.FRAME_DROP, onset_s=7.0, probability=0.5),
    )
    fs = FaultSet(P, specs)
    assert fs.active_flags(0.5) == 0
    assert fs.active_flags(1.5) == 0b1
    assert fs.active_flags(2.5) == 0b11
    assert fs.active_flags(3.5) == 0b1111
    assert fs.active_flags(4.5) == 0b11111
    assert fs.active_flags(5.5) == 0b111111
    assert fs.active_flags(6.5) == 0b1111111
    assert fs.active_flags(7.5) == 0xFF


# -- sensor faults -------------------------------------------------------------------------


def test_encoders_pass_through_without_faults() -> None:
    fs = FaultSet(P)
    s = at(1.0, theta_left_rad=3.0, theta_right_rad=-2.0)
    reading, sensor = fs.read_encoders(s, SensorState(), random.Random(0))
    assert reading == encoder_counts(P, s)
    assert sensor.last_counts == reading


def test_encoder_stuck_holds_last_good_reading() -> None:
    fs = FaultSet(P, (FaultSpec(type=FaultType.ENCODER_STUCK, wheel=R, onset_s=1.0),))
    rng = random.Random(0)
    sensor = SensorState()
    r0, sensor = fs.read_encoders(at(0.99, theta_left_rad=1.0, theta_right_rad=1.0), sensor, rng)
    r1, sensor = fs.read_encoders(at(1.0, theta_left_rad=2.0, theta_right_rad=2.0), sensor, rng)
    r2, sensor = fs.read_encoders(at(1.5, theta_left_rad=3.0, theta_right_rad=3.0), sensor, rng)
    assert r0 is not None and r1 is not None and r2 is not None
    assert r1[1] == r0[1] and r2[1] == r0[1]
    assert r2[0] == encoder_counts(P, at(1.5, theta_left_rad=3.0))[0]


def test_encoder_noise_spike_dropout() -> None:
    s = at(1.0, theta_left_rad=10.0, theta_right_rad=10.0)
    true = encoder_counts(P, s)
    noisy = FaultSet(P, (FaultSpec(type=FaultType.ENCODER_NOISE, wheel=L, amplitude=5.0),))
    rng = random.Random(1)
    diffs = []
    for _ in range(2000):
        r, _ = noisy.read_encoders(s, SensorState(), rng)
        assert r is not None and r[1] == true[1]
        diffs.append(r[0] - true[0])
    assert np.std(diffs) == pytest.approx(5.0, rel=0.1)

    spike = FaultSet(
        P,
        (FaultSpec(type=FaultType.ENCODER_SPIKE, wheel=B, amplitude=1000.0, probability=0.1),),
    )
    jumps = [spike.read_encoders(s, SensorState(), rng)[0] for _ in range(2000)]
    n_spikes = sum(1 for r in jumps if r is not None and r != true)
    assert 120 < n_spikes < 280
    assert all(r is not None and abs(r[0] - true[0]) in (0, 1000) for r in jumps)

    drop = FaultSet(P, (FaultSpec(type=FaultType.ENCODER_DROPOUT, wheel=L, probability=0.5),))
    outs = [drop.read_encoders(s, SensorState(), rng)[0] for _ in range(1000)]
    assert 400 < sum(o is None for o in outs) < 600


def test_gyro_noise_and_bias() -> None:
    s = at(1.0, omega_left_radps=-2.0, omega_right_radps=2.0)
    eff = nominal_effects(P)
    true_rate = 0.3 * 2.0 / 0.3
    rng = np.random.default_rng(5)
    clean = FaultSet(P)
    rates = [clean.read_gyro(s, eff, SensorState(), rng)[0] for _ in range(4000)]
    assert np.mean(rates) == pytest.approx(true_rate, abs=2e-4)
    assert np.std(rates) == pytest.approx(P.gyro_noise_radps, rel=0.1)
    biased = FaultSet(P, (FaultSpec(type=FaultType.GYRO_BIAS, amplitude=-0.05, onset_s=0.5),))
    rates = [biased.read_gyro(s, eff, SensorState(), rng)[0] for _ in range(4000)]
    assert np.mean(rates) == pytest.approx(true_rate - 0.05, abs=2e-4)


def test_gyro_sees_slip_and_flat() -> None:
    p = replace(P, gyro_noise_radps=0.0)
    s = at(1.0, omega_left_radps=5.0, omega_right_radps=5.0)
    eff = WheelEffects(0.26, 0.30, slip_right=0.1)
    rate, _ = FaultSet(p).read_gyro(s, eff, SensorState(), random.Random(0))
    assert rate == pytest.approx((0.9 * 0.30 * 5.0 - 0.26 * 5.0) / 0.6)


def test_gyro_stuck() -> None:
    p = replace(P, gyro_noise_radps=0.0)
    fs = FaultSet(p, (FaultSpec(type=FaultType.GYRO_STUCK, onset_s=1.0),))
    eff = nominal_effects(p)
    rng = random.Random(0)
    r0, sen = fs.read_gyro(at(0.9, omega_right_radps=1.0), eff, SensorState(), rng)
    r1, sen = fs.read_gyro(at(1.1, omega_right_radps=3.0), eff, sen, rng)
    assert r0 == pytest.approx(0.5) and r1 == r0


def test_sensor_reads_deterministic_for_seed() -> None:
    fs = FaultSet(P, (FaultSpec(type=FaultType.ENCODER_NOISE, wheel=B, amplitude=3.0),))
    s = at(1.0, theta_left_rad=1.0)

    def series(seed: int) -> list[object]:
        rng = random.Random(seed)
        out: list[object] = []
        sen = SensorState()
        for _ in range(50):
            r, sen = fs.read_encoders(s, sen, rng)
            g, sen = fs.read_gyro(s, nominal_effects(P), sen, rng)
            out.append((r, g))
        return out

    assert series(3) == series(3)
    assert series(3) != series(4)


# -- frame faults --------------------------------------------------------------------------


def test_frame_plan_nominal() -> None:
    plan = FrameFaultPlan()
    a = plan.action(1.0, "WheelEncoders")
    assert a == FrameAction() and a.nominal


def test_frame_drop_rate_deterministic_and_order_free() -> None:
    plan = FrameFaultPlan((FaultSpec(type=FaultType.FRAME_DROP, probability=0.01),), seed=42)
    times = [k * 0.01 for k in range(60000)]  # 10 simulated minutes at 100 Hz
    drops = [plan.action(t, "WheelEncoders").drop for t in times]
    assert 480 < sum(drops) < 720
    # Same question, same answer, in any order.
    again = [plan.action(t, "WheelEncoders").drop for t in reversed(times[:500])]
    assert again[::-1] == drops[:500]
    other = FrameFaultPlan(plan.faults, seed=43)
    assert [other.action(t, "WheelEncoders").drop for t in times[:5000]] != drops[:5000]


def test_frame_faults_per_message_and_window() -> None:
    specs = (
        FaultSpec(type=FaultType.FRAME_DUPLICATE, message="ImuYawRate", onset_s=1.0,
                  duration_s=1.0),
        FaultSpec(type=FaultType.FRAME_DELAY, message="WheelEncoders", amplitude=0.005),
        FaultSpec(type=FaultType.FRAME_CORRUPT, message="PlantStatus", bits=3),
    )  # fmt: skip
    plan = FrameFaultPlan(specs, seed=1)
    assert plan.action(0.5, "ImuYawRate").nominal
    assert plan.action(1.5, "ImuYawRate").copies == 2
    assert plan.action(2.0, "ImuYawRate").nominal
    assert plan.action(0.5, "WheelEncoders").delay_s == 0.005
    c = plan.action(0.5, "PlantStatus")
    assert len(c.flip_bits) == 3 and len(set(c.flip_bits)) == 3
    assert all(0 <= b < 64 for b in c.flip_bits)
    assert plan.action(0.5, "SimTruth").nominal


def test_corrupt_bits_vary_between_frames() -> None:
    plan = FrameFaultPlan((FaultSpec(type=FaultType.FRAME_CORRUPT),), seed=0)
    bits = {plan.action(k * 0.01, "WheelEncoders").flip_bits for k in range(2000)}
    assert len(bits) == 64  # every single-bit position hit


def test_node_silent_drops_everything() -> None:
    fs = FaultSet(P, (FaultSpec(type=FaultType.NODE_SILENT, onset_s=20.0, duration_s=1.0),))
    assert fs.frame_action(20.5, "PlantStatus").drop
    assert fs.frame_action(20.5, "WheelEncoders").drop
    assert not fs.frame_action(21.0, "WheelEncoders").drop
    assert fs.active_flags(20.5) == FaultFlag.BUS


# -- validation ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"type": FaultType.FLAT, "wheel": L, "amplitude": -0.01}, "amplitude"),
        ({"type": FaultType.FLAT, "wheel": L, "amplitude": math.nan}, "amplitude"),
        ({"type": FaultType.SLIP, "wheel": L, "amplitude": 1.0}, "amplitude"),
        ({"type": FaultType.FLAT, "amplitude": 0.04}, "wheel"),
        ({"type": FaultType.GYRO_BIAS, "wheel": L}, "wheel"),
        ({"type": FaultType.FLAT, "wheel": L, "onset_s": -1.0}, "onset_s"),
        ({"type": FaultType.FLAT, "wheel": L, "duration_s": math.inf}, "duration_s"),
        ({"type": FaultType.FRAME_DROP, "probability": 0.0}, "probability"),
        ({"type": FaultType.FRAME_DROP, "probability": 1.5}, "probability"),
        ({"type": FaultType.BUMP, "wheel": L, "period_s": 0.0}, "period_s"),
        ({"type": FaultType.FLAT, "wheel": L, "tau_s": 0.0}, "tau_s"),
        ({"type": FaultType.FLAT, "wheel": L, "message": "X"}, "message"),
        ({"type": FaultType.FRAME_CORRUPT, "bits": 0}, "bits"),
        ({"type": "flat", "wheel": L}, "type"),
    ],
)
def test_fault_spec_validation(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=f"^{field}:"):
        FaultSpec(**kwargs)  # type: ignore[arg-type]


def test_flat_loss_must_leave_a_radius() -> None:
    with pytest.raises(ValueError, match=r"fault\[0\]\.amplitude"):
        FaultSet(P, (FaultSpec(type=FaultType.FLAT, wheel=L, amplitude=0.3),))


def test_with_fault_and_cleared() -> None:
    fs = FaultSet(P).with_fault(FaultSpec(type=FaultType.GYRO_BIAS, amplitude=0.1))
    assert fs.active_flags(0.0) == FaultFlag.GYRO
    assert fs.cleared().active_flags(0.0) == 0


def test_from_inject_maps_dbc_labels() -> None:
    flat = FaultSpec.from_inject("FLAT_TYRE", "LEFT", 0.0, 20.0, 0.0)
    assert (flat.type, flat.wheel, flat.amplitude, flat.onset_s) == (FaultType.FLAT, L, 0.04, 20.0)
    bias = FaultSpec.from_inject("GYRO_BIAS", "BOTH", -0.05, 1.0, 2.0)
    assert bias.wheel is None and bias.amplitude == -0.05 and bias.duration_s == 2.0
    drop = FaultSpec.from_inject("FRAME_DROP", "LEFT", 0.01, 0.0, 0.0)
    assert drop.probability == 0.01 and drop.wheel is None
    assert FaultSpec.from_inject("FRAME_DUPLICATE", "LEFT", 0.0, 0.0, 0.0).probability == 1.0
    assert FaultSpec.from_inject("ENCODER_SPIKE", "RIGHT", 500.0, 0.0, 0.0).probability == 0.02
    with pytest.raises(ValueError, match=r"^type:"):
        FaultSpec.from_inject("WOBBLE", "LEFT", 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match=r"^amplitude:"):
        FaultSpec.from_inject("SLIP", "LEFT", 1.5, 0.0, 0.0)
