"""The work of one control tick, counted in machine instructions: a figure the machine's
speed does not change.

This shared machine's speed varies by half from one minute to the next, and the tick's
wall time with it (bench_controllers prints both). Here the tick runs under valgrind's
callgrind, which counts the instructions executed, the same on every run of the same
code. Only the control tick is counted: the tick is called through a ctypes callback, and
callgrind collects inside ctypes' callback entry (``closure_fcn``) only. Ticks in which the
diagnosis bank runs its update (one in ten) are left out, as the median leaves them out;
so are the first 100 ticks (arming). The same count for the fixed loop that
bench_controllers uses as its speed reference gives the ratio it prints, free of the noise.

    python -m benchmarks --only bench_tick_work          (needs valgrind; skipped without)

The counts are instructions, not time: a tick that touches more memory or branches less
predictably costs more time per instruction (on this machine the tick runs at about a
third of the reference loop's instructions per second, the caches being cold after the
plant's step). Use it to compare two versions of the code, not as a time budget.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

SKIP_TICKS = 100  # the arming second
REF_RUNS = 100


def _child_tick(law: str, seconds: float) -> None:
    """Run the closed loop; route each regular tick through a ctypes callback."""
    import ctypes

    from afc_embedded.config import ControllerConfig
    from sim_plant.harness import ClosedLoop, LoopOptions

    loop = ClosedLoop(LoopOptions(controller=ControllerConfig(controller=law), duration_s=seconds))
    node = loop.controller
    tick = node._control_task.fn
    bank = node.diagnosis.bank
    counted, seen = [0], [0]
    callback = ctypes.CFUNCTYPE(None, ctypes.c_int64)(tick)

    def routed(now_ns: int) -> None:
        seen[0] += 1
        # The bank updates when this tick's row completes its window: leave those out.
        if seen[0] > SKIP_TICKS and len(bank._rows_z) < bank.p.rows_per_update - 1:
            counted[0] += 1
            callback(now_ns)
        else:
            tick(now_ns)

    node._control_task.fn = routed
    try:
        loop.run()
    finally:
        loop.close()
    print(f"counted {counted[0]}")


def _child_reference() -> None:
    import ctypes

    from benchmarks.bench_controllers import _reference_work

    callback = ctypes.CFUNCTYPE(None, ctypes.c_int64)(lambda _: _reference_work())
    for _ in range(REF_RUNS):
        callback(0)
    print(f"counted {REF_RUNS}")


def _count(args: list[str]) -> tuple[int, int]:
    """(instructions, calls counted) of one child run under callgrind."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        proc = subprocess.run(
            [
                "valgrind",
                "--tool=callgrind",
                "--collect-atstart=no",
                "--toggle-collect=closure_fcn",
                f"--callgrind-out-file={out}",
                sys.executable,
                "-m",
                "benchmarks.bench_tick_work",
                *args,
            ],
            capture_output=True,
            text=True,
            check=False,
            env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])},
        )
        counted = [ln for ln in proc.stdout.splitlines() if ln.startswith("counted ")]
        if proc.returncode != 0 or not counted or not out.exists():
            raise RuntimeError(f"callgrind run {args} failed: {proc.stderr[-2000:]}")
        total = next(
            int(ln.split()[1]) for ln in out.read_text().splitlines() if ln.startswith("summary:")
        )
    return total, int(counted[0].split()[1])


def run(quick: bool) -> dict[str, Any]:
    if shutil.which("valgrind") is None:
        print("valgrind not installed: skipped (apt install valgrind)")
        return {"skipped": "valgrind not installed"}
    laws = ["antifragile"] if quick else ["antifragile", "robust", "adaptive", "resilient"]
    seconds = 3.0 if quick else 5.0
    jobs = [["ref"]] + [["tick", law, str(seconds)] for law in laws]
    with ThreadPoolExecutor(max_workers=2) as pool:  # two cores; each run is one process
        results = list(pool.map(_count, jobs))
    ref_total, ref_n = results[0]
    ref = ref_total / ref_n
    print(f"reference loop: {ref / 1e3:.0f} k instructions per run")
    out: dict[str, Any] = {"reference_loop_instructions": ref, "laws": {}}
    for law, (total, n) in zip(laws, results[1:], strict=True):
        per = total / n
        print(
            f"{law:12s} {per / 1e3:6.0f} k instructions per control tick ({n} regular ticks), "
            f"{per / ref:.3f} reference loops"
        )
        out["laws"][law] = {"instructions_per_tick": per, "ticks": n, "over_reference": per / ref}
    return out


if __name__ == "__main__":
    if sys.argv[1:2] == ["tick"]:
        _child_tick(sys.argv[2], float(sys.argv[3]))
    elif sys.argv[1:2] == ["ref"]:
        _child_reference()
    else:
        run(quick="--quick" in sys.argv)
