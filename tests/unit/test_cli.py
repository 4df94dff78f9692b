"""Command lines: --help teaches, bad input is one clear line and a non-zero exit,
and nothing is opened before the input is known to be good."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.cli_helpers import run_script

SCRIPTS = ("afc-controller", "afc-sim-plant", "afc-supervisor", "afc-demo")


@pytest.mark.parametrize("name", SCRIPTS)
def test_help_works_and_names_the_bus_options(name: str) -> None:
    r = run_script(name, "--help", timeout=60)
    assert r.returncode == 0, r.stderr
    assert "usage:" in r.stdout
    if name != "afc-demo":
        for opt in ("--bus", "--interface", "--channel", "--bitrate"):
            assert opt in r.stdout


@pytest.mark.parametrize(
    ("name", "args", "needle"),
    [
        ("afc-controller", ["--controller", "pid"], "invalid choice: 'pid'"),
        ("afc-controller", ["--rate", "-5"], "expected a finite number > 0"),
        ("afc-controller", ["--rate", "nan"], "expected a finite number > 0"),
        ("afc-controller", ["--config", "/nonexistent/chair.toml"], "/nonexistent/chair.toml"),
        ("afc-controller", ["--dbc", "/nonexistent/x.dbc"], "/nonexistent/x.dbc"),
        ("afc-controller", ["--trajectory", "moon"], "unknown 'moon'"),
        ("afc-controller", ["--bus", "vcan0", "-i", "pcan"], "cannot be combined"),
        ("afc-controller", ["--log", "frames.xyz"], "unknown log format"),
        ("afc-controller", ["--rate", "100", "--outer-rate", "30"], "whole multiple"),
        ("afc-sim-plant", ["--scenario", "no-such-scenario"], "no-such-scenario"),
        ("afc-sim-plant", ["--start", "1,2"], "--start"),
        ("afc-sim-plant", ["--command-timeout", "0"], "expected a finite number > 0"),
        ("afc-demo", ["--scenario", "nope"], "nope"),
        ("afc-demo", ["--duration", "-1"], "expected a finite number > 0"),
        ("afc-supervisor", ["--arm-after", "x"], "expected a number"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(name: str, args: list[str], needle: str) -> None:
    # -i with a nonsense interface: if the bus were opened first, the error would be
    # about the interface (exit 1), not about the input (exit 2).
    extra = [] if name == "afc-demo" or "--bus" in args else ["-i", "no_such_interface"]
    r = run_script(name, *args, *extra, timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
    assert "Traceback" not in r.stderr


def test_unknown_interface_is_a_clear_runtime_error() -> None:
    r = run_script("afc-controller", "-i", "no_such_interface", "--duration", "1", timeout=60)
    assert r.returncode == 1
    assert "cannot open CAN bus" in r.stderr
    assert "Traceback" not in r.stderr


def test_bad_config_value_names_file_and_field(tmp_path: Path) -> None:
    cfg = tmp_path / "chair.toml"
    cfg.write_text("[safety]\nencoder_timeout_s = 0.0\n")
    r = run_script("afc-controller", "--config", str(cfg), "-i", "no_such_interface")
    assert r.returncode == 2
    assert str(cfg) in r.stderr and "safety.encoder_timeout_s" in r.stderr
