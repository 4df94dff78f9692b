"""Fault scenarios: TOML files listing faults, built in by name or read from a path.

Format (every key but ``type`` optional; unknown keys are errors, so typos do not pass)::

    description = "..."
    seed = 7                    # optional: seeds sensor noise and frame faults
    [[fault]]
    type = "flat"               # a FaultType value
    wheel = "left"              # left / right / both (physical and encoder faults)
    amplitude = 0.04            # meaning per type (docs/plant.md); default per type
    onset_s = 20.0
    duration_s = 0.0            # 0 = permanent
    probability = 1.0           # per reading / frame
    period_s = 0.5              # bump only: fixed time period instead of the motor shaft
    tau_s = 5.0                 # flat only: decay time constant
    message = "WheelEncoders"   # frame faults only: one message (default: all)
    bits = 1                    # frame_corrupt only: bits flipped per frame
    [chair]                     # optional: the real chair's geometry (default: nominal)
    radius_left_m = 0.297       # each wheel's true rolling radius before any fault
    radius_right_m = 0.3015
    half_track_m = 0.309        # half the distance between the wheels' contact points
    encoder_scale = 1.0         # true counts per turn / nominal counts per turn

Built-ins live in ``sim_plant/scenarios/`` inside the package and are read with
``importlib.resources``, so they are found after a non-editable install too.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from sim_plant.faults import (
    DEFAULT_AMPLITUDE,
    DEFAULT_PROBABILITY,
    FaultSet,
    FaultSpec,
    FaultType,
    Wheel,
)
from sim_plant.model import ChairParams

__all__ = ["DEFAULT_SCENARIO", "Scenario", "ScenarioError", "builtin_names", "load_scenario"]

DEFAULT_SCENARIO = "fault-free"

_TOP_KEYS = frozenset({"description", "seed", "fault", "chair"})
_CHAIR_KEYS = ("radius_left_m", "radius_right_m", "half_track_m", "encoder_scale")
_FLOAT_KEYS = ("amplitude", "onset_s", "duration_s", "probability", "period_s", "tau_s")
_FAULT_KEYS = frozenset({"type", "wheel", "message", "bits", *_FLOAT_KEYS})


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file, the fault and the field."""


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str
    faults: tuple[FaultSpec, ...] = ()
    seed: int = 0
    description: str = ""
    source: str = ""
    # The real chair's geometry ([chair] table): keys of _CHAIR_KEYS, absent = nominal.
    chair: Mapping[str, float] = field(default_factory=dict)

    def chair_params(self, params: ChairParams | None = None) -> ChairParams:
        """The chair the plant simulates: ``params`` with this scenario's track and encoder
        scale (the radii go into ``fault_set``)."""
        p = params if params is not None else ChairParams()
        changes: dict[str, Any] = {}
        if "half_track_m" in self.chair:
            changes["half_track_m"] = self.chair["half_track_m"]
        if "encoder_scale" in self.chair:
            changes["encoder_counts_per_rev"] = round(
                p.encoder_counts_per_rev * self.chair["encoder_scale"]
            )
        try:
            return replace(p, **changes) if changes else p
        except ValueError as exc:
            raise ScenarioError(f"{self.source or self.name}: [chair]: {exc}") from None

    def true_radii(self, params: ChairParams | None = None) -> tuple[float, float]:
        """Each wheel's rolling radius before any fault (the nominal one where not given)."""
        r0 = (params if params is not None else ChairParams()).wheel_radius_m
        return (self.chair.get("radius_left_m", r0), self.chair.get("radius_right_m", r0))

    def fault_set(self, params: ChairParams | None = None) -> FaultSet:
        """The faults bound to a chair (nominal chair by default)."""
        p = params if params is not None else ChairParams()
        radii = self.true_radii(p) if self.chair else None
        try:
            return FaultSet(p, self.faults, self.seed, radii)
        except ValueError as exc:
            raise ScenarioError(f"{self.source or self.name}: {exc}") from None


def builtin_names() -> list[str]:
    """Names of the scenarios shipped in the package, sorted."""
    root = resources.files("sim_plant") / "scenarios"
    return sorted(p.name[: -len(".toml")] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str | Path = DEFAULT_SCENARIO) -> Scenario:
    """A built-in scenario by name (``"cascade"``) or a TOML file by path.

    A string with a path separator or a ``.toml`` suffix, or a ``Path``, is a file; anything
    else is a built-in name. Raises ``ScenarioError`` with a one-line reason.
    """
    text: str
    if isinstance(name_or_path, Path) or "/" in name_or_path or name_or_path.endswith(".toml"):
        path = Path(name_or_path)
        source = str(path)
        name = path.stem
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ScenarioError(f"{source}: cannot read scenario file: {exc.strerror}") from None
    else:
        name = name_or_path
        names = builtin_names()
        if name not in names:
            raise ScenarioError(
                f"unknown scenario {name!r}: expected a built-in ({', '.join(names)}) "
                "or a path to a .toml file"
            )
        res = resources.files("sim_plant") / "scenarios" / f"{name}.toml"
        source = f"<built-in {name}>"
        text = res.read_text(encoding="utf-8")
    return parse_scenario(text, name=name, source=source)


def parse_scenario(text: str, *, name: str, source: str) -> Scenario:
    """Parse scenario TOML text; ``source`` names it in errors."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise ScenarioError(
            f"{source}: unknown top-level key(s) {unknown}: expected {sorted(_TOP_KEYS)}"
        )
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(f"{source}: description: expected a string")
    seed = doc.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{source}: seed: expected an integer >= 0, got {seed!r}")
    raw = doc.get("fault", [])
    if not isinstance(raw, list):
        raise ScenarioError(f"{source}: fault: expected an array of tables ([[fault]])")
    faults = tuple(_parse_fault(source, i, f) for i, f in enumerate(raw))
    chair = _parse_chair(source, doc.get("chair", {}))
    return Scenario(
        name=name, faults=faults, seed=seed, description=description, source=source, chair=chair
    )


def _parse_chair(source: str, raw: Any) -> dict[str, float]:
    where = f"{source}: [chair]"
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"{where}: expected a table")
    unknown = sorted(set(raw) - set(_CHAIR_KEYS))
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {unknown}: expected {list(_CHAIR_KEYS)}")
    out: dict[str, float] = {}
    for key, value in raw.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{where}.{key}: expected a number, got {value!r}")
        lo, hi = (0.5, 2.0) if key == "encoder_scale" else (0.01, 2.0)
        if not (math.isfinite(value) and lo <= value <= hi):
            raise ScenarioError(
                f"{where}.{key}: expected a finite number in [{lo}, {hi}], got {value!r}"
            )
        out[key] = float(value)
    return out


def _parse_fault(source: str, index: int, raw: Any) -> FaultSpec:
    where = f"{source}: fault[{index}]"
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"{where}: expected a table")
    unknown = sorted(set(raw) - _FAULT_KEYS)
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {unknown}: expected {sorted(_FAULT_KEYS)}")
    if "type" not in raw:
        raise ScenarioError(f"{where}.type: missing; expected one of {_type_names()}")
    try:
        ftype = FaultType(raw["type"])
    except ValueError:
        raise ScenarioError(
            f"{where}.type: unknown fault type {raw['type']!r}; expected one of {_type_names()}"
        ) from None
    kwargs: dict[str, Any] = {"type": ftype}
    if "wheel" in raw:
        try:
            kwargs["wheel"] = Wheel(raw["wheel"])
        except ValueError:
            raise ScenarioError(
                f"{where}.wheel: expected left, right or both, got {raw['wheel']!r}"
            ) from None
    for key in _FLOAT_KEYS:
        if key not in raw:
            continue
        value = raw[key]
        # TOML parses nan/inf as floats: reject them here with the field's name.
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{where}.{key}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ScenarioError(f"{where}.{key}: expected a finite number, got {value!r}")
        kwargs[key] = float(value)
    kwargs.setdefault("amplitude", DEFAULT_AMPLITUDE.get(ftype, 0.0))
    if ftype in DEFAULT_PROBABILITY:
        kwargs.setdefault("probability", DEFAULT_PROBABILITY[ftype])
    if "message" in raw:
        if not isinstance(raw["message"], str) or not raw["message"]:
            raise ScenarioError(f"{where}.message: expected a message name (a string)")
        kwargs["message"] = raw["message"]
    if "bits" in raw:
        kwargs["bits"] = raw["bits"]
    try:
        return FaultSpec(**kwargs)
    except ValueError as exc:
        raise ScenarioError(f"{where}.{exc}") from None


def _type_names() -> str:
    return ", ".join(t.value for t in FaultType)
