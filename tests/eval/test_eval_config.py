"""afc-eval's controller list and configuration overrides: what this build lacks is one
clear error, and overrides go through the configuration's own validation."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from afc_embedded.config import ControllerConfig
from afc_embedded.errors import ConfigError
from sim_plant.evaluation import ablation, controllers
from sim_plant.evaluation.controllers import UnavailableError, apply_overrides, build_config


def test_controller_list_comes_from_the_controller_package() -> None:
    from afc_embedded.config import CONTROLLERS

    assert controllers.available_controllers() == tuple(CONTROLLERS)
    assert "antifragile" in controllers.available_controllers()


def test_unavailable_controller_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(controllers, "available_controllers", lambda: ("antifragile",))
    with pytest.raises(
        UnavailableError, match=r"controller 'robust' is not available in this build"
    ):
        build_config("robust")


def test_overrides_merge_sections_and_validate() -> None:
    cfg = apply_overrides(ControllerConfig(), {"safety": {"end_hold_s": 1.0}})
    assert cfg.safety.end_hold_s == 1.0
    assert cfg.safety.encoder_timeout_s == ControllerConfig().safety.encoder_timeout_s
    with pytest.raises(ConfigError, match=r"safety\.end_hold_s"):
        apply_overrides(ControllerConfig(), {"safety": {"end_hold_s": -1.0}})
    with pytest.raises(UnavailableError, match=r"'no_such_switch' is not a configuration key"):
        apply_overrides(ControllerConfig(), {"no_such_switch": True})
    with pytest.raises(UnavailableError, match=r"safety.nope is not a configuration key"):
        apply_overrides(ControllerConfig(), {"safety": {"nope": 1}})


def test_missing_ablation_switch_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    fake = {"full": {}, "no-x": {"antifragile": {"no_such_part": False}}}
    with pytest.raises(UnavailableError, match=r"not in this build: antifragile\.no_such_part"):
        ablation.check_switches(fake)


def test_the_controller_package_never_imports_the_simulator() -> None:
    # What runs on the chair must not depend on the simulator: not on the evaluation, not
    # on the demo's closed-loop harness (afc-demo lives in sim_plant/demo.py).
    root = Path(__file__).resolve().parents[2] / "afc_embedded"
    pattern = re.compile(r"^\s*(from|import)\s+sim_plant\b", re.M)
    offenders = [
        str(p.relative_to(root))
        for p in root.rglob("*.py")
        if pattern.search(p.read_text(encoding="utf-8"))
    ]
    assert offenders == []
    assert any(root.rglob("controller_node.py"))  # the walk really saw the package
