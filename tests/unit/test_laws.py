"""The four laws behind one registry: the registry and the DBC agree; every law's output is
finite and within its limits for any finite input; mirror symmetry; the ANTIFRAGILE
ablation switches really change the law."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afc_embedded.config import CONTROLLERS, ControllerConfig
from afc_embedded.control.antifragile import AntifragileOuterLoop
from afc_embedded.control.registry import LAWS, build_law
from afc_embedded.control.tracking_law import KinematicTrackingLaw
from afc_embedded.control.types import Measured, Pose, ReferenceSample

DBC = Path(__file__).resolve().parents[2] / "dbc" / "afc_wheelchair.dbc"
NAMES = ("antifragile", "robust", "adaptive", "resilient")
# every law's own output bounds (defaults): v in [v_min, 1.7] m/s, |omega| <= 2 rad/s
V_MAX, OMEGA_MAX = 1.7, 2.0


def test_registry_is_the_four_laws_and_the_config_choices() -> None:
    assert tuple(LAWS) == NAMES
    assert CONTROLLERS == NAMES


def test_registry_and_dbc_value_tables_agree() -> None:
    db: Any = cantools.database.load_file(str(DBC))
    active = db.get_message_by_name("ControllerStatus").get_signal_by_name("ActiveController")
    select = db.get_message_by_name("DriveCommand").get_signal_by_name("ControllerSelect")
    assert {int(k): str(v) for k, v in active.choices.items()} == {
        spec.value: spec.label for spec in LAWS.values()
    }
    assert {int(k): str(v) for k, v in select.choices.items()} == {
        0: "KEEP",
        **{spec.value + 1: spec.label for spec in LAWS.values()},
    }
    assert all(spec.label == spec.name.upper() for spec in LAWS.values())


def test_docs_list_every_law() -> None:
    index = (DBC.parents[1] / "docs" / "controllers" / "README.md").read_text()
    for name in NAMES:
        assert f"{name}.md" in index
        assert (DBC.parents[1] / "docs" / "controllers" / f"{name}.md").exists()


def outer(name: str, **sections: dict[str, Any]) -> Any:
    cfg = ControllerConfig(controller=name)
    af = sections.pop("antifragile", {})
    cfg = replace(cfg, antifragile=af, law_params=sections)
    return build_law(cfg).outer


big = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
anyf = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def inputs(draw: st.DrawFn, f: st.SearchStrategy[float]) -> tuple[ReferenceSample, Measured]:
    ref = ReferenceSample(
        0.0, draw(f), draw(f), draw(f), draw(f), draw(f), draw(f), draw(f), draw(f), draw(f)
    )
    meas = Measured(Pose(draw(f), draw(f), draw(f)), draw(f), draw(f))
    return ref, meas


def check_bounds(name: str, cmd: Any) -> None:
    assert math.isfinite(cmd.v_mps) and math.isfinite(cmd.omega_radps), name
    assert -V_MAX - 1e-9 <= cmd.v_mps <= V_MAX + 1e-9, name
    assert abs(cmd.omega_radps) <= OMEGA_MAX + 1e-9, name


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_output_finite_and_within_limits_for_any_finite_input(name: str, data: Any) -> None:
    law = outer(name)
    s = law.initial_state()
    for f in (big, anyf):
        for _ in range(3):
            ref, meas = data.draw(inputs(f))
            s, cmd, status = law.step(s, ref, meas, 0.05)
            check_bounds(name, cmd)
            if not status.finite:
                assert cmd.v_mps == 0.0 and cmd.omega_radps == 0.0


def mirror(ref: ReferenceSample, meas: Measured) -> tuple[ReferenceSample, Measured]:
    r = ReferenceSample(
        ref.t_s,
        ref.x_m,
        -ref.y_m,
        -ref.phi_rad,
        ref.v_mps,
        -ref.omega_radps,
        ref.a_mps2,
        -ref.alpha_radps2,
        -ref.kappa_1pm,
        -ref.dkappa_dt_1pms,
    )
    p = meas.pose
    return r, Measured(Pose(p.x_m, -p.y_m, -p.phi_rad), meas.v_mps, -meas.omega_radps)


small = st.floats(min_value=-0.5, max_value=0.5)


@st.composite
def near_path(draw: st.DrawFn) -> tuple[ReferenceSample, Measured]:
    x, y = draw(st.floats(-3, 3)), draw(st.floats(-3, 3))
    phi = draw(st.floats(-3, 3))
    ref = ReferenceSample(
        0.0, x, y, phi, draw(st.floats(0, 0.5)), draw(small), draw(small), draw(small),
        draw(small), draw(small),
    )  # fmt: skip
    meas = Measured(
        Pose(x + 0.2 * draw(small), y + 0.2 * draw(small), phi + draw(small)),
        draw(st.floats(0, 0.5)),
        draw(small),
    )
    return ref, meas


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_mirrored_reference_and_state_give_mirrored_commands(name: str, data: Any) -> None:
    # ADAPTIVE with a solve budget no loaded machine can overrun: its wall-clock fallback
    # would otherwise make the two runs differ by timing, not by symmetry
    sections = {"adaptive": {"solve_budget_s": 1.0}} if name == "adaptive" else {}
    a, b = outer(name, **sections), outer(name, **sections)
    sa, sb = a.initial_state(), b.initial_state()
    tol = 1e-5 if name == "adaptive" else 1e-9  # QP solved to OSQP's tolerance
    for _ in range(4):
        ref, meas = data.draw(near_path())
        mref, mmeas = mirror(ref, meas)
        sa, ca, _ = a.step(sa, ref, meas, 0.05)
        sb, cb, _ = b.step(sb, mref, mmeas, 0.05)
        assert math.isclose(ca.v_mps, cb.v_mps, abs_tol=tol), name
        assert math.isclose(ca.omega_radps, -cb.omega_radps, abs_tol=tol), name


# ---------------------------------------------------------------- ablations
REF = ReferenceSample(0.0, 0.0, 0.0, 0.0, 0.3, 0.2, 0.1, 0.05, 0.5, 0.4)
MEAS = Measured(Pose(-0.02, 0.03, 0.05), 0.28, 0.15)


def commands(law: Any, n: int = 5) -> list[tuple[float, float]]:
    s, out = law.initial_state(), []
    for _ in range(n):
        s, cmd, _ = law.step(s, REF, MEAS, 0.05)
        out.append((cmd.v_mps, cmd.omega_radps))
    return out


def test_ablation_variable_structure_off_is_the_plain_kinematic_law() -> None:
    on = outer("antifragile")
    off = outer("antifragile", antifragile={"variable_structure": False})
    assert isinstance(on, AntifragileOuterLoop) and isinstance(off, KinematicTrackingLaw)
    assert commands(on) != commands(off)


def test_ablation_singular_perturbation_pid_off_is_the_conventional_pid() -> None:
    on = build_law(ControllerConfig()).inner
    off = build_law(ControllerConfig(antifragile={"singular_perturbation_pid": False})).inner
    assert on.params.epsilon == 1.0e-3 and off.params.epsilon == 1.0
    s_on, u_on, _ = on.step(on.initial_state(), 3.0, 2.0, 0.01)
    s_off, u_off, _ = off.step(off.initial_state(), 3.0, 2.0, 0.01)
    _, u_on, _ = on.step(s_on, 3.0, 2.0, 0.01)
    _, u_off, _ = off.step(s_off, 3.0, 2.0, 0.01)
    assert u_on != u_off


def test_ablation_curvature_regime_off_changes_the_command_in_a_bend() -> None:
    on = outer("antifragile")
    off = outer("antifragile", antifragile={"curvature_regime": False})
    assert off.params.regime.enabled is False
    assert commands(on) != commands(off)


def test_ablation_switch_must_be_boolean() -> None:
    from afc_embedded.errors import ConfigError

    with pytest.raises(ConfigError, match="variable_structure"):
        ControllerConfig(antifragile={"variable_structure": 0.5}).validate()
