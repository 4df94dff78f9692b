"""``afc-controller --check``: a listen-only bring-up report, one verdict line per item.

The controller node runs listen-only for a few seconds (its bus wrapped so that nothing is
sent) while a tap counts every frame per id. Then: which nodes answer, each stream's rate
against its nominal cycle time, the E2E state of the protected streams, and the drives'
heartbeat and enable state (before arming no drive may be enabled).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import can

from afc_embedded.drives.base import DriveAdapter
from afc_embedded.protocol.codec import WheelchairCodec

RATE_TOLERANCE = 0.2  # measured rate within +-20 % of nominal is OK


@dataclass(frozen=True)
class Stream:
    frame_id: int
    name: str
    cycle_s: float
    e2e: bool = False


@dataclass(frozen=True)
class Verdict:
    item: str
    ok: bool
    text: str

    def line(self) -> str:
        return f"{'OK  ' if self.ok else 'FAIL'}  {self.item:<34} {self.text}"


class FrameCounter:
    def __init__(self) -> None:
        self.counts: Counter[int] = Counter()

    def __call__(self, msg: can.Message) -> None:
        if not msg.is_error_frame:
            self.counts[msg.arbitration_id] += 1


def expected_streams(codec: WheelchairCodec, drive: DriveAdapter) -> list[Stream]:
    names = ["DriveCommand", "ImuYawRate", *drive.consumed]
    out = [
        Stream(codec.frame_id(n), n, codec.cycle_time_s(n), codec.is_protected(n)) for n in names
    ]
    out += [Stream(i, n, c) for i, (n, c) in drive.streams().items()]
    return out


def rate_verdict(s: Stream, count: int, duration_s: float) -> Verdict:
    item = f"{s.name} (0x{s.frame_id:03x})"
    nominal = 1.0 / s.cycle_s if s.cycle_s > 0 else 0.0
    rate = count / duration_s
    if count == 0:
        return Verdict(item, False, f"no frames in {duration_s:.1f} s (expected {nominal:.1f}/s)")
    ok = nominal == 0.0 or abs(rate - nominal) <= RATE_TOLERANCE * nominal
    word = "rate" if ok else ("too slow" if rate < nominal else "too fast")
    return Verdict(item, ok, f"{word}: {rate:.1f}/s against {nominal:.1f}/s nominal")


def report(
    codec: WheelchairCodec,
    drive: DriveAdapter,
    counter: FrameCounter,
    duration_s: float,
    now_ns: int,
) -> list[Verdict]:
    before_start = drive.silent_until_started()
    out = []
    for s in expected_streams(codec, drive):
        count = counter.counts[s.frame_id]
        if count == 0 and s.frame_id in before_start:
            item = f"{s.name} (0x{s.frame_id:03x})"
            out.append(Verdict(item, True, f"none, as expected: {before_start[s.frame_id]}"))
        else:
            out.append(rate_verdict(s, count, duration_s))
    errors = codec.e2e_error_count()
    out.append(Verdict("E2E (protected streams)", errors == 0, f"{errors} rejected frames"))
    for h in drive.health(now_ns):
        item = f"drive {h.name} (node {h.node_id})"
        if not h.alive:
            out.append(Verdict(item, False, "no heartbeat"))
        elif h.enabled:
            out.append(Verdict(item, False, f"ENABLED before arming: {h.state}"))
        elif h.error:
            out.append(Verdict(item, False, f"error 0x{h.error:08x}, {h.state}"))
        else:
            out.append(Verdict(item, True, f"heartbeat, not enabled: {h.state}"))
    out.append(
        Verdict(
            "encoder direction and scale",
            True,
            "not checked without --jog (wheels lifted, docs/hil.md)",
        )
    )
    return out
