"""The fault hypotheses of the diagnosis bank and their DBC codes (``FaultDiagnosis``)."""

from __future__ import annotations

from enum import Enum


class Hypothesis(str, Enum):
    """What the bank can name. The value is the report's label (``afc-demo --json``)."""

    NOMINAL = "nominal"
    FLAT_LEFT = "flat-left"
    FLAT_RIGHT = "flat-right"
    BUMP_LEFT = "bump-left"
    BUMP_RIGHT = "bump-right"
    # Encoders and gyro disagree beyond any hypothesis (a lying sensor): no tyre verdict.
    UNAVAILABLE = "unavailable"

    @property
    def dbc_label(self) -> str:
        """The ``FaultDiagnosis.Hypothesis`` value label in the DBC."""
        return self.name

    @property
    def is_tyre_fault(self) -> bool:
        return self in TYRE_FAULTS


TYRE_FAULTS = frozenset(
    {Hypothesis.FLAT_LEFT, Hypothesis.FLAT_RIGHT, Hypothesis.BUMP_LEFT, Hypothesis.BUMP_RIGHT}
)

# The filters of the bank, in order (UNAVAILABLE is a verdict, not a filter).
FILTERED: tuple[Hypothesis, ...] = (
    Hypothesis.NOMINAL,
    Hypothesis.FLAT_LEFT,
    Hypothesis.FLAT_RIGHT,
    Hypothesis.BUMP_LEFT,
    Hypothesis.BUMP_RIGHT,
)
