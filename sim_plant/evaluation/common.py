"""What the afc-eval subcommands share: argument types and options, output directories."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from afc_embedded.cli.common import positive_float

__all__ = ["add_pool_options", "fmt", "out_dir", "positive_float", "positive_int", "write_json"]


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return v


def add_pool_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "-j",
        "--jobs",
        type=positive_int,
        help="worker processes of the local pool (default: all cores)",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help="simulated seconds per run (default: until the trajectory is done); "
        "short runs are for smoke tests, not for figures",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def out_dir(path: str) -> Path:
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"--out {p}: exists and is not a directory")
    p.mkdir(parents=True, exist_ok=True)
    return p


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=2, sort_keys=True, allow_nan=True) + "\n")


def fmt(v: float | None, digits: int = 4) -> str:
    if v is None:
        return "-"
    if not math.isfinite(v):
        return "nan"
    return f"{v:.{digits}f}"
