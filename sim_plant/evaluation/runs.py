"""One evaluation run (a whole closed loop in lock-step) and many of them on a pool.

A :class:`RunSpec` is plain data, so it goes to a worker process or a Dask worker as is;
:func:`run_one` builds the configuration there (through the configuration's validation),
runs :class:`~sim_plant.harness.ClosedLoop` and returns a plain dict. There is no second
simulation: every figure comes from the harness's own report.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from tqdm import tqdm

__all__ = [
    "ERRORS",
    "REPORT_KEYS",
    "PoolRun",
    "RunSpec",
    "run_one",
    "run_specs",
    "sidecar_path",
    "versions",
]

#: Table 1's three errors and the harness report's key for each.
ERRORS = ("x_e", "y_e", "phi_e")
REPORT_KEYS = {"x_e": "rmse_x_e_m", "y_e": "rmse_y_e_m", "phi_e": "rmse_phi_e_rad"}

Result = dict[str, Any]


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs; picklable and JSON-able."""

    controller: str
    scenario: str
    seed: int = 0
    # TOML-style configuration overrides (ablation switches, fault compensation, gains).
    overrides: Mapping[str, Any] = field(default_factory=dict)
    duration_s: float | None = None
    # Where to record the whole bus (a .blf or .asc path); a JSON sidecar goes beside it.
    record: str | None = None
    # Return the position error over time too (for the cascade plot).
    series: bool = False
    # Free label carried into the result (e.g. "paper" or "compensation").
    tag: str = ""

    def key(self) -> str:
        """A stable identity for resuming: the same spec gives the same key."""
        d = {
            "controller": self.controller,
            "scenario": self.scenario,
            "seed": self.seed,
            "overrides": self.overrides,
            "duration_s": self.duration_s,
            "tag": self.tag,
        }
        return json.dumps(d, sort_keys=True, default=str)


def sidecar_path(log: str | Path) -> Path:
    """``run.blf`` -> ``run.json``: the small description written beside each log."""
    return Path(log).with_suffix(".json")


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for dist in ("afc", "python-can", "cantools", "numpy"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:  # pragma: no cover - source checkout
            out[dist] = "unknown"
    return out


def run_one(spec: RunSpec) -> Result:
    """Run ``spec`` through the whole node code in lock-step; return its figures."""
    from sim_plant.evaluation.controllers import build_config
    from sim_plant.harness import ClosedLoop, LoopOptions

    cfg = build_config(spec.controller, spec.overrides, where=f"run {spec.controller}")
    loop = ClosedLoop(
        LoopOptions(
            controller=cfg,
            scenario=spec.scenario,
            seed=spec.seed,
            duration_s=spec.duration_s,
            record=spec.record,
        )
    )
    try:
        c0 = time.process_time()
        res = loop.run()
        cpu_s = time.process_time() - c0
        report = res.report
        lg = loop.scorer.log
        out: Result = {
            "controller": spec.controller,
            "scenario": spec.scenario,
            "seed": spec.seed,
            "tag": spec.tag,
            "overrides": dict(spec.overrides),
            "rmse": {e: report[REPORT_KEYS[e]] for e in ERRORS},
            "rmse_position_m": report["rmse_position_m"],
            "duration_s": report["duration_s"],
            "wall_time_s": report["wall_time_s"],
            # The worker's CPU time for the run: a figure the machine's load barely moves.
            "cpu_time_s": cpu_s,
            "samples_scored": report["samples_scored"],
            "final_state": report["final_state"],
            "stop_reason": report["stop_reason"],
            "e2e_errors": report["e2e_errors"],
            "overruns": report["overruns"],
            "record": spec.record,
            "key": spec.key(),
        }
        # Keys other issues add to the report (e.g. diagnosis.*) are carried through.
        out.update({k: v for k, v in report.items() if k.startswith("diagnosis")})
        if spec.series:
            out["t_s"] = list(lg.t_s)
            out["e_pos_m"] = [math.hypot(e[0], e[1]) for e in lg.errors]
        if spec.record:
            sidecar = {
                "controller": spec.controller,
                "scenario": spec.scenario,
                "scenario_faults": [asdict(f) for f in loop.scenario.faults],
                "seed": spec.seed,
                "overrides": dict(spec.overrides),
                "config": asdict(cfg),
                "log": Path(spec.record).name,
                "versions": versions(),
                "report": report,
            }
            sidecar_path(spec.record).write_text(
                json.dumps(sidecar, indent=2, sort_keys=True, default=str) + "\n"
            )
        return out
    finally:
        loop.close()


@dataclass
class PoolRun:
    """The results of :func:`run_specs`, in spec order, with the pool's timing."""

    results: list[Result]
    wall_s: float
    workers: int

    @property
    def simulated_s(self) -> float:
        return float(sum(r["duration_s"] for r in self.results))

    @property
    def sim_to_wall(self) -> float:
        return self.simulated_s / self.wall_s if self.wall_s > 0 else math.nan

    def timing(self) -> dict[str, float | int]:
        runs = [r["wall_time_s"] for r in self.results]
        cpu = sum(r.get("cpu_time_s", math.nan) for r in self.results)
        return {
            "cpu_s": cpu,
            # Wall over the ideal (CPU time spread over the workers): 1.0 on an idle machine.
            "wall_to_cpu_per_worker": self.wall_s / (cpu / self.workers) if cpu > 0 else math.nan,
            "runs": len(self.results),
            "workers": self.workers,
            "wall_s": self.wall_s,
            "simulated_s": self.simulated_s,
            "sim_to_wall": self.sim_to_wall,
            "run_wall_mean_s": sum(runs) / len(runs) if runs else math.nan,
            "run_wall_max_s": max(runs) if runs else math.nan,
        }


def default_jobs() -> int:
    return max(1, os.cpu_count() or 1)


def _local(specs: Sequence[RunSpec], jobs: int) -> Iterator[tuple[int, Result]]:
    if jobs <= 1:
        for i, s in enumerate(specs):
            yield i, run_one(s)
        return
    # Imported once here, so forked workers inherit it instead of each importing it again.
    import sim_plant.harness  # noqa: F401

    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(run_one, s): i for i, s in enumerate(specs)}
        try:
            for f in as_completed(futures):
                yield futures[f], f.result()
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def _dask(specs: Sequence[RunSpec], client: Any) -> Iterator[tuple[int, Result]]:
    from distributed import as_completed as dask_completed

    futures = client.map(run_one, list(specs), pure=False)
    index = {f.key: i for i, f in enumerate(futures)}
    try:
        for f in dask_completed(futures):  # type: ignore[no-untyped-call]
            yield index[f.key], f.result()
    except BaseException:
        client.cancel(futures)
        raise


def dask_client(address: str) -> Any:
    """A client of the Dask scheduler at ``address``; a clear error without the extra."""
    try:
        from distributed import Client
    except ImportError:
        raise SystemExit(
            "afc-eval: error: --dask needs the optional Dask extra: pip install 'afc[dask]'"
        ) from None
    return Client(address)  # type: ignore[no-untyped-call]


def run_specs(
    specs: Sequence[RunSpec],
    *,
    jobs: int | None = None,
    client: Any = None,
    desc: str = "afc-eval",
    progress: bool = True,
    on_result: Callable[[int, Result], None] | None = None,
) -> PoolRun:
    """Run every spec on a local process pool (``jobs`` workers, all cores by default) or
    on a Dask ``client``; results are handed to ``on_result`` as they come (in completion
    order) and returned in spec order. A progress bar with an ETA goes to stderr."""
    n_jobs = default_jobs() if jobs is None else max(1, jobs)
    n_jobs = min(n_jobs, max(1, len(specs)))
    results: list[Result | None] = [None] * len(specs)
    bar = tqdm(total=len(specs), desc=desc, unit="run", file=sys.stderr, disable=not progress)
    w0 = time.perf_counter()
    it = _dask(specs, client) if client is not None else _local(specs, n_jobs)
    try:
        for i, r in it:
            results[i] = r
            if on_result is not None:
                on_result(i, r)
            bar.update(1)
    finally:
        bar.close()
    wall = time.perf_counter() - w0
    workers = len(client.scheduler_info()["workers"]) if client is not None else n_jobs
    return PoolRun([r for r in results if r is not None], wall, workers)
