"""The controlled stop at full speed, on the chair's true speed (lock-step).

Run: ``.venv/bin/python benchmarks/bench_controlled_stop.py`` (about half a minute). For a
release of the run switch, a stop request and a lost ``DriveCommand`` stream at the circuit's
top speed, prints the true speed at the stop, the peak true deceleration over 50 ms windows
(required: at most the configured 1.0 m/s^2 + 10 %), when BRAKE came and at what true speed
(required: standstill, or the ramp's time bound v0 / decel + 0.3 s).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the rig: tests/integration

from tests.integration import test_controlled_stop as t
from tests.integration.conftest import Rig


def main() -> int:
    for how in ("release", "stop request", "drive stream lost"):
        rig = Rig(record=False)
        try:
            t._at_full_speed(rig)
            v0 = t._true_speed(rig)
            t0 = rig.now_ns
            if how == "release":
                rig.supervisor.run = False
            elif how == "stop request":
                rig.supervisor.stop = True
            else:
                rig.supervisor.silent = True
            trace = t._trace(rig, 1.5)
            peak = t._peak_decel(trace)
            t_b, v_b, _ = next(x for x in trace if x[2] == 0)
            lc = rig.controller.lifecycle
            print(
                f"{how:18s}: v0 {v0:.3f} m/s, peak true decel {peak:.3f} m/s^2, BRAKE after "
                f"{(t_b - t0) / 1e6:.0f} ms at {v_b:.4f} m/s (bound {(v0 + 0.3) * 1e3:.0f} ms), "
                f"{lc.state.name}/{lc.reason.name}"
            )
        finally:
            rig.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
