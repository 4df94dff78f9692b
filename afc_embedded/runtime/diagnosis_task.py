"""The diagnosis bank as the controller node runs it: fed from the node's ports every control
tick, its verdict on the bus as ``FaultDiagnosis``, its geometry for fault compensation.

Kept out of ``controller_node.py`` so that the node has one call per concern: ``tick`` in
the control tick, ``signals`` in the FaultDiagnosis task, ``geometry`` and ``yaw_rate`` in the
compensation hook.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from afc_embedded.config import ControllerConfig
from afc_embedded.control.types import WheelGeometry
from afc_embedded.errors import ConfigError
from afc_embedded.estimation.compensation import (
    CompensationParams,
    CompensationState,
    update_compensation,
)
from afc_embedded.estimation.diagnosis import BankOutput, BankParams, DiagnosisBank
from afc_embedded.estimation.hypotheses import Hypothesis
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.ports import Port

__all__ = ["DiagnosisTask", "DiagnosisTrace", "bank_params"]

log = logging.getLogger("afc.diagnosis")


def bank_params(cfg: ControllerConfig) -> BankParams:
    """The bank's parameters: the chair's nominal geometry, then the [diagnosis] overrides."""
    g = cfg.geometry
    base = BankParams(
        wheel_radius_m=g.wheel_radius_m,
        half_track_m=g.half_track_m,
        counts_per_rev=g.encoder_counts_per_rev,
        control_period_s=cfg.rates.control_period_s,
        max_wheel_speed_radps=cfg.safety.max_wheel_speed_radps,
    )
    overrides: Mapping[str, Any] = getattr(cfg, "diagnosis", {}) or {}
    known = {f.name for f in fields(BankParams)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ConfigError(
            f"[diagnosis]: unknown key(s) {', '.join(unknown)}; expected {', '.join(sorted(known))}"
        )
    try:
        return replace(base, **dict(overrides))
    except (TypeError, ValueError) as e:
        raise ConfigError(f"[diagnosis]: {e}") from None


@dataclass
class DiagnosisTrace:
    """What the bank said over time (for the report and the plot); one entry per update."""

    t_s: list[float] = field(default_factory=list)
    probabilities: list[tuple[float, ...]] = field(default_factory=list)
    decisions: list[str] = field(default_factory=list)
    radii: list[tuple[float, float]] = field(default_factory=list)


class DiagnosisTask:
    def __init__(self, cfg: ControllerConfig, trace: bool = True) -> None:
        self.cfg = cfg
        self.params = bank_params(cfg)
        self.bank = DiagnosisBank(self.params)
        self.compensate = bool(getattr(cfg, "fault_compensation", False))
        self._cp = CompensationParams(cfg.geometry.wheel_radius_m, cfg.geometry.half_track_m)
        self._comp = CompensationState()
        self._dt = cfg.rates.control_period_s
        self._last_out: BankOutput | None = None
        self._codes: dict[str, int] | None = None
        self.failed = False
        self._anomaly = False
        self._t0_ns: int | None = None
        self.trace: DiagnosisTrace | None = DiagnosisTrace() if trace else None

    @property
    def output(self) -> BankOutput:
        return self.bank.output

    def tick(
        self,
        now_ns: int,
        encoders: Port,
        gyro: Port,
        enc_span_s: float | None = None,
        gyro_in_phase: bool = True,
    ) -> None:
        """Feed this tick's new samples (a port updated at ``now_ns``) to the bank.

        ``enc_span_s``: the seconds this tick's encoder samples span (None: one control
        period). ``gyro_in_phase``: the tick brought as many gyro frames as a control period
        holds. A port keeps only its newest value, so after a late tick (two periods of
        frames) the newest gyro is not the one that pairs with the counts: no gyro then.
        """
        if self._t0_ns is None:
            self._t0_ns = now_ns
        counts = None
        if encoders.rx_ns == now_ns and encoders.values:
            counts = (int(encoders.values["LeftCount"]), int(encoders.values["RightCount"]))
        rate = None
        if gyro.rx_ns == now_ns and gyro.values and gyro_in_phase:
            rate = float(gyro.values["YawRate"])
        if self.failed:
            return
        try:
            if self._anomaly:
                # The plausibility monitor rejected this tick's encoder sample: no row from it.
                self._anomaly = False
                out = self.bank.sensor_anomaly()
            else:
                out = self.bank.step(counts, rate, enc_span_s)
            self._comp = update_compensation(self._cp, self._comp, out, self._dt)
        except Exception:  # the bank must never take the chair down with it
            log.exception("diagnosis bank raised: diagnosis off, nominal geometry from now on")
            self.failed = True
            self.compensate = False
            return
        if self.trace is not None and out is not self._last_out:  # a new update
            self._last_out = out
            tr = self.trace
            tr.t_s.append((now_ns - self._t0_ns) / 1e9)
            tr.probabilities.append(out.probabilities)
            tr.decisions.append(out.hypothesis.value)
            tr.radii.append(self.radii())

    def sensor_anomaly(self) -> None:
        """Called by the node when its encoder plausibility monitor rejects a sample
        (``runtime/plausibility.py``): the next tick tells the bank, which then says
        UNAVAILABLE and learns nothing until the sensors agree again."""
        self._anomaly = True

    def radii(self) -> tuple[float, float]:
        """Estimated true radii (left, right), m: the bank's, on the learnt track scale."""
        o = self.bank.output
        return o.radius_left_m * self._comp.scale, o.radius_right_m * self._comp.scale

    def geometry(self) -> WheelGeometry | None:
        """The geometry for odometry and eq. 18: None (nominal) unless compensating."""
        return self._comp.geometry if self.compensate else None

    @property
    def gyro_weight(self) -> float:
        """Share of the gyro in the heading increment (compensation on; docs/diagnosis.md)."""
        return self.params.gyro_heading_weight if self.compensate else 0.0

    def yaw_rate(self, gyro: Port) -> float | None:
        """The bias-corrected gyro rate for the heading blend, None unless compensating."""
        if not self.compensate or not gyro.values:
            return None
        out = self.bank.output
        if out.hypothesis is Hypothesis.UNAVAILABLE or not out.settled:
            return None  # like the geometry: only once the bank has settled
        return float(gyro.values["YawRate"]) - self.bank.output.gyro_bias_radps

    def signals(self, codec: WheelchairCodec) -> dict[str, float | int]:
        """``FaultDiagnosis`` signal values; the hypothesis's code comes from the DBC."""
        if self._codes is None:
            self._codes = {v: k for k, v in codec.choices("FaultDiagnosis", "Hypothesis").items()}
        o = self.bank.output
        rl, rr = self.radii()
        label = Hypothesis.UNAVAILABLE.dbc_label if self.failed else o.hypothesis.dbc_label
        return {
            "Hypothesis": self._codes[label],
            "Probability": _unit(o.probability),
            "RadiusLeft": _radius(rl),
            "RadiusRight": _radius(rr),
        }


def _unit(x: float) -> float:
    return max(0.0, min(1.0, x)) if math.isfinite(x) else 0.0


def _radius(r: float) -> float:
    return max(0.0, min(0.65, r)) if math.isfinite(r) else 0.0
