"""afc-eval's command line: --help teaches for every subcommand, bad input is one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.cli_helpers import run_script

SUBCOMMANDS = ("table1", "cascade", "plot", "sweep", "ablation", "report")


def test_top_level_help_lists_every_subcommand() -> None:
    r = run_script("afc-eval", "--help", timeout=60)
    assert r.returncode == 0, r.stderr
    for name in SUBCOMMANDS:
        assert name in r.stdout


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_subcommand_help_has_examples(name: str) -> None:
    r = run_script("afc-eval", name, "--help", timeout=60)
    assert r.returncode == 0, r.stderr
    assert "examples:" in r.stdout and f"afc-eval {name}" in r.stdout


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["table1"], "--out"),
        (["table1", "--out", "OUT", "--seeds", "0"], "expected a whole number >= 1"),
        (["table1", "--out", "OUT", "--controllers", "no-such-law"], "'no-such-law' is not"),
        (["sweep", "--out", "OUT", "--amplitudes", "a:b"], "expected LO:HI:N"),
        (["sweep", "--out", "OUT", "--amplitudes", "0,1,3"], "evenly spaced"),
        (["sweep", "--out", "OUT", "--onsets", "-1"], "expected finite numbers >= 0"),
        (["nope"], "invalid choice: 'nope'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args: list[str], needle: str, tmp_path: Path) -> None:
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in args]
    r = run_script("afc-eval", *argv, timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
    assert "Traceback" not in r.stderr
