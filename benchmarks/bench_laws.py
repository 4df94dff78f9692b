"""Hot-path timing of the ANTIFRAGILE outer step and the inner PID step.

Run: ``.venv/bin/python benchmarks/bench_laws.py``. Prints microseconds per call (best of
several repeats, so scheduler noise is excluded); the target is < 30 us each.
"""

from __future__ import annotations

import math
import platform
import timeit

from afc_embedded.control.antifragile import AntifragileOuterLoop
from afc_embedded.control.inner_pid import SingularPerturbationPid
from afc_embedded.control.kinematics import wheel_setpoints
from afc_embedded.control.types import Measured, Pose, ReferenceSample


def main() -> None:
    outer = AntifragileOuterLoop()
    pid = SingularPerturbationPid()
    ref = ReferenceSample(1.0, 1.0, 0.5, 0.3, 0.8, 0.4, 0.1, 0.05, 0.5, 0.2)
    meas = Measured(Pose(1.02, 0.47, 0.33), 0.78, 0.41)
    o_state = outer.initial_state(0.8)
    p_state = pid.initial_state()
    _, cmd, _ = outer.step(o_state, ref, meas, 0.05)

    def outer_step() -> None:
        outer.step(o_state, ref, meas, 0.05)

    def pid_step() -> None:
        pid.step(p_state, 3.1, 3.0, 0.01)

    def eq18() -> None:
        wheel_setpoints(cmd, 0.30, 0.30)

    n = 20000
    print(f"python {platform.python_version()} on {platform.machine()} / {platform.processor()}")
    for name, fn in (
        ("antifragile outer step", outer_step),
        ("inner PID step", pid_step),
        ("eq. 18 wheel set-points", eq18),
    ):
        best = min(timeit.repeat(fn, number=n, repeat=7)) / n * 1e6
        print(f"{name:26s} {best:7.2f} us/call")
    # one 50 ms node period: 1 outer + 5 x 2 PID steps + 1 eq. 18
    per = min(timeit.repeat(outer_step, number=n, repeat=5)) / n
    per += 10 * min(timeit.repeat(pid_step, number=n, repeat=5)) / n
    print(f"{'per 50 ms period (1+10)':26s} {per * 1e6:7.2f} us  ({per / 0.05 * 100:.3f} % CPU)")
    assert math.isfinite(per)


if __name__ == "__main__":
    main()
