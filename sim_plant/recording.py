"""Record a closed-loop run's whole bus to a CAN log file that python-can writes.

The controller node sees every frame on the bus (it receives all the others' frames and
taps its own before sending), so its ``frame_tap`` is the whole bus in order. In lock-step
the frames are stamped with the simulated clock, so the log's time axis is the run's time.
The format follows the file's suffix, as in ``can.Logger``: ``.blf`` (compact, binary) or
``.asc`` (text) are the standard ones the evaluation uses.
"""

from __future__ import annotations

from pathlib import Path

import can

from afc_embedded.runtime.clock import Clock

__all__ = ["LOG_SUFFIXES", "BusRecorder"]

#: Formats python-can writes and reads back (``can.Logger`` / ``can.LogReader``).
LOG_SUFFIXES = (".blf", ".asc", ".log", ".trc", ".csv")


class BusRecorder:
    """A frame tap that writes every frame to ``path``, stamped by ``clock``."""

    def __init__(self, path: str | Path, clock: Clock) -> None:
        p = Path(path)
        if p.suffix.lower() not in LOG_SUFFIXES:
            raise ValueError(
                f"record {p}: unknown CAN log format {p.suffix!r}; use one of {LOG_SUFFIXES}"
            )
        p.parent.mkdir(parents=True, exist_ok=True)
        self.path = p
        self._clock = clock
        self._logger = can.Logger(str(p))
        self.frames = 0
        self._closed = False

    def tap(self, msg: can.Message) -> None:
        # The writer packs the frame at once, so the node's own object is stamped for the
        # call and given its timestamp back (cheaper than a copy of every frame).
        kept = msg.timestamp
        msg.timestamp = self._clock.now_ns() / 1e9
        try:
            self._logger.on_message_received(msg)
        finally:
            msg.timestamp = kept
        self.frames += 1

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._logger.stop()
