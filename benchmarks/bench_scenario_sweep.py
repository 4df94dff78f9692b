"""Every built-in scenario over several seeds, lock-step: stop reasons, plausibility trips,
stop delay after the fault's onset, and the chair's true top speed against its bound.

Run: ``.venv/bin/python benchmarks/bench_scenario_sweep.py`` (10 seeds, every built-in;
about 4 s per run on one core) or ``--seeds 3 --scenarios fault-free flat-left``. Prints one
line per run and a summary per scenario. The bound on true speed is 1.2 x the trajectory's
planned maximum x (r + 0.015 m) / r: a bump raises the rolling radius by up to 1.5 cm, the
only fault of the chair that makes it faster for the same wheel speed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim_plant.harness import ClosedLoop, LoopOptions
from sim_plant.scenario import builtin_names

SENSOR_FAULTS = ("encoder-stuck", "encoder-inverted", "encoder-jump")
CHAIR_FAULTS = ("fault-free", "flat-left", "flat-right", "bump-left", "bump-right", "cascade")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds 1..N per scenario (10)")
    ap.add_argument("--scenarios", nargs="*", default=None, help="default: every built-in")
    args = ap.parse_args()
    names = args.scenarios or builtin_names()
    runs = [(n, s) for n in names for s in range(1, args.seeds + 1)]
    bad = 0
    rows: dict[str, list[dict[str, object]]] = {}
    for name, seed in tqdm(runs, desc="sweep", unit="run", file=sys.stderr):
        loop = ClosedLoop(LoopOptions(scenario=name, seed=seed))
        try:
            r = loop.run().report
        finally:
            loop.close()
        bound = 1.2 * loop.trajectory.v_max_mps * (0.30 + 0.015) / 0.30
        ok = r["max_true_speed_mps"] < bound
        if name in CHAIR_FAULTS:
            ok = ok and r["stop_reason"] == "TRAJECTORY_DONE" and r["plausibility_trips"] == 0
        if name in SENSOR_FAULTS:
            ok = ok and r["stop_reason"] == "ENCODER_IMPLAUSIBLE" and r["stop_delay_s"] <= 0.5
        bad += not ok
        r["bound"] = bound
        r["ok"] = ok
        rows.setdefault(name, []).append(r)
        tqdm.write(
            f"{name:18s} seed {seed:2d}: {r['final_state']}/{r['stop_reason']} "
            f"trips {r['plausibility_trips']} delay {r['stop_delay_s']} "
            f"vmax {r['max_true_speed_mps']:.3f} (bound {bound:.3f}) "
            f"rmse {r['rmse_position_m']:.4f} {'ok' if ok else 'FAIL'}",
            file=sys.stdout,
        )
    print("\nsummary (scenario: runs ok / runs, worst true speed, worst stop delay)")
    for name, rs in rows.items():
        delays = [float(r["stop_delay_s"]) for r in rs if r["stop_delay_s"] is not None]  # type: ignore[arg-type]
        worst = max(delays) if delays else None
        vmax = max(float(r["max_true_speed_mps"]) for r in rs)  # type: ignore[arg-type]
        print(
            f"  {name:18s} {sum(bool(r['ok']) for r in rs)}/{len(rs)}  vmax {vmax:.3f} m/s  "
            f"delay {worst}"
        )
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
