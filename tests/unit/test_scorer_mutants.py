"""The TESTER-side scorer's documented values, pinned for its mutation-test survivors.

The report's RMSE keys are ``rmse_x_e_m``, ``rmse_y_e_m``, ``rmse_phi_e_rad``,
``rmse_position_m`` and ``rmse_heading_rad`` (README, ``afc-demo --json``): the root mean
square over the run of each error, position = sqrt(x_e^2 + y_e^2 means), NaN with no sample.
Each ``ReferenceState`` is paired with the newest ``SimTruth``; a reference before any truth
is not scored; every paired sample is kept (time, reference, truth) for the report and the
plot. By default every frame is decoded (a TESTER's E2E counts cover the whole bus); a
rejected frame is skipped, not the end of the poll; each ``ControllerStatus`` is kept with
its time in seconds, its NodeState and its StopReason.
"""

from __future__ import annotations

import math
from typing import cast

import can
import pytest

from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.scorer import TrackingLog, TruthScorer

KEYS = {"rmse_x_e_m", "rmse_y_e_m", "rmse_phi_e_rad", "rmse_position_m", "rmse_heading_rad"}


class _Replay:
    def __init__(self, msgs: list[can.Message]) -> None:
        self._it = iter(msgs)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return next(self._it, None)


def _scorer(msgs: list[can.Message], codec: WheelchairCodec | None = None) -> TruthScorer:
    return TruthScorer(cast(can.BusABC, _Replay(msgs)), codec or WheelchairCodec.from_dbc())


def _truth(tx: WheelchairCodec, x: float, y: float, h: float) -> can.Message:
    return tx.encode("SimTruth", {"TruthX": x, "TruthY": y, "TruthHeading": h})


def _ref(tx: WheelchairCodec, t: float, x: float, y: float, h: float) -> can.Message:
    return tx.encode("ReferenceState", {"RefTime": t, "RefX": x, "RefY": y, "RefHeading": h})


def _status(tx: WheelchairCodec, state: int, reason: int) -> can.Message:
    return tx.encode(
        "ControllerStatus",
        {
            "NodeState": state,
            "StopReason": reason,
            "ActiveController": 0,
            "E2EErrors": 0,
            "LastCycleTime": 0.0,
            "LawFallbacks": 0,
            "Overruns": 0,
        },
    )


def test_rmse_has_the_documented_keys_and_is_nan_without_samples() -> None:
    r = TrackingLog().rmse()
    assert set(r) == KEYS
    assert all(math.isnan(v) for v in r.values())


def test_rmse_of_one_sample_is_its_error() -> None:
    r = TrackingLog(errors=[(0.3, -0.4, 0.1)]).rmse()
    assert set(r) == KEYS
    assert r["rmse_x_e_m"] == pytest.approx(0.3)
    assert r["rmse_y_e_m"] == pytest.approx(0.4)
    assert r["rmse_phi_e_rad"] == pytest.approx(0.1)
    assert r["rmse_position_m"] == pytest.approx(0.5)
    assert r["rmse_heading_rad"] == pytest.approx(0.1)


def test_rmse_is_the_root_mean_square_of_each_column() -> None:
    r = TrackingLog(errors=[(0.3, 0.0, 0.2), (0.1, 0.4, -0.4)]).rmse()
    assert set(r) == KEYS
    assert r["rmse_x_e_m"] == pytest.approx(math.sqrt((0.09 + 0.01) / 2))
    assert r["rmse_y_e_m"] == pytest.approx(math.sqrt((0.0 + 0.16) / 2))
    assert r["rmse_phi_e_rad"] == pytest.approx(math.sqrt((0.04 + 0.16) / 2))
    assert r["rmse_position_m"] == pytest.approx(math.sqrt((0.09 + 0.01 + 0.16) / 2))
    assert r["rmse_heading_rad"] == pytest.approx(math.sqrt((0.04 + 0.16) / 2))


def test_by_default_every_frame_is_decoded() -> None:
    tx = WheelchairCodec.from_dbc()
    codec = WheelchairCodec.from_dbc()
    msgs = [tx.encode("WheelEncoders", {"LeftCount": 1, "RightCount": 2}), _truth(tx, 0, 0, 0)]
    _scorer(msgs, codec).poll()
    assert "WheelEncoders" in {name for name, _ in codec.counters}


def test_a_reference_before_any_truth_is_not_scored() -> None:
    tx = WheelchairCodec.from_dbc()
    s = _scorer([_ref(tx, 0.0, 1.0, 1.0, 0.0), _truth(tx, 1.0, 1.0, 0.0), _ref(tx, 0.01, 1, 1, 0)])
    s.poll()
    assert len(s.log.errors) == 1
    assert s.log.t_s == [pytest.approx(0.01, abs=1e-3)]


def test_each_paired_sample_keeps_its_time_reference_and_truth() -> None:
    tx = WheelchairCodec.from_dbc()
    s = _scorer([_truth(tx, 1.0, 2.0, 0.1), _ref(tx, 0.25, 1.5, 2.5, 0.2)])
    s.poll()
    assert s.log.t_s == [pytest.approx(0.25, abs=1e-3)]
    assert s.log.ref == [pytest.approx((1.5, 2.5, 0.2), abs=1e-3)]
    assert s.log.truth == [pytest.approx((1.0, 2.0, 0.1), abs=1e-3)]


def test_a_rejected_frame_does_not_end_the_poll() -> None:
    tx = WheelchairCodec.from_dbc()
    bad = tx.encode("WheelEncoders", {"LeftCount": 1, "RightCount": 2})
    bad.data = bytearray(bad.data)
    bad.data[0] ^= 0xFF  # CRC broken: rejected
    s = _scorer([_truth(tx, 1.0, 2.0, 0.0), bad, _ref(tx, 0.0, 1.0, 2.0, 0.0), _status(tx, 2, 0)])
    s.poll(1_000_000_000)
    assert s.frames_received == 4
    assert len(s.log.errors) == 1
    assert len(s.controller_states) == 1


def test_each_controller_status_is_kept_with_its_time_in_seconds() -> None:
    tx = WheelchairCodec.from_dbc()
    s = _scorer([_status(tx, 2, 0), _status(tx, 3, 1)])  # RUNNING/NONE, SAFE_STOP/STOP_REQUEST
    s.poll(2_500_000_000)
    assert s.controller_states == [(2.5, 2, 0), (2.5, 3, 1)]
