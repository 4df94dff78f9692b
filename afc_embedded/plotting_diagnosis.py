"""What the plot's diagnosis panel shows (no matplotlib here: ``afc-demo --help`` stays fast)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class DiagnosisPanel:
    """The bank's hypothesis probabilities over run time, its decisions, the faults' onsets.

    ``onsets`` pairs each fault's onset (s, same clock as ``t_s``) with its expected verdict.
    """

    t_s: Sequence[float]
    probabilities: Sequence[Sequence[float]]
    names: Sequence[str]
    decisions: Sequence[str]
    onsets: Sequence[tuple[float, str]]
