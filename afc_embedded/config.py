"""Controller configuration: frozen dataclasses, loaded from TOML with strict validation.

Every safety parameter is explicit: a bad value is an error naming the file, the section and
the field, never a silent default.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from afc_embedded.control.registry import CONTROLLERS, SECTIONS, build_law
from afc_embedded.drives.config import DriveConfig, drive_from_table
from afc_embedded.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["CONTROLLERS", "ControllerConfig", "load_config"]


@dataclass(frozen=True, slots=True)
class GeometryConfig:
    """What the controller believes about the chair (nominal; the real chair may differ)."""

    wheel_radius_m: float = 0.30
    half_track_m: float = 0.30
    encoder_counts_per_rev: int = 32768


@dataclass(frozen=True, slots=True)
class RateConfig:
    control_period_s: float = 0.010
    outer_period_s: float = 0.050


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    encoder_timeout_s: float = 0.030
    gyro_timeout_s: float = 0.030
    drive_timeout_s: float = 0.100
    max_wheel_speed_radps: float = 8.0
    safe_stop_decel_mps2: float = 1.0
    # Consecutive control-tick overruns tolerated before a safe stop.
    overrun_budget: int = 3
    # Seconds to hold the end pose after the trajectory ends before disarming.
    end_hold_s: float = 2.0
    # E2E Profile 2 MaxDeltaCounter: a counter jump up to this many is OK-SOME-LOST (the
    # frames between were lost), a larger one is WRONG-SEQUENCE (rejected, counted).
    e2e_max_delta_counter: int = 2
    # Largest wheel-speed target the controller ever commands (tracking and stop ramp).
    max_wheel_target_radps: float = 2.5
    # The body speed commanded in tracking never exceeds the route's planned top speed by
    # more than this share (room for the law's tracking corrections: at most 2.4 % in the
    # built-in scenarios). Joining the path from away from it is therefore no faster.
    plan_speed_margin: float = 0.05
    # Stop ramp time bound: v0 / safe_stop_decel_mps2 + this margin, then BRAKE regardless.
    stop_ramp_margin_s: float = 0.3
    # Re-arming away from the start: the reference clock's rate ramps 0 -> 1 so that the
    # reference accelerates at most this much (the planner's comfort limit a_w).
    resume_accel_mps2: float = 0.2
    # Encoder plausibility (docs/safety.md, "Sensor plausibility"): see
    # afc_embedded/runtime/plausibility.py for what each threshold bounds.
    max_wheel_accel_radps2: float = 60.0
    yaw_rate_tolerance_radps: float = 0.25
    yaw_rate_persist_s: float = 0.10
    effort_volts: float = 12.0
    stall_speed_radps: float = 0.2
    effort_persist_s: float = 0.20
    effort_speed_radps: float = 0.5  # velocity drives: a large wheel-speed target (rad/s)


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    controller: str = "antifragile"
    trajectory: str = "artemic"
    trajectory_scale: float = 1.0
    waypoints_file: str | None = None
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    rates: RateConfig = field(default_factory=RateConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    # Overrides of the law's parameter dataclasses, by field name; validated on build.
    antifragile: Mapping[str, float] = field(default_factory=dict)
    inner_pid: Mapping[str, float] = field(default_factory=dict)
    # The other laws' sections ([robust], [adaptive], [resilient], [pid], [limits], ...:
    # control/registry.py SECTIONS), by section name.
    law_params: Mapping[str, Mapping[str, object]] = field(default_factory=dict)
    # How the motor drives are reached (afc_embedded/drives): this project's DBC by default.
    drive: DriveConfig = field(default_factory=DriveConfig)
    # Feed the diagnosis bank's radii and track into odometry and eq. 18, and blend the
    # gyro into the heading (docs/diagnosis.md). [diagnosis]: overrides of the bank's params.
    fault_compensation: bool = True
    diagnosis: Mapping[str, float] = field(default_factory=dict)

    def validate(self, where: str = "config") -> ControllerConfig:
        if self.controller not in CONTROLLERS:
            raise ConfigError(
                f"{where}: controller: unknown {self.controller!r}; expected one of "
                f"{', '.join(CONTROLLERS)}"
            )
        _positive(where, "trajectory_scale", self.trajectory_scale, hi=100.0)
        g, r, s = self.geometry, self.rates, self.safety
        _positive(where, "geometry.wheel_radius_m", g.wheel_radius_m, hi=2.0)
        _positive(where, "geometry.half_track_m", g.half_track_m, hi=2.0)
        if not isinstance(g.encoder_counts_per_rev, int) or g.encoder_counts_per_rev <= 0:
            raise ConfigError(
                f"{where}: geometry.encoder_counts_per_rev: expected an integer > 0, "
                f"got {g.encoder_counts_per_rev!r}"
            )
        _positive(where, "rates.control_period_s", r.control_period_s, lo=1e-4, hi=0.1)
        _positive(where, "rates.outer_period_s", r.outer_period_s, lo=1e-4, hi=1.0)
        ratio = r.outer_period_s / r.control_period_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ConfigError(
                f"{where}: rates.outer_period_s: expected a whole multiple of "
                f"rates.control_period_s ({r.control_period_s}), got {r.outer_period_s}"
            )
        # Timeouts: at least two periods (else one late frame trips), at most 0.5 s
        # (drives' command watchdogs: typically 100-500 ms; a huge timeout is no watchdog at all).
        for name in ("encoder_timeout_s", "gyro_timeout_s", "drive_timeout_s"):
            _positive(where, f"safety.{name}", getattr(s, name), lo=2 * r.control_period_s, hi=0.5)
        _positive(where, "safety.max_wheel_speed_radps", s.max_wheel_speed_radps, hi=100.0)
        _positive(where, "safety.safe_stop_decel_mps2", s.safe_stop_decel_mps2, hi=10.0)
        _positive(where, "safety.end_hold_s", s.end_hold_s, lo=0.0, hi=60.0)
        _positive(where, "safety.max_wheel_target_radps", s.max_wheel_target_radps, hi=100.0)
        m = s.plan_speed_margin  # 0 allowed: the command capped at the plan itself
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not 0.0 <= m <= 1.0:
            raise ConfigError(
                f"{where}: safety.plan_speed_margin: expected a number from 0 to 1, got {m!r}"
            )
        _positive(where, "safety.stop_ramp_margin_s", s.stop_ramp_margin_s, hi=5.0)
        _positive(where, "safety.resume_accel_mps2", s.resume_accel_mps2, hi=5.0)
        _positive(where, "safety.max_wheel_accel_radps2", s.max_wheel_accel_radps2, hi=1e4)
        _positive(where, "safety.yaw_rate_tolerance_radps", s.yaw_rate_tolerance_radps, hi=10.0)
        _positive(where, "safety.yaw_rate_persist_s", s.yaw_rate_persist_s, hi=0.5)
        _positive(where, "safety.effort_volts", s.effort_volts, hi=24.0)
        _positive(where, "safety.stall_speed_radps", s.stall_speed_radps, hi=10.0)
        _positive(where, "safety.effort_persist_s", s.effort_persist_s, hi=0.5)
        _positive(where, "safety.effort_speed_radps", s.effort_speed_radps, hi=10.0)
        if not isinstance(s.e2e_max_delta_counter, int) or not 1 <= s.e2e_max_delta_counter <= 14:
            raise ConfigError(
                f"{where}: safety.e2e_max_delta_counter: expected an integer in 1..14, "
                f"got {s.e2e_max_delta_counter!r}"
            )
        if not isinstance(s.overrun_budget, int) or not 1 <= s.overrun_budget <= 100:
            raise ConfigError(
                f"{where}: safety.overrun_budget: expected an integer in 1..100, "
                f"got {s.overrun_budget!r}"
            )
        unknown = sorted(set(self.law_params) - set(SECTIONS))
        if unknown:
            raise ConfigError(
                f"{where}: unknown section(s) {', '.join(unknown)}; expected {', '.join(SECTIONS)}"
            )
        tables = {
            "antifragile": self.antifragile,
            "inner_pid": self.inner_pid,
            "diagnosis": self.diagnosis,
            **self.law_params,
        }
        for section, table in tables.items():
            for k, v in table.items():
                if not isinstance(v, (int, float, bool)) or not math.isfinite(float(v)):
                    raise ConfigError(
                        f"{where}: {section}.{k}: expected a finite number, got {v!r}"
                    )
        self.drive.validate(where)
        # Every law's own parameter checks (unknown keys, signs) run now, before any bus
        # opens: all of them, since a live switch may select any.
        for name in CONTROLLERS:
            try:
                build_law(self, name)
            except ConfigError as e:
                raise ConfigError(f"{where}: {e}") from None
        if not isinstance(self.fault_compensation, bool):
            raise ConfigError(
                f"{where}: fault_compensation: expected true or false, "
                f"got {self.fault_compensation!r}"
            )
        from afc_embedded.runtime.diagnosis_task import bank_params

        try:
            bank_params(self)
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None
        return self


def _positive(where: str, name: str, v: object, lo: float = 0.0, hi: float = math.inf) -> None:
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or not (lo < float(v) <= hi if lo == 0.0 else lo <= float(v) <= hi):  # type: ignore[arg-type]
        bound = f"> {lo}" if lo == 0.0 else f">= {lo}"
        raise ConfigError(
            f"{where}: {name}: expected a finite number {bound} and <= {hi}, got {v!r}"
        )


def _section(where: str, cls: type[Any], data: object, name: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: [{name}]: expected a table, got {type(data).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(
            f"{where}: [{name}]: unknown key(s) {', '.join(unknown)}; expected {', '.join(known)}"
        )
    return replace(cls(), **data)


def load_config(path: str | Path, base: ControllerConfig | None = None) -> ControllerConfig:
    """Load a TOML configuration on top of ``base`` (defaults if None) and validate it."""
    p = Path(path)
    where = str(p)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{where}: no such configuration file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{where}: cannot read: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{where}: not valid TOML: {e}") from None
    cfg = base or ControllerConfig()
    top: dict[str, Any] = {}
    law_params: dict[str, dict[str, Any]] = dict(cfg.law_params)  # type: ignore[arg-type]
    for key, value in raw.items():
        if key == "geometry":
            top[key] = _section(where, GeometryConfig, value, key)
        elif key == "rates":
            top[key] = _section(where, RateConfig, value, key)
        elif key == "safety":
            top[key] = _section(where, SafetyConfig, value, key)
        elif key == "drive":
            top[key] = drive_from_table(where, value)
        elif key in ("antifragile", "inner_pid", "diagnosis"):
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: [{key}]: expected a table")
            top[key] = dict(value)
        elif key in SECTIONS:
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: [{key}]: expected a table")
            law_params[key] = dict(value)
        elif key in (
            "controller",
            "trajectory",
            "trajectory_scale",
            "waypoints_file",
            "fault_compensation",
        ):
            top[key] = value
        else:
            raise ConfigError(
                f"{where}: unknown key {key!r}; expected controller, trajectory, "
                "trajectory_scale, waypoints_file, fault_compensation, [geometry], [rates], "
                "[safety], [diagnosis], " + ", ".join(f"[{name}]" for name in (*SECTIONS, "drive"))
            )
    if law_params:
        top["law_params"] = law_params
    try:
        out = replace(cfg, **top)
    except TypeError as e:  # pragma: no cover - guarded by the key checks above
        raise ConfigError(f"{where}: {e}") from None
    return out.validate(where)
