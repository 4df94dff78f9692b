"""``afc-demo`` as a user runs it: report printed, JSON keys, plot written, bounds met."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tests.cli_helpers import run_script

REQUIRED_KEYS = (
    "rmse_x_e_m", "rmse_y_e_m", "rmse_phi_e_rad", "rmse_position_m", "rmse_heading_rad",
    "duration_s", "frames_sent", "frames_received", "e2e_errors", "overruns",
)  # fmt: skip


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, dict[str, object]]:
    d = tmp_path_factory.mktemp("demo")
    r = run_script("afc-demo", "--json", "report.json", "--no-progress", cwd=d, timeout=300)
    assert r.returncode == 0, r.stderr
    return d, r.stdout, json.loads((d / "report.json").read_text())


def test_report_has_the_documented_keys(demo_run: tuple[Path, str, dict[str, object]]) -> None:
    _, stdout, report = demo_run
    for key in REQUIRED_KEYS:
        assert key in report, key
        v = report[key]
        assert isinstance(v, (int, float)) and math.isfinite(v), (key, v)
    assert "RMSE vs ground truth" in stdout
    assert report["scenario"] == "fault-free"


def test_fault_free_circuit_meets_the_bounds(demo_run: tuple[Path, str, dict[str, object]]) -> None:
    _, _, r = demo_run
    assert float(r["rmse_position_m"]) <= 0.05  # type: ignore[arg-type]
    assert float(r["rmse_heading_rad"]) <= 0.10  # type: ignore[arg-type]
    # The whole circuit was tracked, to its end.
    assert r["stop_reason"] == "TRAJECTORY_DONE"
    assert float(r["duration_s"]) > float(r["trajectory_duration_s"])  # type: ignore[arg-type]
    assert r["e2e_errors"] == 0
    assert r["overruns"] == 0
    assert int(r["frames_sent"]) > int(r["frames_received"]) > 0  # type: ignore[call-overload]


def test_plot_is_a_png(demo_run: tuple[Path, str, dict[str, object]]) -> None:
    d, stdout, _ = demo_run
    png = d / "afc-demo.png"
    assert png.exists()
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000  # a drawn figure, not an empty canvas
    assert "afc-demo.png" in stdout


def test_demo_tracks_a_user_waypoints_file(tmp_path: Path) -> None:
    route = Path(__file__).resolve().parents[2] / "examples" / "corridor.csv"
    r = run_script("afc-demo", "--waypoints", str(route), "--json", "r.json", "--no-plot",
                   "--no-progress", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["trajectory"] == "waypoints"
    assert rep["stop_reason"] == "TRAJECTORY_DONE"
    assert rep["rmse_position_m"] <= 0.05 and rep["rmse_heading_rad"] <= 0.10
    assert not (tmp_path / "afc-demo.png").exists()
