"""afc-eval sweep: resumes after an interruption, and gives the same numbers on a Dask
LocalCluster as on the local pool."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from sim_plant.evaluation.sweep import Grid, read_done, run_sweep

GRID = Grid(
    fault="flat",
    wheel="left",
    amplitudes=(0.0, 0.02, 0.04),
    onsets=(1.0,),
    durations=(0.0,),
    controllers=("antifragile",),
    seeds=(0,),
    duration_s=4.0,
)


def metrics(summary: dict[str, Any]) -> list[tuple[float, float]]:
    return [(c["amplitude"], c["metric"]) for c in summary["cells"]]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    # The local process pool (two workers), as `afc-eval sweep` runs by default.
    return run_sweep(tmp_path_factory.mktemp("ref"), GRID, jobs=2, progress=False)


def test_reference_sweep_is_sane(reference: dict[str, Any]) -> None:
    m = metrics(reference)
    assert [a for a, _ in m] == [0.0, 0.02, 0.04]
    # A larger flat tyre hurts more; amplitude 0 is the fault-free chair.
    assert m[0][1] < m[1][1] < m[2][1]
    c = reference["controllers"]["antifragile"]
    assert c["curvature"] == pytest.approx((m[2][1] + m[0][1]) / 2 - m[1][1])
    assert c["verdict"] in ("fragile", "robust", "antifragile")


class InterruptError(Exception):
    pass


def test_interrupted_sweep_resumes_where_it_stopped(
    tmp_path: Path, reference: dict[str, Any]
) -> None:
    def stop_after_first(_: dict[str, Any]) -> None:
        raise InterruptError

    with pytest.raises(InterruptError):
        run_sweep(tmp_path, GRID, jobs=1, progress=False, on_result=stop_after_first)
    lines = (tmp_path / "results.jsonl").read_text().splitlines()
    assert len(lines) == 1
    # A run killed while writing leaves a torn last line: it is ignored, not fatal.
    with (tmp_path / "results.jsonl").open("a") as f:
        f.write('{"cell": {"controller": "anti')
    done_before = read_done(tmp_path / "results.jsonl")
    assert len(done_before) == 1
    ran: list[dict[str, Any]] = []
    summary = run_sweep(tmp_path, GRID, jobs=1, progress=False, on_result=ran.append)
    assert len(ran) == 2  # only the two missing cells ran again
    assert {json.dumps(r["cell"], sort_keys=True) for r in ran}.isdisjoint(done_before)
    assert metrics(summary) == metrics(reference)
    # A third call runs nothing.
    again: list[dict[str, Any]] = []
    run_sweep(tmp_path, GRID, jobs=1, progress=False, on_result=again.append)
    assert again == []


def test_dask_local_cluster_gives_the_local_pools_numbers(
    tmp_path: Path, reference: dict[str, Any]
) -> None:
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        summary = run_sweep(tmp_path, GRID, client=client, progress=False)
    assert metrics(summary) == metrics(reference)
    assert summary["timing"]["workers"] == 1
