"""ANTIFRAGILE outer loop (antifragile.py, regime.py): properties and closed loop."""

from __future__ import annotations

import dataclasses
import math
from itertools import pairwise

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afc_embedded.control.antifragile import AntifragileOuterLoop, AntifragileState
from afc_embedded.control.inner_pid import SingularPerturbationPid
from afc_embedded.control.regime import (
    CurvatureRegimeParams,
    ReachingGains,
    blend_gains,
    curvature_magnitude_rate,
    regime_weight_target,
)
from afc_embedded.control.types import Measured, Pose, ReferenceSample
from tests.unit.closed_loop_model import (
    circle_reference,
    curvy_reference,
    mirrored,
    simulate,
)

DT = 0.05
LAW = AntifragileOuterLoop()
P = LAW.params

big = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)
huge = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
ang = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False)
near_half_pi = st.sampled_from([math.pi / 2, -math.pi / 2]).flatmap(
    lambda c: st.floats(min_value=c - 1e-3, max_value=c + 1e-3)
)
surfaces = st.sampled_from(["symmetric", "paper", "artemic"])


def ref_at(
    x: float = 0.0,
    y: float = 0.0,
    phi: float = 0.0,
    v: float = 0.8,
    w: float = 0.0,
    a: float = 0.0,
    alpha: float = 0.0,
    kappa: float = 0.0,
    dkappa: float = 0.0,
) -> ReferenceSample:
    return ReferenceSample(0.0, x, y, phi, v, w, a, alpha, kappa, dkappa)


def assert_within_limits(law: AntifragileOuterLoop, v: float, w: float) -> None:
    p = law.params
    assert math.isfinite(v) and math.isfinite(w)
    assert p.v_min_mps <= v <= p.v_max_mps
    assert abs(w) <= p.omega_max_radps


@settings(max_examples=400)
@given(
    huge,
    huge,
    st.one_of(ang, near_half_pi),
    big,
    big,
    huge,
    huge,
    ang,
    big,
    big,
    big,
    big,
    st.floats(min_value=-2.0, max_value=2.0),
    surfaces,
)
def test_output_finite_and_within_limits_for_any_finite_input(
    x: float,
    y: float,
    phi: float,
    v_r: float,
    w_r: float,
    xd: float,
    yd: float,
    pd: float,
    v_d: float,
    w_d: float,
    a_d: float,
    alpha_d: float,
    vc0: float,
    surface: str,
) -> None:
    law = AntifragileOuterLoop(dataclasses.replace(P, lateral_surface=surface))  # type: ignore[arg-type]
    state = law.initial_state(vc0)
    ref = ref_at(xd, yd, pd, v_d, w_d, a_d, alpha_d, kappa=w_d, dkappa=alpha_d)
    new, cmd, status = law.step(state, ref, Measured(Pose(x, y, phi), v_r, w_r), DT)
    assert status.finite
    assert_within_limits(law, cmd.v_mps, cmd.omega_radps)
    assert new.v_c_mps == cmd.v_mps
    assert -1.0 <= new.regime_weight <= 1.0
    assert all(math.isfinite(val) for val in status.values.values())


@pytest.mark.parametrize("phi", [math.pi / 2, -math.pi / 2, math.pi / 2 + 1e-12])
def test_guarded_divisions_are_counted(phi: float) -> None:
    # cos(phi_e) = 0 would divide eq. 14 by zero; the guard clamps and counts it
    _, cmd, status = LAW.step(
        LAW.initial_state(0.5), ref_at(), Measured(Pose(0.0, 0.0, phi), 0.5, 0.0), DT
    )
    assert status.finite and status.clamped >= 1
    assert_within_limits(LAW, cmd.v_mps, cmd.omega_radps)


def test_paper_denominator_guard() -> None:
    # eq. 15 denominator v_r cos(phi_e) + lambda_0 sgn(y_e) is zero at y_e < 0, v_r = lambda_0
    law = AntifragileOuterLoop(dataclasses.replace(P, lateral_surface="paper", v_max_mps=20.0))
    meas = Measured(Pose(0.0, -0.1, 0.0), P.lambda_0, 0.0)
    _, cmd, status = law.step(law.initial_state(), ref_at(v=P.lambda_0), meas, DT)
    assert status.finite and status.clamped >= 1
    assert abs(cmd.omega_radps) <= P.omega_max_radps


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_gives_zero_command(bad: float) -> None:
    for meas, ref in (
        (Measured(Pose(bad, 0.0, 0.0), 0.5, 0.0), ref_at()),
        (Measured(Pose(0.0, 0.0, bad), 0.5, 0.0), ref_at()),
        (Measured(Pose(0.0, 0.0, 0.0), bad, 0.0), ref_at()),
        (Measured(Pose(0.0, 0.0, 0.0), 0.5, 0.0), ref_at(v=bad)),
        (Measured(Pose(0.0, 0.0, 0.0), 0.5, 0.0), ref_at(alpha=bad)),
    ):
        new, cmd, status = LAW.step(LAW.initial_state(0.7), ref, meas, DT)
        assert not status.finite
        assert (cmd.v_mps, cmd.omega_radps) == (0.0, 0.0)
        assert new.v_c_mps == 0.0


def test_bad_dt_is_rejected() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        LAW.step(LAW.initial_state(), ref_at(), Measured(Pose(0, 0, 0), 0, 0), 0.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("lambda_1", -1.0),
        ("lambda_0", math.nan),
        ("phi2", 0.0),
        ("v_max_mps", math.inf),
        ("omega_max_radps", -2.0),
        ("cos_min", 1.5),
        ("v_min_mps", 0.5),
        ("lateral_surface", "bogus"),
    ],
)
def test_params_validation_names_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(P, **{field: value})  # type: ignore[arg-type]


def test_reaching_gains_validation() -> None:
    with pytest.raises(ValueError, match="q2"):
        ReachingGains(1.0, -1.0, 0.1, 0.1)
    with pytest.raises(ValueError, match="full_rate_1pms"):
        CurvatureRegimeParams(deadband_1pms=0.5, full_rate_1pms=0.1)


@given(
    st.floats(0.0, 1.5),
    st.floats(-1.5, 1.5),
    st.floats(-1.0, 1.0),
    st.floats(-1.0, 1.0),
    st.floats(-3.0, 3.0),
    surfaces,
)
def test_zero_error_gives_feed_forward(
    v_d: float, w_d: float, a_d: float, alpha_d: float, phi: float, surface: str
) -> None:
    law = AntifragileOuterLoop(dataclasses.replace(P, lateral_surface=surface))  # type: ignore[arg-type]
    ref = ref_at(1.0, 2.0, phi, v_d, w_d, a_d, alpha_d)
    meas = Measured(Pose(1.0, 2.0, phi), v_d, w_d)
    _, cmd, status = law.step(law.initial_state(v_d), ref, meas, DT)
    assert status.values["s1"] == pytest.approx(0.0, abs=1e-12)
    assert status.values["s2"] == pytest.approx(0.0, abs=1e-12)
    assert cmd.omega_radps == pytest.approx(w_d, abs=1e-9)
    # v_c integrates v_d' (eq. 14 reduces to v_c' = v_d'), within the acceleration limit
    expected = min(max(v_d + a_d * DT, P.v_min_mps), P.v_max_mps)
    assert cmd.v_mps == pytest.approx(expected, abs=1e-9)


def test_v_c_converges_to_v_d_on_the_path() -> None:
    pid = SingularPerturbationPid()
    tr = simulate(LAW, pid, circle_reference(3.0, 0.8, 12.0, ramp_s=0.5), 12.0)
    assert tr.v_c[-1] == pytest.approx(0.8, abs=0.02)
    assert tr.w_c[-1] == pytest.approx(0.8 / 3.0, abs=0.02)


def test_v_c_integrator_does_not_wind_up() -> None:
    # a reference running away at 3 m/s: v_c sits at v_max, and comes back at once
    state = LAW.initial_state()
    far = ref_at(x=50.0, v=3.0)
    meas = Measured(Pose(0.0, 0.0, 0.0), 1.7, 0.0)
    for _ in range(400):
        state, cmd, _ = LAW.step(state, far, meas, DT)
    assert cmd.v_mps == P.v_max_mps and state.v_c_mps == P.v_max_mps
    behind = ref_at(x=-1.0, v=0.0)  # now the reference is behind and stopped
    state, cmd, _ = LAW.step(state, behind, meas, DT)
    assert cmd.v_mps < P.v_max_mps  # decreasing immediately, no unwinding delay


def mirror_ref(r: ReferenceSample) -> ReferenceSample:
    return ReferenceSample(
        r.t_s,
        r.x_m,
        -r.y_m,
        -r.phi_rad,
        r.v_mps,
        -r.omega_radps,
        r.a_mps2,
        -r.alpha_radps2,
        -r.kappa_1pm,
        -r.dkappa_dt_1pms,
    )


@given(
    big,
    big.filter(lambda y: y != 0.0),
    ang,
    st.floats(0.0, 1.7),
    st.floats(-2.0, 2.0),
    ang,
    st.floats(0.0, 1.7),
    st.floats(-2.0, 2.0),
    st.floats(-1.0, 1.0),
    st.floats(-1.0, 1.0),
    st.floats(-2.0, 2.0),
    st.floats(-2.0, 2.0),
    st.floats(0.0, 1.7),
    st.floats(-1.0, 1.0),
)
def test_left_right_mirror_symmetry(
    x: float,
    y: float,
    phi: float,
    v_r: float,
    w_r: float,
    pd: float,
    v_d: float,
    w_d: float,
    a_d: float,
    alpha_d: float,
    kap: float,
    dkap: float,
    vc0: float,
    w0: float,
) -> None:
    ref = ref_at(0.0, 0.0, pd, v_d, w_d, a_d, alpha_d, kap, dkap)
    meas = Measured(Pose(x, y, phi), v_r, w_r)
    mmeas = Measured(Pose(x, -y, -phi), v_r, -w_r)
    state = AntifragileState(vc0, w0)
    s_a, c_a, st_a = LAW.step(state, ref, meas, DT)
    s_b, c_b, st_b = LAW.step(state, mirror_ref(ref), mmeas, DT)
    assert c_b.v_mps == pytest.approx(c_a.v_mps, rel=1e-9, abs=1e-9)
    assert c_b.omega_radps == pytest.approx(-c_a.omega_radps, rel=1e-9, abs=1e-9)
    assert s_b.regime_weight == pytest.approx(s_a.regime_weight, abs=1e-12)
    assert st_b.values["s2"] == pytest.approx(-st_a.values["s2"], rel=1e-9, abs=1e-9)


def test_printed_eq9_is_not_mirror_symmetric() -> None:
    # documents why "symmetric" is the default: the printed surface treats y_e < 0 differently
    law = AntifragileOuterLoop(dataclasses.replace(P, lateral_surface="paper"))
    ref = ref_at(v=0.8)
    _, a, _ = law.step(law.initial_state(0.8), ref, Measured(Pose(0, 0.2, 0.1), 0.8, 0), DT)
    _, b, _ = law.step(
        law.initial_state(0.8), mirror_ref(ref), Measured(Pose(0, -0.2, -0.1), 0.8, 0), DT
    )
    assert b.omega_radps != pytest.approx(-a.omega_radps, abs=1e-3)


def test_lyapunov_decreases_along_reaching_phase() -> None:
    """Eq. 16-17: V = (s1^2 + s2^2)/2 non-increasing from an initial offset (ideal plant)."""
    ref = circle_reference(3.0, 0.8, 20.0, ramp_s=0.0)
    tr = simulate(
        LAW,
        SingularPerturbationPid(),
        ref,
        10.0,
        offset=Pose(-0.1, 0.15, 0.1),
        mode="ideal",
        start_at_ref_speed=True,
    )
    assert tr.clamped == 0  # no saturation: the reaching law is what the chair does
    v = tr.V
    assert v[0] > 1.0
    increases = [b - a for a, b in pairwise(v) if b > a]
    assert max(increases, default=0.0) <= 1e-6 * v[0]
    assert v[-1] < 1e-4 * v[0]


def test_lyapunov_decreases_with_motor_model() -> None:
    """Same reaching phase through the PID, delay and quantisation: V decreases overall."""
    ref = circle_reference(3.0, 0.8, 20.0, ramp_s=0.0)
    tr = simulate(
        LAW,
        SingularPerturbationPid(),
        ref,
        10.0,
        offset=Pose(-0.1, 0.15, 0.1),
        start_at_ref_speed=True,
    )
    v = tr.V
    # compare 0.5 s windows: monotone decrease until V reaches the measurement-noise floor
    win = [max(v[i : i + 10]) for i in range(0, len(v) - 10, 10)]
    floor = 1e-3 * v[0]
    for a, b in pairwise(win):
        assert b <= a or b < floor
    assert v[-1] < floor


def _rmse_pos(tr_x: list[float], tr_y: list[float]) -> float:
    return math.sqrt(sum(a * a + b * b for a, b in zip(tr_x, tr_y, strict=True)) / len(tr_x))


@pytest.mark.parametrize("radius", [2.0, -2.0])
def test_closed_loop_tracks_circle(radius: float) -> None:
    tr = simulate(
        LAW,
        SingularPerturbationPid(),
        circle_reference(radius, 0.8, 25.0),
        25.0,
        offset=Pose(0.0, 0.3, 0.0),
    )
    assert tr.finite
    i10 = tr.t.index(10.0)
    assert _rmse_pos(tr.x_e[i10:], tr.y_e[i10:]) < 0.02
    assert math.sqrt(sum(p * p for p in tr.phi_e[i10:]) / len(tr.phi_e[i10:])) < 0.02


def test_closed_loop_tracks_curvy_reference() -> None:
    tr = simulate(LAW, SingularPerturbationPid(), curvy_reference(1.0, 8.0, 0.8, 30.0), 30.0)
    assert tr.finite
    assert _rmse_pos(tr.x_e, tr.y_e) < 0.02
    assert max(abs(y) for y in tr.y_e) < 0.05
    assert {"entering", "leaving", "nominal"} <= set(tr.regime)


def test_closed_loop_mirror_image_tracks_identically() -> None:
    ref = curvy_reference(1.0, 8.0, 0.8, 12.0)
    a = simulate(LAW, SingularPerturbationPid(), ref, 12.0, offset=Pose(0, 0.2, 0), mode="ideal")
    b = simulate(
        LAW, SingularPerturbationPid(), mirrored(ref), 12.0, offset=Pose(0, -0.2, 0), mode="ideal"
    )
    for ya, yb in zip(a.y_e, b.y_e, strict=True):
        assert yb == pytest.approx(-ya, abs=1e-9)


def test_printed_surface_diverges_for_negative_lateral_error() -> None:
    # the reason for the default: eq. 9 as printed is unstable on one side when lambda_0 > v_r
    law = AntifragileOuterLoop(dataclasses.replace(P, lateral_surface="paper"))
    tr = simulate(
        law,
        SingularPerturbationPid(),
        circle_reference(-2.0, 0.8, 20.0),
        20.0,
        offset=Pose(0.0, -0.3, 0.0),
        mode="ideal",
    )
    assert max(abs(y) for y in tr.y_e) > 1.0
    art = AntifragileOuterLoop(dataclasses.replace(P, lateral_surface="artemic"))
    tr = simulate(
        art,
        SingularPerturbationPid(),
        circle_reference(-2.0, 0.8, 20.0),
        20.0,
        offset=Pose(0.0, -0.3, 0.0),
        mode="ideal",
    )
    assert abs(tr.y_e[-1]) < 0.01


# --- curvature regime ------------------------------------------------------------------


def test_regime_reads_curvature_magnitude_rate() -> None:
    rp = CurvatureRegimeParams()
    assert curvature_magnitude_rate(0.5, 0.2) == 0.2  # left bend tightening
    assert curvature_magnitude_rate(-0.5, -0.2) == 0.2  # right bend tightening
    assert curvature_magnitude_rate(-0.5, 0.2) == -0.2  # right bend opening
    assert curvature_magnitude_rate(0.0, -0.2) == 0.2  # leaving a straight
    assert regime_weight_target(0.5, 1.0, rp) == 1.0
    assert regime_weight_target(0.5, -1.0, rp) == -1.0
    assert regime_weight_target(0.5, 0.01, rp) == 0.0  # dead band
    assert 0.0 < regime_weight_target(0.5, 0.15, rp) < 1.0  # blended, not switched
    assert regime_weight_target(0.5, 1.0, CurvatureRegimeParams(enabled=False)) == 0.0


def test_regime_switches_gain_sets_smoothly() -> None:
    rp = CurvatureRegimeParams()
    assert blend_gains(rp, 1.0) == (rp.entering.q1, rp.entering.q2, rp.entering.p1, rp.entering.p2)
    assert blend_gains(rp, -1.0) == (rp.leaving.q1, rp.leaving.q2, rp.leaving.p1, rp.leaving.p2)
    assert blend_gains(rp, 0.0)[1] == rp.nominal.q2
    # low-passed weight: a step in kappa' moves the weight gradually
    state = LAW.initial_state(0.8)
    weights = []
    labels = []
    for _ in range(40):
        state, _, status = LAW.step(
            state, ref_at(kappa=0.5, dkappa=1.0), Measured(Pose(0, 0, 0), 0.8, 0.4), DT
        )
        weights.append(state.regime_weight)
        labels.append(status.regime)
    assert all(b > a for a, b in pairwise(weights))
    assert weights[0] < 0.3 and weights[-1] > 0.95
    assert labels[0] == "nominal" and labels[-1] == "entering"
    assert max(b - a for a, b in pairwise(weights)) < 0.25


def test_regime_disabled_pins_nominal_gains() -> None:
    law = AntifragileOuterLoop(dataclasses.replace(P, regime=CurvatureRegimeParams(enabled=False)))
    state = law.initial_state(0.8)
    for _ in range(20):
        state, _, status = law.step(
            state, ref_at(kappa=0.5, dkappa=1.0), Measured(Pose(0, 0.1, 0), 0.8, 0.4), DT
        )
    assert state.regime_weight == 0.0 and status.regime == "fixed"
