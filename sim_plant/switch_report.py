"""The control-law part of the closed loop's report: fallbacks and live switches."""

from __future__ import annotations

from typing import Any

from afc_embedded.runtime.controller_node import ControllerNode


def law_report(c: ControllerNode) -> dict[str, Any]:
    """Law fallbacks, the law running at the end, and each live switch with its steps."""
    return {
        "law_fallbacks": c.counters.law_fallbacks,
        "active_controller": c.active_law,
        "law_switches": [
            {
                "t_s": ev.t_s,
                "from": ev.from_law,
                "to": ev.to_law,
                "max_target_step_after_radps": ev.max_target_step_after,
                "max_target_step_before_radps": ev.max_target_step_before,
                "max_volt_step_after_v": ev.max_volt_step_after,
                "max_volt_step_before_v": ev.max_volt_step_before,
            }
            for ev in c.switch_monitor.events
        ],
    }
