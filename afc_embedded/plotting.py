"""PNG plots of a run: the path (reference vs ground truth) and the tracking errors."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: CI and servers have no display
import matplotlib.pyplot as plt


def plot_run(
    path: str | Path,
    t_s: Sequence[float],
    ref: Sequence[tuple[float, float, float]],
    truth: Sequence[tuple[float, float, float]],
    errors: Sequence[tuple[float, float, float]],
    title: str,
    summary: str = "",
) -> Path:
    out = Path(path)
    fig = plt.figure(figsize=(12, 6.5), constrained_layout=True)
    gs = fig.add_gridspec(3, 2, width_ratios=(1.25, 1))
    ax = fig.add_subplot(gs[:, 0])
    ax.plot([p[0] for p in ref], [p[1] for p in ref], "k--", lw=1.2, label="reference")
    ax.plot(
        [p[0] for p in truth], [p[1] for p in truth], "C3", lw=1.4, label="chair (ground truth)"
    )
    if truth:
        ax.plot(truth[0][0], truth[0][1], "go", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title, fontsize=10)
    labels = (
        ("x_e [m]", "longitudinal error"),
        ("y_e [m]", "lateral error"),
        ("phi_e [rad]", "heading error"),
    )
    for i, (unit, name) in enumerate(labels):
        a = fig.add_subplot(gs[i, 1])
        a.plot(t_s, [e[i] for e in errors], "C0", lw=1.0)
        a.axhline(0.0, color="k", lw=0.5)
        a.set_ylabel(unit)
        a.set_title(name, fontsize=9)
        a.grid(True, alpha=0.3)
        if i == 2:
            a.set_xlabel("reference time [s]")
    if summary:
        fig.text(0.01, 0.005, summary, fontsize=8, family="monospace")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
