"""Run the project's console scripts as a user would: separate processes, real argv."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

MODULES = {
    "afc-controller": "afc_embedded.cli.controller",
    "afc-sim-plant": "sim_plant.cli",
    "afc-supervisor": "afc_embedded.cli.supervisor",
    "afc-demo": "sim_plant.demo",
    "afc-eval": "sim_plant.evaluation.cli",
}


def script_argv(name: str) -> list[str]:
    """The installed console script next to this interpreter, else ``python -m module``."""
    candidate = Path(sys.executable).with_name(name)
    if candidate.exists():
        return [str(candidate)]
    found = shutil.which(name)
    if found:
        return [found]
    return [sys.executable, "-m", MODULES[name]]


def run_script(
    name: str, *args: str, timeout: float = 120.0, cwd: str | Path | None = None
) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env.setdefault("MPLBACKEND", "Agg")
    return subprocess.run(
        [*script_argv(name), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=env,
        stdin=subprocess.DEVNULL,
        check=False,
    )
