"""The plant model against closed-form motor and kinematic results."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from afc_embedded.control.types import Pose
from sim_plant.model import (
    ChairParams,
    PlantState,
    WheelEffects,
    encoder_counts,
    initial_state,
    kinetic_energy_J,
    nominal_effects,
    steady_state_wheel_speed,
    step,
    true_body_rates,
)

P = ChairParams()
NOM = nominal_effects(P)


def run(
    params: ChairParams,
    state: PlantState,
    u: tuple[float, float],
    effects: WheelEffects,
    seconds: float,
    *,
    dt_s: float = 0.01,
) -> PlantState:
    for _ in range(round(seconds / dt_s)):
        state = step(params, state, u, effects, dt_s)
    return state


def analytic_speed(params: ChairParams, u: float) -> float:
    """Steady state with sign(Omega) = 1 (tanh(6/0.05) = 1): the speed equation is linear.

    k N (u - k N W) / R = c W + c_rr (m g / 2) r  =>  W = (kN u / R - F r) / ((kN)^2 / R + c).
    """
    kn = params.motor_constant_Nm_per_A * params.gear_ratio
    R = params.motor_resistance_ohm
    f_r = params.rolling_resistance_coeff * params.mass_kg * 9.81 / 2 * params.wheel_radius_m
    return (kn * u / R - f_r) / (kn * kn / R + params.viscous_friction_Nms_per_rad)


def test_steady_state_speed_matches_motor_equations() -> None:
    s = run(P, initial_state(), (24.0, 24.0), NOM, 3.0)
    w = analytic_speed(P, 24.0)
    assert s.omega_left_radps == pytest.approx(w, rel=1e-4)
    assert s.omega_right_radps == pytest.approx(w, rel=1e-4)
    # Steady current carries the friction torque: N k i = c W + F r.
    kn = P.motor_constant_Nm_per_A * P.gear_ratio
    i_ss = (24.0 - kn * w) / P.motor_resistance_ohm
    assert s.i_left_A == pytest.approx(i_ss, rel=1e-3)
    # Top speed "about 1.8 m/s at 24 V".
    v, omega = true_body_rates(P, s, NOM)
    assert 1.75 < v < 1.9
    assert omega == pytest.approx(0.0, abs=1e-12)
    assert steady_state_wheel_speed(P, 24.0) == pytest.approx(w, rel=1e-9)


def test_half_voltage_speed_and_reverse() -> None:
    s = run(P, initial_state(), (-12.0, -12.0), NOM, 3.0)
    assert s.omega_left_radps == pytest.approx(-analytic_speed(P, 12.0), rel=1e-4)
    assert s.x_m < 0.0


def test_straight_line_with_equal_voltages() -> None:
    s = run(P, initial_state(), (10.0, 10.0), NOM, 5.0)
    assert s.phi_rad == pytest.approx(0.0, abs=1e-12)
    assert s.y_m == pytest.approx(0.0, abs=1e-12)
    # Distance equals the rolled arc r * theta.
    assert s.x_m == pytest.approx(P.wheel_radius_m * s.theta_left_rad, rel=1e-9)
    assert s.x_m > 2.0


def test_straight_line_along_initial_heading() -> None:
    s = run(P, initial_state(Pose(1.0, 2.0, math.pi / 3)), (10.0, 10.0), NOM, 2.0)
    d = P.wheel_radius_m * s.theta_left_rad
    assert s.x_m == pytest.approx(1.0 + d * math.cos(math.pi / 3), rel=1e-9)
    assert s.y_m == pytest.approx(2.0 + d * math.sin(math.pi / 3), rel=1e-9)


def test_turn_in_place_with_opposite_voltages() -> None:
    s = run(P, initial_state(), (-12.0, 12.0), NOM, 4.0)
    assert s.x_m == pytest.approx(0.0, abs=1e-9)
    assert s.y_m == pytest.approx(0.0, abs=1e-9)
    # Friction is odd, so each wheel reaches the straight-run steady speed.
    w = analytic_speed(P, 12.0)
    assert s.omega_right_radps == pytest.approx(w, rel=1e-4)
    assert s.omega_left_radps == pytest.approx(-w, rel=1e-4)
    _, omega = true_body_rates(P, s, NOM)
    assert omega == pytest.approx(P.wheel_radius_m * w / P.half_track_m, rel=1e-4)
    s2 = step(P, s, (-12.0, 12.0), NOM, 1.0)
    assert s2.phi_rad - s.phi_rad == pytest.approx(omega, rel=1e-4)


def test_turn_in_place_dynamics_differ_from_straight() -> None:
    """The yaw mode has its own inertia: after 0.2 s the speeds differ from a straight run."""
    a = run(P, initial_state(), (12.0, 12.0), NOM, 0.2)
    b = run(P, initial_state(), (-12.0, 12.0), NOM, 0.2)
    assert abs(a.omega_right_radps - b.omega_right_radps) > 0.05


def test_mirror_symmetry() -> None:
    a = run(P, initial_state(), (8.0, 14.0), NOM, 3.0)
    b = run(P, initial_state(), (14.0, 8.0), NOM, 3.0)
    assert a.x_m == pytest.approx(b.x_m, rel=1e-12)
    assert a.y_m == pytest.approx(-b.y_m, rel=1e-12)
    assert a.phi_rad == pytest.approx(-b.phi_rad, rel=1e-12)
    assert a.omega_left_radps == pytest.approx(b.omega_right_radps, rel=1e-12)
    assert a.i_right_A == pytest.approx(b.i_left_A, rel=1e-12)
    assert a.y_m > 0.1  # right wheel faster turns left (counter-clockwise)


def test_mirror_symmetry_with_effects() -> None:
    ea = WheelEffects(0.27, 0.30, slip_left=0.1)
    eb = WheelEffects(0.30, 0.27, slip_right=0.1)
    a = run(P, initial_state(), (12.0, 12.0), ea, 2.0)
    b = run(P, initial_state(), (12.0, 12.0), eb, 2.0)
    assert a.y_m == pytest.approx(-b.y_m, rel=1e-12)
    assert a.phi_rad == pytest.approx(-b.phi_rad, rel=1e-12)
    assert a.phi_rad > 0.1  # smaller left radius and slip: the chair veers left


def test_encoder_counts_match_theta() -> None:
    s = run(P, initial_state(), (5.0, -7.0), NOM, 1.5)
    cl, cr = encoder_counts(P, s)
    cpr = P.encoder_counts_per_rev
    assert cl == math.floor(s.theta_left_rad * cpr / (2 * math.pi))
    assert cr == math.floor(s.theta_right_rad * cpr / (2 * math.pi))
    assert cr < 0 < cl
    assert abs(cl - s.theta_left_rad * cpr / (2 * math.pi)) < 1.0
    one_rev = replace(s, theta_left_rad=2 * math.pi + 1e-9, theta_right_rad=-1e-9)
    assert encoder_counts(P, one_rev) == (cpr, -1)


def test_encoders_count_rotation_not_distance() -> None:
    flat = WheelEffects(0.26, 0.26)
    a = run(P, initial_state(), (10.0, 10.0), NOM, 2.0)
    b = run(P, initial_state(), (10.0, 10.0), flat, 2.0)
    assert b.x_m < a.x_m
    # Smaller radius: less rolling-resistance torque and inertia, so it spins a bit faster,
    # but the counts follow theta exactly.
    assert encoder_counts(P, b)[0] == math.floor(b.theta_left_rad * 32768 / (2 * math.pi))


def test_inductance_resolved_current_rise_with_wheels_held() -> None:
    params = replace(P, current_limit_A=None)
    held = WheelEffects(0.3, 0.3, blocked_left=True, blocked_right=True)
    s = initial_state()
    u = 6.0
    tau = P.motor_inductance_H / P.motor_resistance_ohm
    t = 0.0
    for _ in range(20):
        s = step(params, s, (u, u), held, 0.001)
        t += 0.001
        expected = u / P.motor_resistance_ohm * (1.0 - math.exp(-t / tau))
        assert s.i_left_A == pytest.approx(expected, rel=1e-3)
    assert s.omega_left_radps == 0.0
    assert s.theta_left_rad == 0.0
    assert s.x_m == 0.0
    # One time constant: 63 % of the final current.
    s1 = step(params, initial_state(), (u, u), held, tau)
    assert s1.i_left_A / (u / P.motor_resistance_ohm) == pytest.approx(1 - math.exp(-1), rel=1e-3)


def test_current_rise_is_not_instant() -> None:
    """A model without L would jump to u/R in the first millisecond."""
    s = step(P, initial_state(), (6.0, 6.0), NOM, 0.001)
    assert s.i_left_A < 0.3 * 6.0 / P.motor_resistance_ohm


def test_current_limit_holds() -> None:
    held = WheelEffects(0.3, 0.3, blocked_left=True, blocked_right=True)
    s = initial_state()
    peak = 0.0
    for _ in range(100):
        s = step(P, s, (24.0, -24.0), held, 0.001)
        peak = max(peak, abs(s.i_left_A), abs(s.i_right_A))
    assert P.current_limit_A is not None
    assert peak <= P.current_limit_A + 1e-9
    assert s.i_left_A == pytest.approx(P.current_limit_A, rel=1e-3)
    assert s.i_right_A == pytest.approx(-P.current_limit_A, rel=1e-3)


def test_one_wheel_blocked_other_drives() -> None:
    eff = WheelEffects(0.3, 0.3, blocked_left=True)
    s = run(P, initial_state(), (12.0, 12.0), eff, 2.0)
    assert s.omega_left_radps == 0.0
    assert s.omega_right_radps > 1.0
    # Pivoting about the left wheel: the axle centre moves on a circle of radius b.
    assert math.hypot(s.x_m, s.y_m - P.half_track_m) == pytest.approx(P.half_track_m, rel=1e-9)


def test_extreme_voltages_stay_finite_and_clamped() -> None:
    a = run(P, initial_state(), (1e12, -1e12), NOM, 3.0)
    b = run(P, initial_state(), (24.0, -24.0), NOM, 3.0)
    assert a == b  # clamped to the supply
    for _ in range(200):  # alternating full reversal every step
        a = step(P, a, (1e9, 1e9), NOM, 0.01)
        a = step(P, a, (-1e9, -1e9), NOM, 0.01)
    for v in (a.i_left_A, a.omega_left_radps, a.x_m, a.y_m, a.phi_rad):
        assert math.isfinite(v)
    assert abs(a.i_left_A) <= 60.0 + 1e-9


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_rejected(bad: float) -> None:
    with pytest.raises(ValueError, match="voltages"):
        step(P, initial_state(), (bad, 0.0), NOM, 0.01)
    with pytest.raises(ValueError, match="dt_s"):
        step(P, initial_state(), (0.0, 0.0), NOM, bad)


def test_negative_dt_rejected_and_zero_dt_is_identity() -> None:
    s = initial_state()
    with pytest.raises(ValueError, match="dt_s"):
        step(P, s, (0.0, 0.0), NOM, -0.01)
    assert step(P, s, (5.0, 5.0), NOM, 0.0) is s


def test_coasting_energy_decreases() -> None:
    """With zero volts (motor terminals shorted) the chair is passive: energy only falls."""
    s = run(P, initial_state(), (20.0, 15.0), NOM, 3.0)
    e_prev = kinetic_energy_J(P, s, NOM)
    assert e_prev > 50.0
    for _ in range(300):
        s = step(P, s, (0.0, 0.0), NOM, 0.01)
        e = kinetic_energy_J(P, s, NOM)
        assert e <= e_prev + 1e-9
        e_prev = e
    assert e_prev < 1.0


def test_substep_size_barely_matters() -> None:
    fine = replace(P, substep_s=0.25e-3)
    a = run(P, initial_state(), (20.0, 10.0), NOM, 3.0)
    b = run(fine, initial_state(), (20.0, 10.0), NOM, 3.0)
    assert a.x_m == pytest.approx(b.x_m, rel=1e-6)
    assert a.phi_rad == pytest.approx(b.phi_rad, rel=1e-6)


def test_step_splits_dt_and_time_advances() -> None:
    a = step(P, initial_state(), (10.0, 10.0), NOM, 0.01)
    b = initial_state()
    for _ in range(10):
        b = step(P, b, (10.0, 10.0), NOM, 0.001)
    assert a.t_s == pytest.approx(0.01)
    assert a.omega_left_radps == pytest.approx(b.omega_left_radps, rel=1e-12)


def test_effects_callable_is_evaluated_per_substep() -> None:
    calls: list[float] = []

    def fn(t: float, s: PlantState) -> WheelEffects:
        calls.append(t)
        return NOM

    step(P, initial_state(t_s=1.0), (1.0, 1.0), fn, 0.01)
    assert len(calls) == 10
    assert calls[0] == pytest.approx(1.0)
    assert calls[-1] == pytest.approx(1.009)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("wheel_radius_m", 0.0),
        ("half_track_m", -0.3),
        ("mass_kg", math.nan),
        ("motor_inductance_H", math.inf),
        ("gear_ratio", 0.0),
        ("viscous_friction_Nms_per_rad", -0.1),
        ("encoder_counts_per_rev", 0),
        ("current_limit_A", -5.0),
        ("substep_s", 0.004),  # does not resolve L/R = 4 ms
    ],
)
def test_params_validated(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        ChairParams(**{field: value})  # type: ignore[arg-type]


def test_params_allow_zero_friction_and_no_current_limit() -> None:
    p = ChairParams(viscous_friction_Nms_per_rad=0.0, rolling_resistance_coeff=0.0,
                    current_limit_A=None)  # fmt: skip
    s = run(p, initial_state(), (24.0, 24.0), nominal_effects(p), 2.0)
    assert s.omega_left_radps == pytest.approx(24.0 / (0.12 * 32), rel=1e-3)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"radius_left_m": 0.0},
        {"radius_right_m": math.nan},
        {"slip_left": 1.0},
        {"slip_right": -0.1},
    ],
)
def test_wheel_effects_validated(kwargs: dict[str, float]) -> None:
    base: dict[str, float] = {"radius_left_m": 0.3, "radius_right_m": 0.3}
    base.update(kwargs)
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        WheelEffects(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize(("sign", "mode"), [(1.0, "straight"), (-1.0, "turn")])
def test_initial_acceleration_matches_modal_inertia(sign: float, mode: str) -> None:
    """From rest with current i0 held (u = R i0), Omega' = N k i0 / J_mode where
    J_straight = m r^2 / 2 + J_w + N^2 J_m and J_turn = I_z r^2 / (2 b^2) + J_w + N^2 J_m."""
    r, b, n = P.wheel_radius_m, P.half_track_m, P.gear_ratio
    j_wheel = P.wheel_inertia_kgm2 + n * n * P.rotor_inertia_kgm2
    j_mode = (
        P.mass_kg * r * r / 2 + j_wheel
        if mode == "straight"
        else P.yaw_inertia_kgm2 * r * r / (2 * b * b) + j_wheel
    )
    i0 = 20.0
    s0 = replace(initial_state(), i_left_A=sign * i0, i_right_A=i0)
    u = P.motor_resistance_ohm * i0
    dt = 1e-4
    s = step(P, s0, (sign * u, u), NOM, dt)
    expected = n * P.motor_constant_Nm_per_A * i0 / j_mode * dt
    assert s.omega_right_radps == pytest.approx(expected, rel=2e-2)
    assert s.omega_left_radps == pytest.approx(sign * expected, rel=2e-2)


def test_time_does_not_drift() -> None:
    s = initial_state()
    for _ in range(7000):
        s = step(P, s, (0.0, 0.0), NOM, 0.01)
    assert s.t_s == 70.0
