"""The one registry of control laws.

Adding a controller touches its module and one ``_register(...)`` call below. Everything
else follows from ``LAWS``: the configuration's accepted names and sections
(``config.py``), the ``--controller`` choices of the command-line tools, the
``ActiveController`` / ``ControllerSelect`` values on the bus (a test checks the DBC's value
tables against this registry) and the list in ``docs/controllers/README.md``.

Each law is built as a ``TrackingCascade``: its outer law, the shared limits layer and the
inner loop it calls for. Configuration sections (TOML tables) of a law are plain field
overrides of its frozen parameter dataclasses; unknown keys are errors naming the section.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from afc_embedded.control.adaptive import AdaptiveMpc, AdaptiveParams
from afc_embedded.control.antifragile import AntifragileOuterLoop, AntifragileParams
from afc_embedded.control.cascade import OuterLaw, TrackingCascade, override
from afc_embedded.control.conventional_pid import ConventionalPidParams, conventional_pid
from afc_embedded.control.inner_pid import SingularPerturbationPid, SingularPerturbationPidParams
from afc_embedded.control.limits import LimitsParams
from afc_embedded.control.resilient import ResilientFuzzy, ResilientParams
from afc_embedded.control.robust import RobustParams, RobustSlidingMode
from afc_embedded.control.tracking_law import KinematicTrackingLaw, KinematicTrackingParams
from afc_embedded.errors import ConfigError

if TYPE_CHECKING:
    from afc_embedded.config import ControllerConfig

__all__ = [
    "COMMON_SECTIONS",
    "CONTROLLERS",
    "LAWS",
    "SECTIONS",
    "LawSpec",
    "build_cascade",
    "build_law",
    "law_by_value",
    "section",
]

# Sections every law may read: the two inner loops and the shared limits.
COMMON_SECTIONS = ("inner_pid", "pid", "limits")

# ANTIFRAGILE ablation switches, keys of its [antifragile] section (booleans, default true).
ABLATIONS = ("variable_structure", "singular_perturbation_pid", "curvature_regime")


@dataclass(frozen=True)
class LawSpec:
    """One registered law: its name, its value on the bus, its sections and its builder."""

    name: str
    value: int  # ActiveController value; ControllerSelect uses value + 1 (0 = keep)
    label: str  # the DBC value-table label
    summary: str
    sections: tuple[str, ...]
    build: Callable[[ControllerConfig], tuple[OuterLaw, SingularPerturbationPid]]


LAWS: dict[str, LawSpec] = {}


def _register(spec: LawSpec) -> None:
    if spec.name in LAWS or any(s.value == spec.value for s in LAWS.values()):
        raise ValueError(f"law {spec.name!r} / value {spec.value} registered twice")
    LAWS[spec.name] = spec


def section(cfg: ControllerConfig, name: str) -> dict[str, Any]:
    """The TOML table ``[name]`` of the configuration (empty when absent)."""
    if name == "antifragile":
        return dict(cfg.antifragile)
    if name == "inner_pid":
        return dict(cfg.inner_pid)
    return dict(cfg.law_params.get(name, {}))


def _conventional(cfg: ControllerConfig) -> SingularPerturbationPid:
    return conventional_pid(override(ConventionalPidParams, section(cfg, "pid"), "pid"))


def _geometry(cfg: ControllerConfig, values: dict[str, Any]) -> dict[str, Any]:
    g = cfg.geometry
    values.setdefault("wheel_radius_m", g.wheel_radius_m)
    values.setdefault("half_track_m", g.half_track_m)
    return values


def _flag(values: dict[str, Any], key: str) -> bool:
    v = values.pop(key, True)
    if not isinstance(v, bool):
        raise ConfigError(f"[antifragile]: {key}: expected true or false, got {v!r}")
    return v


def _build_antifragile(cfg: ControllerConfig) -> tuple[OuterLaw, SingularPerturbationPid]:
    values = section(cfg, "antifragile")
    vs, sp, regime = (_flag(values, k) for k in ABLATIONS)
    params: AntifragileParams = override(AntifragileParams, values, "antifragile")
    if not regime:
        params = replace(params, regime=replace(params.regime, enabled=False))
    outer: OuterLaw
    if vs:
        outer = AntifragileOuterLoop(params)
    else:
        outer = KinematicTrackingLaw(
            override(KinematicTrackingParams, section(cfg, "kinematic"), "kinematic")
        )
    if sp:
        inner = SingularPerturbationPid(
            override(SingularPerturbationPidParams, section(cfg, "inner_pid"), "inner_pid")
        )
    else:
        inner = _conventional(cfg)
    return outer, inner


def _build_robust(cfg: ControllerConfig) -> tuple[OuterLaw, SingularPerturbationPid]:
    params = override(RobustParams, _geometry(cfg, section(cfg, "robust")), "robust")
    return RobustSlidingMode(params), _conventional(cfg)


def _build_adaptive(cfg: ControllerConfig) -> tuple[OuterLaw, SingularPerturbationPid]:
    params = override(AdaptiveParams, section(cfg, "adaptive"), "adaptive")
    return AdaptiveMpc(params, cfg.rates.outer_period_s), _conventional(cfg)


def _build_resilient(cfg: ControllerConfig) -> tuple[OuterLaw, SingularPerturbationPid]:
    values = section(cfg, "resilient")
    values.setdefault("half_track_m", cfg.geometry.half_track_m)
    return ResilientFuzzy(override(ResilientParams, values, "resilient")), _conventional(cfg)


_register(
    LawSpec(
        "antifragile",
        0,
        "ANTIFRAGILE",
        "variable-structure kinematic loop, singular-perturbation PID, curvature regimes",
        ("antifragile", "kinematic"),
        _build_antifragile,
    )
)
_register(
    LawSpec(
        "robust",
        1,
        "ROBUST",
        "sliding mode on the dynamic model with equivalent control (eq. 19)",
        ("robust",),
        _build_robust,
    )
)
_register(
    LawSpec(
        "adaptive",
        2,
        "ADAPTIVE",
        "LTV model-predictive control on the linearised error model, OSQP (eq. 20)",
        ("adaptive",),
        _build_adaptive,
    )
)
_register(
    LawSpec(
        "resilient",
        3,
        "RESILIENT",
        "4-rule Takagi-Sugeno-Kang fuzzy controller with feed-forward (eq. 21)",
        ("resilient",),
        _build_resilient,
    )
)

CONTROLLERS: tuple[str, ...] = tuple(LAWS)
SECTIONS: tuple[str, ...] = tuple(
    dict.fromkeys(s for spec in LAWS.values() for s in (*spec.sections, *COMMON_SECTIONS))
)


def law_by_value(value: int) -> LawSpec | None:
    for spec in LAWS.values():
        if spec.value == value:
            return spec
    return None


def build_law(cfg: ControllerConfig, name: str | None = None) -> TrackingCascade:
    """The cascade of law ``name`` (default: the configured one)."""
    name = name or cfg.controller
    spec = LAWS.get(name)
    if spec is None:
        raise ConfigError(f"controller: unknown {name!r}; expected one of {', '.join(LAWS)}")
    outer, inner = spec.build(cfg)
    limits = override(LimitsParams, section(cfg, "limits"), "limits")
    n_outer = round(cfg.rates.outer_period_s / cfg.rates.control_period_s)
    return TrackingCascade(
        outer,
        inner,
        cfg.geometry.wheel_radius_m,
        cfg.geometry.half_track_m,
        cfg.rates.control_period_s,
        n_outer,
        limits,
        cfg.safety.max_wheel_target_radps,
        cfg.safety.plan_speed_margin,
    )


build_cascade = build_law
