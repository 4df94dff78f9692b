"""Configuration: bad input is one clear error naming the file and field."""

from __future__ import annotations

from pathlib import Path

import pytest

from afc_embedded.config import ControllerConfig, load_config
from afc_embedded.errors import ConfigError


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "chair.toml"
    p.write_text(text)
    return p


def test_defaults_validate() -> None:
    assert ControllerConfig().validate() == ControllerConfig()


def test_a_good_file_overrides_fields(tmp_path: Path) -> None:
    cfg = load_config(
        write(tmp_path, "[safety]\nencoder_timeout_s = 0.05\n[antifragile]\nlambda_1 = 2.5\n")
    )
    assert cfg.safety.encoder_timeout_s == 0.05
    assert cfg.antifragile["lambda_1"] == 2.5


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[safety]\nencoder_timeout_s = 0\n", "safety.encoder_timeout_s"),
        ("[safety]\nencoder_timeout_s = 1e9\n", "safety.encoder_timeout_s"),
        ("[safety]\ndrive_timeout_s = nan\n", "safety.drive_timeout_s"),
        ("[safety]\nbogus = 1\n", "unknown key(s) bogus"),
        ('controller = "pid"\n', "controller: unknown 'pid'"),
        ("[antifragile]\nlambda_1 = nan\n", "antifragile.lambda_1"),
        ("[antifragile]\nQ1 = 1.0\n", "unknown key(s) Q1"),
        ("[inner_pid]\nk1 = -1.0\n", "k1"),
        ("[rates]\nouter_period_s = 0.033\n", "whole multiple"),
        ("[geometry]\nwheel_radius_m = -0.3\n", "geometry.wheel_radius_m"),
        ("[safety]\ne2e_max_delta_counter = 15\n", "safety.e2e_max_delta_counter"),
        ("this is not toml", "not valid TOML"),
        ("wheel = 1\n", "unknown key 'wheel'"),
    ],
)
def test_bad_values_name_file_and_field(tmp_path: Path, text: str, needle: str) -> None:
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert needle in str(e.value)
    assert str(p) in str(e.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such configuration file"):
        load_config(tmp_path / "nope.toml")
