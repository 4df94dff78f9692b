"""The many-trial figures of docs/safety.md, in lock-step on the virtual bus.

Run: ``.venv/bin/python benchmarks/bench_safety_trials.py`` (about 3 minutes on 2 cores;
``--quick`` for a smoke run). Prints one block per figure:

1. encoder silence -> first zero command latency over N trials (<= 3T + T required), and
   non-zero commands after it (0 required), encoders returning with the switch held;
2. two / three consecutive lost encoder frames -> trip counts (0 / all required);
3. 1 % random loss of every plant frame for 10 simulated minutes -> false stops, and lost
   frames seen by the controller's E2E receivers vs frames the plant dropped;
7. every 1-, 2-, 3-bit flip of protected frames (all 16 counters) and 10^5 random frames
   per protected id, against a receiver in steady state -> CRC passes, accepted frames.
"""

from __future__ import annotations

import argparse
import itertools
import random
import statistics
import sys
import time
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the rig: tests/integration

from afc_embedded.protocol.codec import PROTECTED_MESSAGES, FrameClass, WheelchairCodec
from afc_embedded.protocol.e2e import crc_ok
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from sim_plant.faults import FaultSpec, FaultType
from tests.integration.conftest import T_NS, Rig, encoder_silence_trial, lost_frames_trial


def silence(trials: int, rnd: random.Random) -> None:
    lat: list[float] = []
    bad = nonzero = 0
    for _ in range(trials):
        tr = encoder_silence_trial(rnd.uniform(0.2, 5.0), rnd.randrange(0, T_NS))
        lat.append(tr.latency_ns / 1e6)
        bad += tr.latency_ns > 4 * T_NS or not tr.moving_before
        nonzero += tr.nonzero_after
    q = statistics.quantiles(lat, n=20)
    print(f"[1] encoder silence, {trials} trials (random onset 0.2-5 s, plant phase 0-10 ms)")
    print(
        f"    first zero command after last good frame: min {min(lat):.2f} ms, median "
        f"{statistics.median(lat):.2f} ms, p95 {q[-1]:.2f} ms, max {max(lat):.2f} ms "
        f"(limit {4 * T_NS / 1e6:.0f} ms)"
    )
    print(f"    trials over the limit: {bad}; non-zero commands after the stop: {nonzero}")


def losses(trials: int, rnd: random.Random) -> None:
    print(f"[2] consecutive lost encoder frames, {trials} trials each")
    for n in (2, 3):
        res = [
            lost_frames_trial(n, rnd.uniform(0.3, 3.0), rnd.randrange(0, T_NS))
            for _ in range(trials)
        ]
        trips = sum(r.tripped for r in res)
        lost = sum(r.some_lost for r in res)
        print(
            f"    {n} lost: {trips}/{trials} tripped; OK_SOME_LOST frames {lost}; "
            f"WRONG_SEQUENCE {sum(r.wrong_sequence for r in res)}"
        )


def frame_loss(minutes: float) -> None:
    rig = Rig(
        faults=[FaultSpec(type=FaultType.FRAME_DROP, probability=0.01)], seed=42, record=False
    )
    names = ("WheelEncoders", "ImuYawRate")
    ids = {rig.controller.codec.frame_id(n): n for n in names}
    seen: dict[str, list[int]] = {n: [] for n in names}

    def tap(m: can.Message) -> None:
        name = ids.get(m.arbitration_id)
        if name is not None:
            seen[name].append(m.data[1] & 0x0F)

    rig.controller.frame_tap = tap
    end = round(minutes * 60e9)
    laps = false_stops = 0
    while rig.now_ns < end:
        rig.arm()
        rig.run_until(lambda: rig.state() is not NodeState.RUNNING, (end - rig.now_ns) / 1e9)
        lc = rig.controller.lifecycle
        if lc.state is NodeState.RUNNING:
            break
        if lc.reason is StopReason.TRAJECTORY_DONE:
            laps += 1
        else:
            false_stops += 1
            print(f"    false stop at {rig.now_ns / 1e9:.2f} s: {lc.reason.name}")
    print(
        f"[3] 1 % loss of every plant frame, {rig.now_ns / 60e9:.1f} simulated minutes, "
        f"{laps} circuits (re-armed after each): false stops {false_stops}"
    )
    c = rig.controller.codec.counters
    for n in names:
        dropped = rig.plant.counters.ticks - rig.plant_proxy.sent_of(n)
        s = seen[n]
        gaps = sum((b - a) % 16 - 1 for a, b in itertools.pairwise(s))
        print(
            f"    {n}: dropped by the plant {dropped}, lost per the receiver's counters "
            f"{gaps}, OK_SOME_LOST {c[(n, FrameClass.OK_SOME_LOST)]}, WRONG_SEQUENCE "
            f"{c[(n, FrameClass.WRONG_SEQUENCE)]}"
        )
    print(f"    plant frames dropped in total (all ids) {rig.plant.counters.frames_dropped}")
    rig.close()


def corruption(random_frames: int, rnd: random.Random) -> None:
    tx = WheelchairCodec.from_dbc()
    values: dict[str, dict[str, float | int]] = {
        "WheelEncoders": {"LeftCount": 123456, "RightCount": 654321},
        "ImuYawRate": {"YawRate": 0.25},
        "DriveCommand": {"RunRequest": 1, "StopRequest": 0, "TrajectorySelect": 1},
        "MotorCommand": {"Mode": 1, "LeftSetpoint": 3.5, "RightSetpoint": -2.25},
        "PlantStatus": {"DriverState": 0, "ActiveFaults": 0, "CommandErrors": 0},
    }
    flips = [c for n in (1, 2, 3) for c in itertools.combinations(range(64), n)]
    print("[7] corrupted payloads (receiver primed with counter-1, window 2)")
    for name, v in values.items():
        ids = tx._by_name[name].data_id_list
        assert ids is not None
        rx = WheelchairCodec.from_dbc()
        passed = {1: 0, 2: 0, 3: 0}
        accepted = data_only = 0
        for counter in range(16):
            prime = tx.encode(name, v, counter=(counter - 1) % 16)
            good = bytes(tx.encode(name, v, counter=counter).data)
            for bits in flips:
                d = bytearray(good)
                for b in bits:
                    d[b // 8] ^= 1 << (b % 8)
                if not crc_ok(d, ids):
                    continue
                passed[len(bits)] += 1
                data_only += not any(8 <= b < 12 for b in bits)
                rx.reset_receivers([name])
                rx.decode(prime)
                r = rx.decode(
                    can.Message(arbitration_id=prime.arbitration_id, is_extended_id=False, data=d)
                )
                accepted += r.accepted
        print(
            f"    {name}: {16 * len(flips)} flipped frames; CRC passed "
            f"1-bit {passed[1]}, 2-bit {passed[2]}, 3-bit {passed[3]} ({data_only} without a "
            f"flipped counter bit); accepted {accepted}"
        )
    for name in sorted(PROTECTED_MESSAGES):
        rx = WheelchairCodec.from_dbc()
        fid = rx.frame_id(name)
        accepted = 0
        for i in range(random_frames):
            # Steady state: a genuine frame every time, then one random frame.
            if name in values:
                rx.decode(tx.encode(name, values[name], counter=i % 16))
            acc = rx.decode(
                can.Message(arbitration_id=fid, is_extended_id=False, data=rnd.randbytes(8))
            ).accepted
            accepted += acc
            if acc:
                rx.reset_receivers([name])
        print(
            f"    {name}: {random_frames} random frames, accepted {accepted} "
            f"({accepted / random_frames:.2e} per frame)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few trials: a smoke run")
    ap.add_argument("--seed", type=int, default=2024)
    a = ap.parse_args()
    rnd = random.Random(a.seed)
    t0 = time.perf_counter()
    silence(20 if a.quick else 200, rnd)
    losses(10 if a.quick else 100, rnd)
    frame_loss(1.0 if a.quick else 10.0)
    corruption(2000 if a.quick else 100_000, rnd)
    print(f"(wall {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
