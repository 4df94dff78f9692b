"""The TOML sections of every law load through load_config and reach the law."""

from __future__ import annotations

from pathlib import Path

import pytest

from afc_embedded.config import load_config
from afc_embedded.control.registry import build_law
from afc_embedded.errors import ConfigError


def test_law_sections_load_and_reach_the_law(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text(
        'controller = "robust"\n'
        "[robust]\nmass_kg = 150.0\n"
        "[adaptive]\nhorizon = 12\n"
        "[resilient]\nlookahead_m = 0.4\n"
        "[pid]\nkp = 6.0\n"
        "[limits]\nv_jerk = 5.0\n"
        "[antifragile]\ncurvature_regime = false\n"
    )
    cfg = load_config(f)
    assert cfg.controller == "robust"
    robust = build_law(cfg)
    assert robust.outer.params.mass_kg == 150.0  # type: ignore[attr-defined]
    assert robust.inner.params.k1 == 6.0
    assert robust.limits.v_jerk == 5.0
    assert build_law(cfg, "adaptive").outer.params.horizon == 12  # type: ignore[attr-defined]
    assert build_law(cfg, "resilient").outer.params.lookahead_m == 0.4  # type: ignore[attr-defined]
    af = build_law(cfg, "antifragile").outer
    assert af.params.regime.enabled is False  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[robust]\nmass_kg = -1.0\n", "mass_kg"),
        ("[adaptive]\nhorizon = 1\n", "horizon"),
        ("[limits]\nv_decel = 0.0\n", "decel"),
        ("[resilient]\nbogus = 1.0\n", "bogus"),
        ("[mpc]\nhorizon = 10\n", "mpc"),
        ('controller = "pid"\n', "pid"),
    ],
)
def test_bad_law_sections_name_file_and_field(tmp_path: Path, text: str, needle: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=needle) as e:
        load_config(f)
    assert str(f) in str(e.value)
