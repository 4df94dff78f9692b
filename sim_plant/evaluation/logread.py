"""A recorded run read back from its CAN log and the DBC alone (no in-memory state).

Any log ``can.LogReader`` reads (``.blf``, ``.asc``, ...) works: one recorded by
``afc-eval`` (the whole virtual bus, stamped with simulated time), or by
``afc-controller --log`` on a real ``vcan0`` or chair (wall-clock stamps, and no
``SimTruth``: then the controller's own view is all there is). Frames are decoded with
cantools from the DBC; a frame the DBC does not know, or cannot decode, is counted and
skipped.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import can
import cantools
import numpy as np
import numpy.typing as npt
from cantools.database.can import Database

from afc_embedded.control.kinematics import tracking_errors
from afc_embedded.control.types import Pose
from afc_embedded.protocol.codec import default_dbc_location
from afc_embedded.runtime.scorer import TrackingLog
from sim_plant.evaluation.runs import sidecar_path
from sim_plant.recording import LOG_SUFFIXES

__all__ = ["RecordedRun", "find_log", "read_run"]

Array = npt.NDArray[np.float64]
ENCODER_WRAP = 1 << 24  # WheelEncoders counts are 24-bit and wrap


@dataclass
class RecordedRun:
    log: Path
    sidecar: dict[str, Any] | None
    # frames[message name] = (stamps, list of decoded signal dicts); TrackingState is split
    # into its multiplexed pages "TrackingState.POSE" and "TrackingState.ERRORS".
    frames: dict[str, tuple[list[float], list[dict[str, float]]]] = field(default_factory=dict)
    truth_log: TrackingLog = field(default_factory=TrackingLog)
    truth_t_s: list[float] = field(default_factory=list)
    unknown_frames: int = 0
    undecodable_frames: int = 0
    total_frames: int = 0
    choices: dict[tuple[str, str], dict[int, str]] = field(default_factory=dict)

    @property
    def has_truth(self) -> bool:
        return "SimTruth" in self.frames

    def t0(self) -> float:
        stamps = [ts[0] for ts, _ in self.frames.values() if ts]
        return min(stamps) if stamps else 0.0

    def series(self, message: str, signal: str) -> tuple[Array, Array]:
        """(time since the log's first frame, values) of one signal; empty if absent."""
        ts, rows = self.frames.get(message, ([], []))
        t0 = self.t0()
        pts = [(t - t0, r[signal]) for t, r in zip(ts, rows, strict=True) if signal in r]
        if not pts:
            return np.zeros(0), np.zeros(0)
        a = np.asarray(pts, dtype=float)
        return a[:, 0], a[:, 1]

    def geometry(self) -> tuple[float, float, int]:
        """(wheel radius, half track, counts per rev): the controller's nominal belief, from
        the sidecar's configuration, else the configuration's defaults."""
        from afc_embedded.config import GeometryConfig

        g = GeometryConfig()
        cfg = (self.sidecar or {}).get("config", {}).get("geometry", {})
        return (
            float(cfg.get("wheel_radius_m", g.wheel_radius_m)),
            float(cfg.get("half_track_m", g.half_track_m)),
            int(cfg.get("encoder_counts_per_rev", g.encoder_counts_per_rev)),
        )

    def truth_rmse(self) -> dict[str, float]:
        return self.truth_log.rmse()


def find_log(run: str | Path) -> Path:
    """The log file of ``run``: a log path, a sidecar ``.json``, or a path without suffix."""
    p = Path(run)
    if p.suffix.lower() == ".json" and p.is_file():
        try:
            name = json.loads(p.read_text())["log"]
        except (ValueError, KeyError, TypeError):
            raise ValueError(f"{p}: not an afc-eval run sidecar (no 'log' key)") from None
        return p.with_name(str(name))
    if p.suffix.lower() in LOG_SUFFIXES:
        if not p.is_file():
            raise ValueError(f"{p}: no such log file")
        return p
    for suffix in LOG_SUFFIXES:
        cand = p.with_name(p.name + suffix)
        if cand.is_file():
            return cand
    raise ValueError(f"{p}: no CAN log found (expected a file ending in {', '.join(LOG_SUFFIXES)})")


def read_run(run: str | Path, dbc: str | Path | None = None) -> RecordedRun:
    """Decode a whole log. The truth errors pair each ReferenceState with the newest
    SimTruth before it, as the TESTER-side scorer does on the live bus."""
    log = find_log(run)
    side = sidecar_path(log)
    sidecar = json.loads(side.read_text()) if side.is_file() else None
    db = cast(Database, cantools.database.load_file(str(dbc or default_dbc_location())))
    by_id = {m.frame_id: m for m in db.messages}
    out = RecordedRun(log, sidecar)
    for m in db.messages:
        for s in m.signals:
            if s.choices:
                out.choices[(m.name, s.name)] = {int(k): str(v) for k, v in s.choices.items()}
    truth: Pose | None = None
    with can.LogReader(str(log)) as reader:
        for msg in reader:
            out.total_frames += 1
            if msg.is_error_frame or msg.is_remote_frame:
                continue
            spec = None if msg.is_extended_id else by_id.get(msg.arbitration_id)
            if spec is None:
                out.unknown_frames += 1
                continue
            try:
                raw = cast(dict[str, Any], spec.decode(bytes(msg.data), decode_choices=False))
            except Exception:
                out.undecodable_frames += 1
                continue
            sig = {k: float(v) for k, v in raw.items()}
            name = spec.name
            if name == "TrackingState":
                name = (
                    "TrackingState.ERRORS"
                    if int(sig.get("Page", 0)) == 1
                    else ("TrackingState.POSE")
                )
            ts, rows = out.frames.setdefault(name, ([], []))
            ts.append(float(msg.timestamp))
            rows.append(sig)
            if name == "SimTruth":
                truth = Pose(sig["TruthX"], sig["TruthY"], sig["TruthHeading"])
            elif name == "ReferenceState" and truth is not None:
                ref = Pose(sig["RefX"], sig["RefY"], sig["RefHeading"])
                out.truth_log.t_s.append(sig["RefTime"])
                out.truth_t_s.append(float(msg.timestamp))
                out.truth_log.ref.append((ref.x_m, ref.y_m, ref.phi_rad))
                out.truth_log.truth.append((truth.x_m, truth.y_m, truth.phi_rad))
                out.truth_log.errors.append(tracking_errors(ref, truth))
    if out.total_frames == 0:
        raise ValueError(f"{log}: the log holds no frames")
    return out


def derivative(t: Array, x: Array, window_s: float = 0.1) -> Array:
    """Central difference over about ``window_s`` (quantised signals need a window)."""
    if len(t) < 3:
        return np.full(len(t), math.nan)
    dt = float(np.median(np.diff(t))) or 1e-3
    k = max(1, round(window_s / 2 / dt))
    d = np.full(len(t), math.nan)
    span = t[2 * k :] - t[: -2 * k]
    with np.errstate(divide="ignore", invalid="ignore"):
        d[k:-k] = (x[2 * k :] - x[: -2 * k]) / span
    return d


def unwrap_heading(phi: Array) -> Array:
    return np.unwrap(phi) if len(phi) else phi


def body_rates_from_poses(t: Array, x: Array, y: Array, phi: Array) -> tuple[Array, Array]:
    """(v, omega) of a pose stream: speed along the heading and the heading's rate."""
    vx, vy = derivative(t, x), derivative(t, y)
    v = vx * np.cos(phi) + vy * np.sin(phi)
    return v, derivative(t, unwrap_heading(phi))


def body_rates_from_encoders(run: RecordedRun) -> tuple[Array, Array, Array]:
    """(t, v, omega) from WheelEncoders with the nominal geometry (the controller's view)."""
    t, left = run.series("WheelEncoders", "LeftCount")
    _, right = run.series("WheelEncoders", "RightCount")
    if len(t) < 3:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    r, b, cpr = run.geometry()

    def unwrap(c: Array) -> Array:
        d = np.diff(c)
        d = (d + ENCODER_WRAP // 2) % ENCODER_WRAP - ENCODER_WRAP // 2
        return np.concatenate([[0.0], np.cumsum(d)]) * 2 * math.pi / cpr

    wl = derivative(t, unwrap(left), 0.05)
    wr = derivative(t, unwrap(right), 0.05)
    return t, r * (wl + wr) / 2, r * (wr - wl) / (2 * b)
