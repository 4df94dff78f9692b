"""Live switching of the control law: the request decoded from ``DriveCommand.ControllerSelect``
and a monitor of the set-points around each switch (what the demo reports).

``ControllerSelect`` = 0 (KEEP) or the running law's own value keeps the law; any other
registered value asks for that law (``ActiveController`` + 1). The node applies the request
at its next control tick through ``TrackingCascade.engage_from`` (bumpless: the new law
starts from the state that reproduces the last wheel targets).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

from afc_embedded.control.registry import LAWS, law_by_value
from afc_embedded.control.types import WheelSpeeds

__all__ = ["SwitchEvent", "SwitchMonitor", "parse_switch", "requested_law"]


def requested_law(select: int, active: str) -> str | None:
    """The law a ``ControllerSelect`` value asks for, or None to keep ``active``."""
    if select <= 0:
        return None
    spec = law_by_value(select - 1)
    if spec is None or spec.name == active:
        return None
    return spec.name


@dataclass
class SwitchEvent:
    t_s: float
    from_law: str
    to_law: str
    # Largest per-tick change of the wheel targets (rad/s) and motor voltages (V) in the
    # ``window`` ticks after the switch, and in the same number of ticks before it.
    max_target_step_after: float = 0.0
    max_target_step_before: float = 0.0
    max_volt_step_after: float = 0.0
    max_volt_step_before: float = 0.0


@dataclass
class SwitchMonitor:
    """Per-tick wheel targets and voltages; measures the steps around each switch."""

    window: int = 10
    events: list[SwitchEvent] = field(default_factory=list)
    _history: list[tuple[float, float, float, float]] = field(default_factory=list)
    _watch: int = 0

    def switched(self, t_s: float, from_law: str, to_law: str) -> None:
        ev = SwitchEvent(t_s, from_law, to_law)
        ev.max_target_step_before, ev.max_volt_step_before = self._steps(self._history)
        self.events.append(ev)
        self._history = self._history[-1:]  # the tick before the switch starts the window
        self._watch = self.window

    def observe(self, targets: WheelSpeeds, volts: tuple[float, float]) -> None:
        self._history.append((targets.left_radps, targets.right_radps, volts[0], volts[1]))
        if self._watch > 0:
            self._watch -= 1
            if self._watch == 0 and self.events:
                ev = self.events[-1]
                ev.max_target_step_after, ev.max_volt_step_after = self._steps(self._history)
        if len(self._history) > self.window + 1 and self._watch == 0:
            del self._history[0]

    @staticmethod
    def _steps(h: list[tuple[float, float, float, float]]) -> tuple[float, float]:
        dt = dv = 0.0
        for a, b in itertools.pairwise(h):
            dt = max(dt, abs(b[0] - a[0]), abs(b[1] - a[1]))
            dv = max(dv, abs(b[2] - a[2]), abs(b[3] - a[3]))
        return dt, dv


def parse_switch(text: str) -> tuple[float, int]:
    """``"S:LAW"`` -> (S seconds, ControllerSelect value); ValueError explains a bad one."""
    at, sep, name = text.partition(":")
    spec = LAWS.get(name.strip().lower())
    try:
        t_s = float(at)
    except ValueError:
        t_s = math.nan
    if not sep or spec is None or not (math.isfinite(t_s) and t_s >= 0.0):
        raise ValueError(
            f"expected S:LAW with S >= 0 seconds and LAW one of {', '.join(LAWS)}, got {text!r}"
        )
    return t_s, spec.value + 1
