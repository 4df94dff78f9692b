"""Which controllers this build has, and configurations built from TOML-style overrides.

Everything that depends on what the controller package offers goes through this module:
the list of laws (:func:`available_controllers`), and the checks of overrides (ablation
switches, fault compensation) against the configuration's own fields and validation. A law
or a switch this build lacks gives :class:`UnavailableError`, one line, before any run.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields, is_dataclass, replace
from typing import Any

from afc_embedded.config import ControllerConfig

__all__ = [
    "PAPER_CONTROLLERS",
    "UnavailableError",
    "apply_overrides",
    "available_controllers",
    "build_config",
    "check_controllers",
]

#: The paper's four controllers, in its Table 1 order.
PAPER_CONTROLLERS = ("robust", "adaptive", "resilient", "antifragile")

Overrides = Mapping[str, Any]


class UnavailableError(ValueError):
    """A controller, switch or option that this build of the controller package lacks."""


def available_controllers() -> tuple[str, ...]:
    """The control laws this build can run: the one place that asks the controller package."""
    from afc_embedded import config

    return tuple(config.CONTROLLERS)


def check_controllers(names: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """``names`` if every one is available, else :class:`UnavailableError` naming the first."""
    have = available_controllers()
    for n in names:
        if n not in have:
            raise UnavailableError(
                f"controller {n!r} is not available in this build (available: {', '.join(have)})"
            )
    return tuple(names)


def apply_overrides(
    cfg: ControllerConfig, overrides: Overrides, where: str = "override"
) -> ControllerConfig:
    """``cfg`` with TOML-style ``overrides`` applied, validated by the configuration itself.

    Top-level keys are ``ControllerConfig`` fields; a table (dict) merges into a section
    (``{"safety": {"end_hold_s": 1.0}}``, ``{"antifragile": {"k_x": 2.0}}``). A key the
    configuration does not have is :class:`UnavailableError`; a bad value is the
    configuration's own ``ConfigError``.
    """
    known = {f.name for f in fields(cfg)}
    changes: dict[str, Any] = {}
    for key, value in overrides.items():
        if key not in known:
            raise UnavailableError(
                f"{where}: {key!r} is not a configuration key in this build "
                f"(known: {', '.join(sorted(known))})"
            )
        current = getattr(cfg, key)
        if isinstance(value, Mapping) and is_dataclass(current) and not isinstance(current, type):
            sub = {f.name for f in fields(current)}
            unknown = sorted(set(value) - sub)
            if unknown:
                raise UnavailableError(
                    f"{where}: {key}.{unknown[0]} is not a configuration key in this build "
                    f"(known in [{key}]: {', '.join(sorted(sub))})"
                )
            changes[key] = replace(current, **value)
        elif isinstance(value, Mapping) and isinstance(current, Mapping):
            changes[key] = {**current, **value}
        else:
            changes[key] = value
    out = replace(cfg, **changes)
    return out.validate(where)


def build_config(
    controller: str,
    overrides: Overrides | None = None,
    base: ControllerConfig | None = None,
    where: str = "override",
) -> ControllerConfig:
    """The configuration of one run: ``base`` with ``controller`` selected and overrides on."""
    check_controllers([controller])
    # The paper's conditions unless an override says otherwise: no fault compensation (the
    # controller package turns it on by default; the paper's controllers have none).
    cfg = replace(base or ControllerConfig(fault_compensation=False), controller=controller)
    return apply_overrides(cfg, overrides or {}, where)
