"""The lock-step run's cost outside the node code, before and after the speed-ups: CPU time
of one run with python-can's VirtualBus (deepcopy per receiver), a scorer that decodes
every frame and a recorder that copies every frame ("old"), against the committed code
("new": FastVirtualBus, the scorer's id filter, the recorder's stamp-and-restore).
Alternates the two in one process so both see the same machine load; checks that the
figures (RMSE) are the same. Prints figures; asserts nothing.

    python benchmarks/bench_lockstep_bus.py [--seconds 15] [--repeat 3]
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

from afc_embedded.runtime import scorer
from sim_plant import harness, recording
from sim_plant.evaluation.runs import RunSpec, run_one
from sim_plant.fast_virtual import FastVirtualBus

_NEW_TAP = recording.BusRecorder.tap
_NEW_INIT = scorer.TruthScorer.__init__


def _old_tap(self: recording.BusRecorder, msg: can.Message) -> None:
    m = copy.copy(msg)
    m.timestamp = self._clock.now_ns() / 1e9
    self._logger.on_message_received(m)
    self.frames += 1


def _old_init(
    self: scorer.TruthScorer, bus: can.BusABC, codec: Any, *, scored_only: bool = False
) -> None:
    _NEW_INIT(self, bus, codec)
    self._foreign = frozenset()  # decode every frame, as before


def _use(old: bool) -> None:
    setattr(harness, "FastVirtualBus", VirtualBus if old else FastVirtualBus)  # noqa: B010
    recording.BusRecorder.tap = _old_tap if old else _NEW_TAP  # type: ignore[method-assign]
    scorer.TruthScorer.__init__ = _old_init if old else _NEW_INIT  # type: ignore[method-assign]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--seconds", type=float, default=15.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cpu: dict[str, list[float]] = {"old": [], "new": []}
    rmse: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as d:
        log = str(Path(d) / "run.blf")
        run_one(RunSpec("antifragile", "bump-left", 0, {}, 2.0, log))  # warm-up
        for _ in range(args.repeat):
            for name in ("old", "new"):
                _use(name == "old")
                c0 = time.process_time()
                r = run_one(RunSpec("antifragile", "bump-left", 0, {}, args.seconds, log))
                cpu[name].append(time.process_time() - c0)
                rmse[name] = r["rmse"]
    _use(False)
    old, new = statistics.median(cpu["old"]), statistics.median(cpu["new"])
    print(
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; antifragile, "
        f"bump-left, {args.seconds:g} s simulated, recorded, {args.repeat} runs each"
    )
    print(f"  old: CPU median {old:.3f} s  {[round(x, 3) for x in cpu['old']]}")
    print(f"  new: CPU median {new:.3f} s  {[round(x, 3) for x in cpu['new']]}")
    print(f"  new / old = {new / old:.3f}; same RMSE: {rmse['old'] == rmse['new']}")


if __name__ == "__main__":
    main()
