"""TruthScorer decodes the whole bus by default (a TESTER's E2E counts cover every frame);
with scored_only it skips what it does not score, and scores the same."""

from __future__ import annotations

from typing import cast

import can

from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.scorer import TruthScorer


def _frames() -> list[can.Message]:
    tx = WheelchairCodec.from_dbc()
    out = []
    for k in range(3):
        out.append(tx.encode("WheelEncoders", {"LeftCount": k, "RightCount": k}))
        out.append(tx.encode("SimTruth", {"TruthX": 1.0 + k, "TruthY": 2.0, "TruthHeading": 0.1}))
        out.append(
            tx.encode(
                "ReferenceState",
                {"RefTime": 0.01 * k, "RefX": 1.0, "RefY": 2.0, "RefHeading": 0.0},
            )
        )
    return out


class _Replay:
    def __init__(self, msgs: list[can.Message]) -> None:
        self._it = iter(msgs)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return next(self._it, None)


def _score(scored_only: bool) -> tuple[TruthScorer, WheelchairCodec]:
    codec = WheelchairCodec.from_dbc()
    s = TruthScorer(cast(can.BusABC, _Replay(_frames())), codec, scored_only=scored_only)
    s.poll()
    return s, codec


def test_default_decodes_every_frame_and_scored_only_skips_the_rest() -> None:
    full, full_codec = _score(False)
    lean, lean_codec = _score(True)
    assert {n for n, _ in full_codec.counters} >= {"WheelEncoders", "SimTruth", "ReferenceState"}
    assert "WheelEncoders" not in {n for n, _ in lean_codec.counters}
    assert full.frames_received == lean.frames_received == 9
    assert full.log.errors == lean.log.errors and len(full.log.errors) == 3
    assert full.log.rmse() == lean.log.rmse()
