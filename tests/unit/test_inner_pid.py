"""Singular-perturbation PID (inner_pid.py) on the reduced wheel model."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from afc_embedded.control.inner_pid import (
    PidState,
    SingularPerturbationPid,
    SingularPerturbationPidParams,
)
from tests.unit.closed_loop_model import ChairModel, wheel_step_response

CHAIR = ChairModel()
J_COMMON = CHAIR.m_diag + CHAIR.m_off  # both wheels together (translation)
J_DIFF = CHAIR.m_diag - CHAIR.m_off  # wheels opposite (yaw)
PID = SingularPerturbationPid()
DT = 0.01


def test_effective_inertia_derivation() -> None:
    assert CHAIR.j_prime == pytest.approx(0.3 + 32**2 * 2e-4)
    assert CHAIR.j_prime + CHAIR.m * CHAIR.r**2 / 4 == pytest.approx(3.2, abs=0.01)
    j_common, j_diff = J_COMMON, J_DIFF
    assert j_common == pytest.approx(0.5048 + 5.4, abs=1e-3)
    assert j_diff == pytest.approx(0.5048 + 7.5, abs=1e-3)


def discrete_closed_loop(j_eff: float, p: SingularPerturbationPidParams) -> np.ndarray:
    """Eigenvalues of PID + ZOH reduced wheel + encoder differencing + 1-tick delay."""
    lam = CHAIR.damping / j_eff
    a = math.exp(-lam * DT)
    b = (1 - a) * CHAIR.torque_per_volt / CHAIR.damping
    al = (1 - a) / (lam * DT)
    be = CHAIR.torque_per_volt / CHAIR.damping * (1 - (1 - a) / (lam * DT))
    eye = np.eye(6)  # Omega, avg_{k-1}, avg_{k-2} (= measurement), I, d, y_prev
    y = eye[2]
    tau = p.derivative_tau_s
    dnew = (tau * eye[4] + y - eye[5]) / (tau + DT)
    u = -p.k1 * y + eye[3] - p.k2 * dnew
    m = np.vstack(
        [a * eye[0] + b * u, al * eye[0] + be * u, eye[1], eye[3] - DT * p.ki * y, dnew, y]
    )
    return np.linalg.eigvals(m)


@pytest.mark.parametrize("j_eff", [3.2, J_COMMON, CHAIR.m_diag, J_DIFF])
def test_pd_loop_hurwitz_and_discrete_loop_stable(j_eff: float) -> None:
    p = PID.params
    pd_pole = -(CHAIR.damping + CHAIR.torque_per_volt * p.k1) / (
        j_eff + CHAIR.torque_per_volt * p.k2
    )
    assert pd_pole < 0.0  # continuous PD loop on the reduced model is Hurwitz
    assert max(abs(discrete_closed_loop(j_eff, p))) < 0.98  # and the sampled loop is stable


def test_integral_is_on_the_slow_time_scale() -> None:
    p = PID.params
    assert p.ki == pytest.approx(p.epsilon * p.k3)
    pd_pole = (CHAIR.damping + CHAIR.torque_per_volt * p.k1) / CHAIR.m_diag
    assert p.ki / p.k1 < pd_pole / 2  # PI zero well below the PD pole


@pytest.mark.parametrize("j_eff", [J_COMMON, J_DIFF])
def test_step_response_settles_without_steady_state_error(j_eff: float) -> None:
    t, w, _, nclamp = wheel_step_response(PID, 3.0, 3.0, j_eff=j_eff)
    assert nclamp == 0
    assert max(w) < 3.0 * 1.05
    settle = next(t[i] for i in range(len(t)) if all(abs(x - 3.0) < 0.06 for x in w[i:]))
    assert settle < 0.8
    assert sum(w[-50:]) / 50 == pytest.approx(3.0, abs=0.005)


def test_integral_rejects_a_load_torque() -> None:
    _, w, _, _ = wheel_step_response(PID, 2.0, 4.0, j_eff=J_COMMON, load_nm=30.0)
    assert sum(w[-50:]) / 50 == pytest.approx(2.0, abs=0.01)


def test_eps_integral_is_what_removes_the_offset() -> None:
    no_i = SingularPerturbationPid(dataclasses.replace(PID.params, k3=0.0))
    _, w, _, _ = wheel_step_response(no_i, 2.0, 3.0, j_eff=J_COMMON)
    assert sum(w[-50:]) / 50 < 0.8 * 2.0  # P only: the back-EMF leaves a large offset


def test_anti_windup_limits_overshoot_after_saturation() -> None:
    # a 6 rad/s step saturates the 24 V supply; without anti-windup the integral overshoots
    with_aw = wheel_step_response(PID, 6.0, 4.0, j_eff=J_DIFF)
    no_aw = SingularPerturbationPid(dataclasses.replace(PID.params, t_track_s=1e9))
    without = wheel_step_response(no_aw, 6.0, 4.0, j_eff=J_DIFF)
    assert with_aw[3] > 0 and without[3] > 0  # both saturated
    over_aw = max(with_aw[1]) - 6.0
    over_no = max(without[1]) - 6.0
    # 6 rad/s is near the no-load limit 24 V / (N k) = 6.25 rad/s: judge a reachable target
    with_aw = wheel_step_response(PID, 5.5, 4.0, j_eff=J_DIFF)
    without = wheel_step_response(no_aw, 5.5, 4.0, j_eff=J_DIFF)
    assert max(with_aw[1]) - 5.5 < 0.5 * (max(without[1]) - 5.5)
    assert over_aw <= over_no + 1e-9


@given(
    st.floats(-1e6, 1e6),
    st.floats(-1e6, 1e6),
    st.floats(-30.0, 30.0),
    st.floats(-50.0, 50.0),
    st.booleans(),
)
def test_output_clamped_and_finite(
    target: float, measured: float, integ: float, d_f: float, ff: bool
) -> None:
    pid = SingularPerturbationPid(dataclasses.replace(PID.params, feedforward=ff))
    state = PidState(integ, d_f, measured * 0.9, True)
    new, u, status = pid.step(state, target, measured, DT)
    assert status.finite
    assert abs(u) <= pid.params.u_max_v
    assert abs(new.integral_v) <= pid.params.u_max_v
    assert math.isfinite(new.d_filtered)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_input_gives_zero_volts(bad: float) -> None:
    _, u, status = PID.step(PID.initial_state(), bad, 0.0, DT)
    assert u == 0.0 and not status.finite
    _, u, status = PID.step(PID.initial_state(), 1.0, bad, DT)
    assert u == 0.0 and not status.finite


def test_derivative_filter_bounded_on_quantised_noisy_measurement() -> None:
    rng = random.Random(1)
    q = 2 * math.pi / CHAIR.counts_per_rev / DT  # one count per tick, rad/s
    state = PID.initial_state()
    ds = []
    for k in range(2000):
        meas = 3.0 + q * round(rng.gauss(0.0, 1.5))  # +-several counts of jitter
        state, _, status = PID.step(state, 3.0, meas, DT)
        ds.append(status.values["u_d"])
        if k == 0:
            assert status.values["u_d"] == 0.0  # no kick on the first sample
    raw_bound = PID.params.k2 * 10 * q / DT  # unfiltered difference of a 10-count jump
    assert max(map(abs, ds)) < raw_bound * DT / (PID.params.derivative_tau_s + DT)
    assert max(map(abs, ds)) < 0.5  # volts


def test_no_derivative_kick_on_setpoint_step() -> None:
    state = PidState(0.0, 0.0, 1.0, True)
    _, _, status = PID.step(state, 5.0, 1.0, DT)
    assert status.values["u_d"] == 0.0
    assert status.values["u_p"] == pytest.approx(PID.params.k1 * 4.0)


def test_feedforward_option_cancels_back_emf() -> None:
    ff = SingularPerturbationPid(dataclasses.replace(PID.params, feedforward=True, k3=0.0))
    _, w, _, _ = wheel_step_response(ff, 2.0, 3.0, j_eff=J_COMMON)
    # with u_ff = N k Omega* only the viscous term is left to the P gain
    assert sum(w[-50:]) / 50 == pytest.approx(2.0, rel=0.02)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("k1", -1.0),
        ("k3", math.nan),
        ("derivative_tau_s", -0.1),
        ("u_max_v", 0.0),
        ("t_track_s", math.inf),
    ],
)
def test_params_validation_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(PID.params, **{field: value})  # type: ignore[arg-type]


def test_bad_dt_is_rejected() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        PID.step(PID.initial_state(), 1.0, 0.0, -0.01)
