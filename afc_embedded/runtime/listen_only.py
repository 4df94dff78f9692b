"""A bus wrapper that never transmits: ``afc-controller --dry-run`` and ``--check``.

Every ``send`` is counted and dropped, so the node reads, computes and logs exactly as it
would on the chair and nothing reaches the bus. For a guarantee below this process, also put
the interface itself in listen-only mode (SocketCAN: ``ip link set can0 type can bitrate
500000 listen-only on``): then the controller cannot even acknowledge frames.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import can


class ListenOnlyBus:
    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.suppressed: Counter[int] = Counter()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.suppressed[msg.arbitration_id] += 1

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.inner.recv(timeout)

    def shutdown(self) -> None:
        self.inner.shutdown()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)
