"""PNG plots of a run: the path (reference vs ground truth) and the tracking errors."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: CI and servers have no display
import matplotlib.pyplot as plt
from matplotlib.axes import Axes

from afc_embedded.plotting_diagnosis import DiagnosisPanel


def plot_run(
    path: str | Path,
    t_s: Sequence[float],
    ref: Sequence[tuple[float, float, float]],
    truth: Sequence[tuple[float, float, float]],
    errors: Sequence[tuple[float, float, float]],
    title: str,
    summary: str = "",
    diagnosis: DiagnosisPanel | None = None,
) -> Path:
    out = Path(path)
    rows = 3 if diagnosis is None else 4
    fig = plt.figure(figsize=(12, 6.5 if diagnosis is None else 8.5), constrained_layout=True)
    gs = fig.add_gridspec(rows, 2, width_ratios=(1.25, 1))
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
    if diagnosis is not None:
        _diagnosis_axes(fig.add_subplot(gs[3, 1]), diagnosis)
    if summary:
        fig.text(0.01, 0.005, summary, fontsize=8, family="monospace")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _diagnosis_axes(a: Axes, d: DiagnosisPanel) -> None:
    """The bank's probability per hypothesis over time; fault onsets as dashed lines."""
    for i, name in enumerate(d.names):
        a.plot(d.t_s, [p[i] for p in d.probabilities], lw=1.0, label=name)
    for t, label in d.onsets:
        a.axvline(t, color="k", ls="--", lw=0.8)
        a.text(t, 1.02, f" {label} onset", fontsize=7, va="bottom")
    changes = [
        (t, dec)
        for k, (t, dec) in enumerate(zip(d.t_s, d.decisions, strict=True))
        if k == 0 or dec != d.decisions[k - 1]
    ]
    for t, dec in changes[1:]:
        a.axvline(t, color="C7", lw=0.6)
        a.text(t, 0.5, f" {dec}", fontsize=7, rotation=90, color="C7", va="center")
    a.set_ylim(-0.02, 1.12)
    a.set_ylabel("probability")
    a.set_xlabel("run time [s] (grey: the bank's decisions)")
    a.set_title("fault diagnosis: hypothesis probabilities", fontsize=9)
    a.grid(True, alpha=0.3)
    a.legend(loc="center left", fontsize=6, ncol=2)
