"""The shipped example configuration loads and equals the defaults it documents."""

from __future__ import annotations

from pathlib import Path

from afc_embedded.config import ControllerConfig, load_config
from afc_embedded.control.registry import build_cascade

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "chair.toml"


def test_example_config_is_the_documented_defaults() -> None:
    cfg = load_config(EXAMPLE)
    d = ControllerConfig()
    assert (cfg.geometry, cfg.rates, cfg.safety) == (d.geometry, d.rates, d.safety)
    ex, de = build_cascade(cfg), build_cascade(d)
    assert ex.outer.params == de.outer.params  # type: ignore[attr-defined]
    assert ex.inner.params == de.inner.params
