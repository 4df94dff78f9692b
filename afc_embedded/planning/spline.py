"""Quintic G2 polynomial segments (eta^2-splines) between two waypoints.

Piazzi, Guarino Lo Bianco, Bertozzi, Fascioli, Broggi, "Quintic G2-splines for the
iterative steering of vision-based autonomous vehicles", IEEE T-ITS 3(1), 2002; the form
used by the ARTEMIC planner (caxenie/artemic, ``algoritm_feb_sep_01.m``). A segment
p(u), u in [0, 1], from A to B matches position, unit tangent (heading) and curvature at
both ends; the shape vector eta = (eta1, eta2, eta3, eta4) sets |p'(0)|, |p'(1)| and the
tangential parts of p''(0), p''(1). The curvature at every waypoint is zero, so the
curvature is continuous across joins. (The "eta^3" splines of Piazzi et al. 2007 are of
degree 7 and also set dkappa/ds at the ends; the quintic cannot, but its eta3/eta4 move
it, which is what the antifragile shape search below uses.)

Curvature is eq. (5) of the paper with the usual exponent:
kappa = (x'y'' - x''y') / (x'^2 + y'^2)^(3/2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from afc_embedded.planning.waypoints import Waypoint

FloatArray = npt.NDArray[np.float64]
Eta = tuple[float, float, float, float]

# u samples per segment for the arc-length table: trapezoid error on the length is
# ~1e-8 m for the circuits here, and the inverse s -> u is linear in between.
ARC_TABLE_POINTS = 2001
# Share of a segment's arc length at each end over which "end curvature variation" is taken.
END_ZONE_FRACTION = 0.1


def default_eta(a: Waypoint, b: Waypoint) -> Eta:
    """ARTEMIC's shape: eta1 = eta2 = chord length, eta3 = eta4 = 0."""
    chord = math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
    return (chord, chord, 0.0, 0.0)


def quintic_coefficients(
    a: Waypoint,
    b: Waypoint,
    eta: FloatArray | Eta,
    kappa_a: float = 0.0,
    kappa_b: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Coefficients (ascending powers of u) of x(u) and y(u).

    ``eta`` is a 4-vector or an (n, 4) batch; the result is (6,) or (n, 6) per axis.
    """
    e = np.asarray(eta, dtype=np.float64)
    e1, e2, e3, e4 = e[..., 0], e[..., 1], e[..., 2], e[..., 3]
    ca, sa = math.cos(a.theta_rad), math.sin(a.theta_rad)
    cb, sb = math.cos(b.theta_rad), math.sin(b.theta_rad)
    dx, dy = b.x_m - a.x_m, b.y_m - a.y_m
    ka = e1**2 * kappa_a
    kb = e2**2 * kappa_b
    one = np.ones_like(e1)
    x = [
        a.x_m * one,
        e1 * ca,
        0.5 * (e3 * ca - ka * sa),
        10 * dx
        - (6 * e1 + 1.5 * e3) * ca
        - (4 * e2 - 0.5 * e4) * cb
        + 1.5 * ka * sa
        - 0.5 * kb * sb,
        -15 * dx + (8 * e1 + 1.5 * e3) * ca + (7 * e2 - e4) * cb - 1.5 * ka * sa + kb * sb,
        6 * dx
        - (3 * e1 + 0.5 * e3) * ca
        - (3 * e2 - 0.5 * e4) * cb
        + 0.5 * ka * sa
        - 0.5 * kb * sb,
    ]
    y = [
        a.y_m * one,
        e1 * sa,
        0.5 * (e3 * sa + ka * ca),
        10 * dy
        - (6 * e1 + 1.5 * e3) * sa
        - (4 * e2 - 0.5 * e4) * sb
        - 1.5 * ka * ca
        + 0.5 * kb * cb,
        -15 * dy + (8 * e1 + 1.5 * e3) * sa + (7 * e2 - e4) * sb + 1.5 * ka * ca - kb * cb,
        6 * dy
        - (3 * e1 + 0.5 * e3) * sa
        - (3 * e2 - 0.5 * e4) * sb
        - 0.5 * ka * ca
        + 0.5 * kb * cb,
    ]
    return np.stack(x, axis=-1), np.stack(y, axis=-1)


def _horner(c: FloatArray, u: FloatArray) -> FloatArray:
    """Polynomial with ascending coefficients c ((m,) or (n, m)) at u; shape (..., len(u)).

    Element-wise on purpose: a BLAS matmul on these tiny batches is slower, and far slower
    when its threads compete with other processes.
    """
    out = np.broadcast_to(c[..., -1, None], (*c.shape[:-1], u.shape[0])).copy()
    for k in range(c.shape[-1] - 2, -1, -1):
        out *= u
        out += c[..., k, None]
    return out


def _derivative(c: FloatArray) -> FloatArray:
    d: FloatArray = c[..., 1:] * np.arange(1, c.shape[-1], dtype=np.float64)
    return d


@dataclass(frozen=True, slots=True)
class Geometry:
    """Position, heading, curvature and dkappa/ds at a set of parameter values."""

    x: FloatArray
    y: FloatArray
    heading: FloatArray
    speed_u: FloatArray  # |dp/du| (m per unit u)
    dspeed_du: FloatArray  # d|dp/du|/du
    kappa: FloatArray
    dkappa_ds: FloatArray


def _geometry(cx: FloatArray, cy: FloatArray, u: FloatArray) -> Geometry:
    """Evaluate coefficient rows cx, cy ((6,) or (n, 6)) at u; result arrays (..., len(u))."""
    cx1, cy1 = _derivative(cx), _derivative(cy)
    cx2, cy2 = _derivative(cx1), _derivative(cy1)
    cx3, cy3 = _derivative(cx2), _derivative(cy2)
    x, x1, x2, x3 = (_horner(c, u) for c in (cx, cx1, cx2, cx3))
    y, y1, y2, y3 = (_horner(c, u) for c in (cy, cy1, cy2, cy3))
    sp2 = x1 * x1 + y1 * y1
    sp = np.sqrt(sp2)
    cross = x1 * y2 - x2 * y1
    kappa = cross / (sp2 * sp)
    # d/du of eq. (5), then divide by ds/du = |p'|.
    dk_du = (x1 * y3 - x3 * y1) / (sp2 * sp) - 3.0 * cross * (x1 * x2 + y1 * y2) / (sp2 * sp2 * sp)
    dsp = (x1 * x2 + y1 * y2) / sp
    return Geometry(x, y, np.arctan2(y1, x1), sp, dsp, kappa, dk_du / sp)


def _cumulative_length(g: Geometry, u: FloatArray) -> FloatArray:
    """Arc length from u = 0 at each u: trapezoid with the Euler-Maclaurin end correction
    (uses the exact d|p'|/du), so the error is O(du^4) instead of O(du^2)."""
    h = np.diff(u)
    sp, dsp = g.speed_u, g.dspeed_du
    steps = 0.5 * h * (sp[..., 1:] + sp[..., :-1]) + h * h / 12.0 * (dsp[..., :-1] - dsp[..., 1:])
    zeros = np.zeros((*sp.shape[:-1], 1))
    out: FloatArray = np.concatenate([zeros, np.cumsum(steps, axis=-1)], axis=-1)
    return out


@dataclass(frozen=True, slots=True)
class ShapeMerit:
    """Curvature figures of merit of one segment shape."""

    length_m: float
    kappa_max_1pm: float
    dkappa_ds_max_1pm2: float  # max |dkappa/ds| over the segment
    end_dkappa_ds_max_1pm2: float  # max |dkappa/ds| in the first and last 10 % of arc length


def _merits(g: Geometry, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Length, max|kappa|, max|dkappa/ds|, end-zone max|dkappa/ds| (per batch row)."""
    length = s[..., -1]
    frac = s / length[..., None]
    zone = (frac <= END_ZONE_FRACTION) | (frac >= 1.0 - END_ZONE_FRACTION)
    adk = np.abs(g.dkappa_ds)
    return (
        length,
        np.abs(g.kappa).max(axis=-1),
        adk.max(axis=-1),
        np.where(zone, adk, 0.0).max(axis=-1),
    )


class QuinticSegment:
    """One eta^2 quintic from waypoint ``a`` to ``b``, tabulated against arc length."""

    __slots__ = (
        "_du_ds_tab",
        "_k_tab",
        "_s_tab",
        "_u_tab",
        "a",
        "b",
        "cx",
        "cy",
        "eta",
        "length_m",
        "merit",
    )

    def __init__(self, a: Waypoint, b: Waypoint, eta: Eta | None = None) -> None:
        self.a = a
        self.b = b
        self.eta: Eta = default_eta(a, b) if eta is None else eta
        self.cx, self.cy = quintic_coefficients(a, b, np.asarray(self.eta, dtype=np.float64))
        u = np.linspace(0.0, 1.0, ARC_TABLE_POINTS)
        g = _geometry(self.cx, self.cy, u)
        if float(g.speed_u.min()) <= 1e-9 * max(1.0, float(g.speed_u.max())):
            raise ValueError(f"segment {a} -> {b} has a cusp (|dp/du| = 0) with eta={eta}")
        s = _cumulative_length(g, u)
        self._u_tab = u
        self._s_tab = s
        self._k_tab = g.kappa
        self._du_ds_tab = 1.0 / g.speed_u
        self.length_m = float(s[-1])
        length, kmax, dkmax, endmax = _merits(g, s)
        self.merit = ShapeMerit(float(length), float(kmax), float(dkmax), float(endmax))

    def at_arclength(self, s_m: FloatArray) -> Geometry:
        """Geometry at arc lengths ``s_m`` (clipped to [0, length]) from the segment start."""
        # Cubic Hermite in s with the exact slopes du/ds = 1/|p'|: O(ds^4), where a linear
        # interpolation's slope error (~1e-4 relative) shows up in finite-difference speeds.
        st, ut, mt = self._s_tab, self._u_tab, self._du_ds_tab
        s = np.clip(s_m, 0.0, self.length_m)
        i = np.clip(np.searchsorted(st, s, side="right") - 1, 0, len(st) - 2)
        h = st[i + 1] - st[i]
        w = (s - st[i]) / h
        w2, w3 = w * w, w * w * w
        u = (
            (2 * w3 - 3 * w2 + 1) * ut[i]
            + (w3 - 2 * w2 + w) * h * mt[i]
            + (-2 * w3 + 3 * w2) * ut[i + 1]
            + (w3 - w2) * h * mt[i + 1]
        )
        return _geometry(self.cx, self.cy, u)

    def kappa_at_arclength(self, s_m: FloatArray) -> FloatArray:
        """Curvature interpolated in the arc-length table (cheap; for the comfort check)."""
        out: FloatArray = np.interp(s_m, self._s_tab, self._k_tab)
        return out


# --- antifragile shape search ------------------------------------------------------------

_SEARCH_POINTS = 161
_SEARCH_U = np.linspace(0.0, 1.0, _SEARCH_POINTS)
# Accept a shape only if the path stays regular and does not wander: |p'| never below this
# share of the chord, length at most this factor over the default shape's, and peak
# curvature at most 10 % over the default's: the paper wants the antifragile path to limit
# curvature too. (Allowing +25 % or +50 % lowers max |dkappa/ds| only a little further,
# 13 -> 10 1/m^2 on an ARTEMIC quarter turn, for a 14-40 % higher |omega| peak.)
_MIN_SPEED_SHARE = 0.3
_MAX_LENGTH_FACTOR = 1.15
_MAX_KAPPA_FACTOR = 1.1


def _score(
    a: Waypoint, b: Waypoint, etas: FloatArray, *, ref_len: float, ref_kmax: float
) -> FloatArray:
    """max |dkappa/ds| per candidate row (on the coarse search grid); inf where a
    constraint is broken."""
    cx, cy = quintic_coefficients(a, b, etas)
    g = _geometry(cx, cy, _SEARCH_U)
    chord = math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
    s = _cumulative_length(g, _SEARCH_U)
    length, kmax, dkmax, _ = _merits(g, s)
    ok = (
        (g.speed_u.min(axis=-1) >= _MIN_SPEED_SHARE * chord)
        & (length <= _MAX_LENGTH_FACTOR * ref_len)
        & (kmax <= _MAX_KAPPA_FACTOR * ref_kmax + 1e-9)
    )
    out: FloatArray = np.where(ok & np.isfinite(dkmax), dkmax, np.inf)
    return out


def antifragile_eta(a: Waypoint, b: Waypoint) -> Eta:
    """Shape parameters that minimise the segment's peak curvature variation max |dkappa/ds|.

    The default shape (eta = chord, chord, 0, 0) puts nearly all the curvature change at
    the two ends (kappa jumps from 0 to its plateau within a few centimetres), the
    "fragile" shape of the paper's Fig. 4b. Minimising max |dkappa/ds| spreads the change
    over the segment (a clothoid-like ramp), at the price of a slightly higher peak
    curvature in the middle and a slightly longer path; the constraints above bound both.
    Search: a 626-point grid in chord units, then a pattern search; deterministic,
    ~5-15 ms per segment.
    """
    ref = QuinticSegment(a, b).merit
    if ref.dkappa_ds_max_1pm2 <= 1e-9:
        return default_eta(a, b)  # already straight: nothing to gain
    chord = math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
    kref = max(ref.kappa_max_1pm, 1e-9)

    def score(cands: FloatArray) -> FloatArray:
        return _score(a, b, cands * chord, ref_len=ref.length_m, ref_kmax=kref)

    c12 = np.array([0.8, 1.0, 1.2, 1.4, 1.6])
    c34 = np.array([-3.0, -1.5, 0.0, 1.5, 3.0])
    grid = np.array(np.meshgrid(c12, c12, c34, c34, indexing="ij")).reshape(4, -1).T
    grid = np.vstack([np.array([[1.0, 1.0, 0.0, 0.0]]), grid])
    scores = score(grid)
    best = grid[int(np.argmin(scores))].copy()
    best_score = float(scores.min())
    step = np.array([0.1, 0.1, 0.75, 0.75])
    moves = np.vstack([np.eye(4), -np.eye(4)])
    for _ in range(60):
        cands = best + moves * step
        sc = score(cands)
        i = int(np.argmin(sc))
        if sc[i] < best_score * (1.0 - 1e-6):
            best, best_score = cands[i].copy(), float(sc[i])
        else:
            step = step * 0.5
            if step[0] < 0.005:
                break
    if not math.isfinite(best_score):
        return default_eta(a, b)
    e = best * chord
    return (float(e[0]), float(e[1]), float(e[2]), float(e[3]))
