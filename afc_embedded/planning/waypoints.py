"""Waypoints: the value type, validation, the built-in circuits and file loading.

Pure apart from :func:`load_waypoints_file`, which reads one file and nothing else.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - the project depends on tomli for Python 3.10
    import tomli as tomllib

# Two consecutive waypoints closer than this are "the same point": the spline between
# them would have no chord to scale its shape parameters by.
DUPLICATE_TOLERANCE_M = 1e-6


@dataclass(frozen=True, slots=True)
class Waypoint:
    """A pose the path must pass through: position (m) and path heading (rad)."""

    x_m: float
    y_m: float
    theta_rad: float


class WaypointError(ValueError):
    """A waypoint list the planner cannot use (too few, not finite, duplicates)."""


class WaypointFileError(WaypointError):
    """A waypoint file that cannot be read; names the file, the line (if known) and why."""

    def __init__(self, path: str | Path, line: int | None, message: str) -> None:
        self.path = str(path)
        self.line = line
        self.reason = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


def validate_waypoints(points: Iterable[Waypoint]) -> tuple[Waypoint, ...]:
    """Check a waypoint list; raises :class:`WaypointError` saying which point is wrong."""
    pts = tuple(points)
    if len(pts) < 2:
        raise WaypointError(f"need at least 2 waypoints, got {len(pts)}")
    for i, p in enumerate(pts):
        if not all(math.isfinite(v) for v in (p.x_m, p.y_m, p.theta_rad)):
            raise WaypointError(f"waypoint {i} is not finite: {p}")
        if i > 0:
            q = pts[i - 1]
            if math.hypot(p.x_m - q.x_m, p.y_m - q.y_m) < DUPLICATE_TOLERANCE_M:
                raise WaypointError(
                    f"waypoints {i - 1} and {i} are the same point ({p.x_m}, {p.y_m}); "
                    "consecutive waypoints must differ in position"
                )
    return pts


def scaled(points: Sequence[Waypoint], scale: float) -> tuple[Waypoint, ...]:
    """Positions multiplied by ``scale`` (headings kept): a similar, larger or smaller path."""
    if not (math.isfinite(scale) and scale > 0.0):
        raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
    return tuple(Waypoint(p.x_m * scale, p.y_m * scale, p.theta_rad) for p in points)


# --- built-in circuits -------------------------------------------------------------------

_PI = math.pi

# ARTEMIC demo circuit (caxenie/artemic, robot_trajectory_generator/Velocity/start_01.m,
# "pentru demo"; paper-notes section 8). Closed in position; it ends facing west (pi)
# where it started facing east (0), as in the original.
_ARTEMIC_X = (0, 0.5, 1, 1.5, 2, 2.5, 3, 2.5, 2, 2.5, 3, 3.5, 4, 3.5, 1.5, 1, 0.5, 0)
_ARTEMIC_Y = (0, 0, 0.5, 1, 0.5, 0, 0.5, 1, 0.5, 0, 0, 0, 0.5, 1, 1, 1, 0.5, 0)
_ARTEMIC_T = (
    0, 0, _PI / 2, 0, -_PI / 2, 0, _PI / 2, _PI, -_PI / 2, 0, 0, 0, _PI / 2, _PI, _PI, _PI,
    -_PI / 2, _PI,
)  # fmt: skip
ARTEMIC_WAYPOINTS: tuple[Waypoint, ...] = tuple(
    Waypoint(float(x), float(y), float(t))
    for x, y, t in zip(_ARTEMIC_X, _ARTEMIC_Y, _ARTEMIC_T, strict=True)
)


def _figure_eight(a_m: float) -> tuple[Waypoint, ...]:
    """Lemniscate of Gerono x = a sin t, y = a sin t cos t, sampled every pi/4.

    Nine waypoints (the crossing point is visited three times: start, middle, end), the
    heading at each is the lemniscate's tangent. The right lobe is driven clockwise and the
    left one counter-clockwise, so the curvature changes sign at the crossing. Closed in
    position and heading.
    """
    pts = []
    for k in range(9):
        t = k * _PI / 4
        dx, dy = math.cos(t), math.cos(2 * t)
        pts.append(
            Waypoint(
                round(a_m * math.sin(t), 12),
                round(a_m * math.sin(t) * math.cos(t), 12),
                math.atan2(dy, dx),
            )
        )
    return tuple(pts)


# a = 4 m: an 8 m x 4 m figure eight of about 25 m lasting about 62 s with the default
# planner, close to the ARTEMIC circuit's duration.
FIGURE_EIGHT_WAYPOINTS: tuple[Waypoint, ...] = _figure_eight(4.0)

BUILTIN_WAYPOINTS: dict[str, tuple[Waypoint, ...]] = {
    "artemic": ARTEMIC_WAYPOINTS,
    "figure-eight": FIGURE_EIGHT_WAYPOINTS,
}
BUILTIN_NAMES: tuple[str, ...] = tuple(BUILTIN_WAYPOINTS)


def builtin_waypoints(name: str, scale: float = 1.0) -> tuple[Waypoint, ...]:
    """The waypoints of a built-in circuit, positions multiplied by ``scale``."""
    try:
        pts = BUILTIN_WAYPOINTS[name]
    except KeyError:
        raise ValueError(
            f"unknown built-in trajectory {name!r}; expected one of {', '.join(BUILTIN_NAMES)}"
        ) from None
    return scaled(pts, scale)


# --- files -------------------------------------------------------------------------------

_EXPECTED_ROW = "3 comma-separated numbers x_m, y_m, theta_rad"


def _parse_float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _parse_csv(path: Path, text: str) -> list[tuple[int, Waypoint]]:
    rows: list[tuple[int, Waypoint]] = []
    seen_content = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f.strip() for f in line.split(",")]
        values = [_parse_float(f) for f in fields]
        if not seen_content and all(v is None for v in values):
            # The first non-comment line may be a header (any names, none numeric).
            seen_content = True
            continue
        seen_content = True
        if len(fields) != 3:
            raise WaypointFileError(
                path, lineno, f"expected {_EXPECTED_ROW}, got {len(fields)} field(s): {line!r}"
            )
        nums: list[float] = []
        for name, field, value in zip(("x", "y", "theta"), fields, values, strict=True):
            if value is None:
                raise WaypointFileError(
                    path, lineno, f"{name} is not a number: {field!r} (expected {_EXPECTED_ROW})"
                )
            if not math.isfinite(value):
                raise WaypointFileError(path, lineno, f"{name} is not finite: {field!r}")
            nums.append(value)
        rows.append((lineno, Waypoint(nums[0], nums[1], nums[2])))
    return rows


_TOML_KEYS = {"name", "description", "waypoints"}


def _toml_number(path: Path, where: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise WaypointFileError(path, None, f"{where}: expected a number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise WaypointFileError(path, None, f"{where}: expected a finite number, got {value!r}")
    return out


def _parse_toml(path: Path, text: str) -> list[tuple[int | None, Waypoint]]:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message carries "(at line N, column M)".
        raise WaypointFileError(path, None, f"not valid TOML: {exc}") from None
    unknown = sorted(set(doc) - _TOML_KEYS)
    if unknown:
        raise WaypointFileError(
            path, None, f"unknown key(s) {unknown}; expected {sorted(_TOML_KEYS)}"
        )
    items = doc.get("waypoints")
    if not isinstance(items, list):
        raise WaypointFileError(
            path,
            None,
            "expected 'waypoints = [[x_m, y_m, theta_rad], ...]' "
            "or a list of {x = .., y = .., theta = ..} tables",
        )
    rows: list[tuple[int | None, Waypoint]] = []
    for i, item in enumerate(items):
        where = f"waypoints[{i}]"
        if isinstance(item, list):
            if len(item) != 3:
                raise WaypointFileError(
                    path, None, f"{where}: expected [x_m, y_m, theta_rad], got {item!r}"
                )
            vals = [_toml_number(path, where, v) for v in item]
        elif isinstance(item, dict):
            if set(item) != {"x", "y", "theta"}:
                raise WaypointFileError(
                    path, None, f"{where}: expected keys x, y, theta, got {sorted(item)}"
                )
            vals = [_toml_number(path, f"{where}.{k}", item[k]) for k in ("x", "y", "theta")]
        else:
            raise WaypointFileError(path, None, f"{where}: expected [x, y, theta], got {item!r}")
        rows.append((None, Waypoint(vals[0], vals[1], vals[2])))
    return rows


def load_waypoints_file(path: str | Path) -> tuple[Waypoint, ...]:
    """Read waypoints from a ``.csv`` or ``.toml`` file (by suffix; anything else is CSV).

    CSV: one ``x_m, y_m, theta_rad`` per line; ``#`` starts a comment; the first
    non-comment line may be a header. TOML: ``waypoints = [[x, y, theta], ...]`` or a list
    of ``{x = .., y = .., theta = ..}`` tables, optional ``name`` and ``description``.
    Raises :class:`WaypointFileError` naming the file, the line (CSV) or entry (TOML).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise WaypointFileError(p, None, f"cannot read: {exc}") from None
    rows: Sequence[tuple[int | None, Waypoint]]
    rows = _parse_toml(p, text) if p.suffix.lower() == ".toml" else _parse_csv(p, text)
    if len(rows) < 2:
        raise WaypointFileError(p, None, f"expected at least 2 waypoints, found {len(rows)}")
    for i in range(1, len(rows)):
        (_, a), (line, b) = rows[i - 1], rows[i]
        if math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) < DUPLICATE_TOLERANCE_M:
            where = f"waypoints[{i}]: " if line is None else ""
            raise WaypointFileError(
                p,
                line,
                f"{where}duplicate consecutive point ({b.x_m}, {b.y_m}): "
                "consecutive waypoints must differ in position",
            )
    return validate_waypoints(w for _, w in rows)
