"""Keep Python's garbage collector out of the control period.

A full (oldest-generation) collection walks every container object the process holds. After
start-up a node holds 100-200 thousand of them (numpy, scipy, cantools' database, the
trajectory, the filter bank), so one full collection in the loop took 33-35 ms on this
project's development machine, more than three 10 ms control periods: the overrun budget
(3 missed activations) then stops the chair. On a slower board, or under an emulator, the
same pause is 10-20 times longer. Real-time Python services handle this the same way:

- collect once, then ``gc.freeze()`` everything alive at the end of start-up, so that the
  collector never walks those objects again (they live as long as the process anyway);
- keep the collector on for what the loop itself allocates (young generations are cheap);
- watch every pause, and report the longest, so that a regression shows in the node's
  summary line rather than as an unexplained OVERRUN.

Call :func:`prepare_for_realtime` in a node's ``main()`` right before its loop starts, never
from library code (freezing is a process-wide decision).
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass
from typing import Any


@dataclass(eq=False)  # one watch per loop, found in gc.callbacks by identity
class GcPauses:
    """Every collection's duration while the loop runs (a ``gc.callbacks`` entry)."""

    frozen: int = 0  # objects moved out of the collector's reach at start
    collections: int = 0
    full_collections: int = 0  # of the oldest generation (2)
    longest_s: float = 0.0
    _t0: float = 0.0

    def __call__(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        self.collections += 1
        if info.get("generation") == 2:
            self.full_collections += 1
        self.longest_s = max(self.longest_s, time.perf_counter() - self._t0)

    def line(self) -> str:
        return (
            f"gc: {self.frozen} objects frozen at start, {self.collections} collections "
            f"({self.full_collections} full), longest {self.longest_s * 1e3:.2f} ms"
        )

    def stop(self) -> None:
        if self in gc.callbacks:
            gc.callbacks.remove(self)


def prepare_for_realtime() -> GcPauses:
    """Collect, freeze what start-up left alive, and start watching the collector's pauses."""
    gc.collect()
    gc.freeze()
    watch = GcPauses(frozen=gc.get_freeze_count())
    gc.callbacks.append(watch)
    return watch
