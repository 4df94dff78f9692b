"""Value types shared by the pure control laws, the planner and the runtime.

SI units throughout: metres, radians, seconds. All types are immutable: a law takes
them in and hands new ones out, it never mutates its inputs. The ones built every control
tick (pose, reference sample, measurement, body command, wheel speeds, law status) are
named tuples, which build in a third of a frozen dataclass's time; the others are frozen
dataclasses.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

# Shared by every status built without values: typed read-only (a plain dict, so that a
# status pickles and deep-copies as before).
_NO_VALUES: Mapping[str, float] = {}


class Pose(NamedTuple):
    """Planar pose of the chair's axle centre in the world frame."""

    x_m: float
    y_m: float
    phi_rad: float


class ReferenceSample(NamedTuple):
    """The virtual (desired) robot at one instant: pose, velocities, their rates, curvature.

    ``dkappa_dt_1pms`` is the time derivative of curvature (1/(m s)); the ANTIFRAGILE law
    uses its sign to tell entering from leaving a bend (docs/controllers/antifragile.md, section 3).
    """

    t_s: float
    x_m: float
    y_m: float
    phi_rad: float
    v_mps: float
    omega_radps: float
    a_mps2: float = 0.0
    alpha_radps2: float = 0.0
    kappa_1pm: float = 0.0
    dkappa_dt_1pms: float = 0.0
    # The planned top speed |v| of the whole route this sample comes from (inf: none known).
    # The cascade caps the body speed it commands by it (docs/safety.md, section 3).
    v_plan_max_mps: float = math.inf

    @property
    def pose(self) -> Pose:
        return Pose(self.x_m, self.y_m, self.phi_rad)


class Measured(NamedTuple):
    """What the controller believes about the chair: odometry pose and body rates."""

    pose: Pose
    v_mps: float
    omega_radps: float


class BodyCommand(NamedTuple):
    """Outer-loop output: commanded linear and angular velocity of the chair body."""

    v_mps: float
    omega_radps: float


class WheelSpeeds(NamedTuple):
    """Wheel angular velocities (rad/s), left and right."""

    left_radps: float
    right_radps: float


class LawStatus(NamedTuple):
    """What a law reports alongside its command. The node, not the law, decides to stop.

    ``clamped`` counts guarded divisions / saturations hit in this step; ``finite`` is
    False if the law produced a non-finite intermediate (the command is then zeroed by the
    law itself and the node must stop the chair). A named tuple: three are built every
    control tick (a frozen dataclass of five fields took three times as long).
    """

    clamped: int = 0
    finite: bool = True
    regime: str = ""
    # The law's intermediate values, for logs and plots; read-only (the default is shared).
    values: Mapping[str, float] = _NO_VALUES
    # True when the law could not compute its own command this step and used its documented
    # fallback (the MPC's solver failed or ran past its budget); counted by the node.
    fallback: bool = False


def all_finite(*xs: float) -> bool:
    """True when every argument is a finite float (no NaN, no Inf)."""
    return all(math.isfinite(x) for x in xs)


@dataclass(frozen=True, slots=True)
class WheelGeometry:
    """The chair's geometry as a law uses it: each wheel's rolling radius and the half-track.

    Nominal by default; with fault compensation it comes from the diagnosis bank's estimates.
    """

    radius_left_m: float
    radius_right_m: float
    half_track_m: float
