"""Input ports with freshness: a value counts only while it is younger than its timeout."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Port:
    """Latest accepted value of one CAN message, with the node-clock time it arrived."""

    timeout_ns: int
    values: dict[str, float] = field(default_factory=dict)
    rx_ns: int | None = None
    updates: int = 0

    def put(self, values: dict[str, float], now_ns: int) -> None:
        self.values = values
        self.rx_ns = now_ns
        self.updates += 1

    def fresh(self, now_ns: int) -> bool:
        # Stale once the age reaches the timeout: with a 3T timeout, two lost frames in a
        # row pass and the third trips (docs/safety.md, W4).
        return self.rx_ns is not None and now_ns - self.rx_ns < self.timeout_ns

    def age_s(self, now_ns: int) -> float:
        return float("inf") if self.rx_ns is None else (now_ns - self.rx_ns) / 1e9

    def clear(self) -> None:
        self.values = {}
        self.rx_ns = None
