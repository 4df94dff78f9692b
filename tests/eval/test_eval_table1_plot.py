"""afc-eval table1 and plot: the files' schema, the numbers equal direct ClosedLoop runs, and
a recorded run re-plots from its log alone (a fresh process, no in-memory state)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import can
import pytest

from afc_embedded.config import ControllerConfig
from sim_plant.evaluation.logread import read_run
from sim_plant.evaluation.table1 import run_table1
from sim_plant.harness import ClosedLoop, LoopOptions

# Long enough that the faults (onset 20 s) act for a while, short enough for the suite.
DURATION_S = 21.0
SCENARIOS = ["fault-free", "bump-left", "bump-right", "flat-left", "flat-right"]


@pytest.fixture(scope="module")
def table(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("table1")
    summary, _ = run_table1(
        out,
        ["antifragile"],
        seeds=1,
        compensation=False,
        duration_s=DURATION_S,
        jobs=2,
        progress=False,
    )
    return out, summary


_direct: dict[str, dict[str, Any]] = {}


def direct(scenario: str) -> dict[str, Any]:
    """The same run straight through ClosedLoop (no afc-eval code), once per scenario."""
    if scenario not in _direct:
        # The paper's conditions, which afc-eval table1 uses: no fault compensation.
        paper = ControllerConfig(fault_compensation=False)
        loop = ClosedLoop(
            LoopOptions(controller=paper, scenario=scenario, seed=0, duration_s=DURATION_S)
        )
        try:
            _direct[scenario] = loop.run().report
        finally:
            loop.close()
    return _direct[scenario]


def test_table1_files_and_schema(table: tuple[Path, dict[str, Any]]) -> None:
    out, _ = table
    for name in ("table1.md", "table1.csv", "table1.json"):
        assert (out / name).is_file(), name
    with (out / "table1.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {"controller", "scenario", "error", "rmse"} <= set(rows[0])
    # One row per controller, scenario and error: 1 x 5 x 3.
    assert len(rows) == 15
    assert {(r["scenario"], r["error"]) for r in rows} == {
        (s, e) for s in SCENARIOS for e in ("x_e", "y_e", "phi_e")
    }
    data = json.loads((out / "table1.json").read_text())
    assert data["scenarios"] == SCENARIOS
    assert len(data["rows"]) == 15 and len(data["ranks"]) == 3
    assert all(r["rank"] == 1 for r in data["ranks"])  # one controller: rank 1 of 1
    md = (out / "table1.md").read_text()
    assert "antifragile (paper)" in md and "1.3766" in md  # the paper's bump-left x_e
    assert "robust (this project) | not in this build" in md


def test_table1_numbers_equal_direct_closed_loop_runs(table: tuple[Path, dict[str, Any]]) -> None:
    out, _ = table
    with (out / "table1.csv").open() as f:
        got = {(r["scenario"], r["error"]): float(r["rmse"]) for r in csv.DictReader(f)}
    keys = {"x_e": "rmse_x_e_m", "y_e": "rmse_y_e_m", "phi_e": "rmse_phi_e_rad"}
    for scenario in ("fault-free", "flat-left"):
        rep = direct(scenario)
        for err, key in keys.items():
            assert got[(scenario, err)] == rep[key], (scenario, err)
    # The faults act inside the run: the columns are not all the same.
    assert got[("flat-left", "x_e")] != got[("fault-free", "x_e")]


def test_each_run_is_recorded_with_a_sidecar(table: tuple[Path, dict[str, Any]]) -> None:
    out, _ = table
    log = out / "runs" / "antifragile-flat-left-s0.blf"
    side = json.loads(log.with_suffix(".json").read_text())
    assert side["controller"] == "antifragile" and side["scenario"] == "flat-left"
    assert side["seed"] == 0 and side["log"] == log.name
    assert {"afc", "python-can", "cantools", "python"} <= set(side["versions"])
    assert side["config"]["geometry"]["wheel_radius_m"] == 0.30


def test_plot_from_the_log_alone_in_a_fresh_process(
    table: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    out, _ = table
    log = out / "runs" / "antifragile-flat-left-s0.blf"
    png = tmp_path / "replot.png"
    res = subprocess.run(
        [sys.executable, "-m", "sim_plant.evaluation.cli", "plot", str(log), "--out", str(png)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    assert png.is_file() and png.stat().st_size > 20_000
    # The RMSE recomputed from the log alone equals the live run's scorer, digit for digit.
    rep = direct("flat-left")
    assert f"position {rep['rmse_position_m']:.4f} m" in res.stdout
    run = read_run(log)
    assert run.truth_rmse()["rmse_x_e_m"] == pytest.approx(rep["rmse_x_e_m"], abs=1e-12)
    assert len(run.truth_log.errors) == rep["samples_scored"]


def test_plot_a_real_bus_log_without_simtruth(
    table: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    # What afc-controller --log writes on a real bus: ASC, wall-clock stamps, no SimTruth.
    out, _ = table
    src = out / "runs" / "antifragile-fault-free-s0.blf"
    real = tmp_path / "chair.asc"
    with can.LogReader(str(src)) as reader, can.Logger(str(real)) as writer:
        for msg in reader:
            if msg.arbitration_id != 0x700:
                msg.timestamp += 1.7e9
                writer.on_message_received(msg)
    png = tmp_path / "chair.png"
    res = subprocess.run(
        [sys.executable, "-m", "sim_plant.evaluation.cli", "plot", str(real), "--out", str(png)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    assert "no SimTruth in this log" in res.stdout
    assert png.is_file()
    run = read_run(real)
    assert not run.has_truth and run.frames["TrackingState.ERRORS"]
    # The time axis is relative to the log's first frame, whatever the stamps' epoch.
    t, _ = run.series("ReferenceState", "RefX")
    assert t[0] >= 0.0 and 15.0 < t[-1] <= DURATION_S


def test_plot_bad_input_is_one_line(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "sim_plant.evaluation.cli", "plot", str(tmp_path / "none.blf")],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert res.returncode == 2
    assert res.stderr.strip().endswith("none.blf: no such log file")
