"""The example configuration's [drive] section is the documented default."""

from __future__ import annotations

from pathlib import Path

from afc_embedded.config import ControllerConfig, load_config

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "chair.toml"


def test_example_drive_section_is_the_default() -> None:
    assert load_config(EXAMPLE).drive == ControllerConfig().drive
