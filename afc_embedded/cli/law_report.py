"""The demo report's lines about the control law: fallbacks and live switches."""

from __future__ import annotations

from typing import Any


def law_lines(r: dict[str, Any]) -> list[str]:
    lines = [f"  law fallbacks {r.get('law_fallbacks', 0)} (outer steps)"]
    for ev in r.get("law_switches", []):
        lines.append(
            f"  live switch at {ev['t_s']:.2f} s: {ev['from']} -> {ev['to']}; largest "
            f"wheel set-point change per tick {ev['max_target_step_after_radps']:.4f} rad/s "
            f"after (before: {ev['max_target_step_before_radps']:.4f}), motor voltage "
            f"{ev['max_volt_step_after_v']:.3f} V after "
            f"(before: {ev['max_volt_step_before_v']:.3f})"
        )
    return lines
