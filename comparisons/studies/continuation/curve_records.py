"""Records and codimension-two test functions of two-parameter curves (:mod:`.curves`).

A curve point is a periodic orbit at (p1, p2) that satisfies the curve's defining condition
(a fold, period doubling, Neimark-Sacker point or grazing, :mod:`.located`).  Along a curve
the multipliers μ other than the critical ones are watched; a change between two points is a
codimension-two point (Kuznetsov's names for maps):

* on a fold curve (μ = +1): a second multiplier through +1 -- the **1:1 resonance**; one
  through -1 -- **fold-flip**; a complex pair through |μ| = 1 -- **fold-Neimark-Sacker**;
* on a period-doubling curve (μ = -1): a second -1 -- the **1:2 resonance**; +1 --
  **fold-flip**; a pair -- **flip-Neimark-Sacker**;
* on a Neimark-Sacker curve (μ = exp(±iθ)): θ through π/2 and 2π/3 -- the strong
  resonances **1:4** and **1:3**; the pair turning real at +1 (θ -> 0) -- **1:1 resonance**
  (the NS curve meets a fold curve and ends there), at -1 (θ -> π) -- **1:2 resonance**;
  another multiplier through +1 -- **fold-Neimark-Sacker**, through -1 --
  **flip-Neimark-Sacker**, another pair -- **double Neimark-Sacker**;
* on a grazing curve: the orbit's own fold, flip or Neimark-Sacker test changes --
  **fold-grazing**, **flip-grazing**, **Neimark-Sacker-grazing**;
* on any smooth curve, the orbit's impacts per period changing -- ``<kind>-grazing``: the
  period map is not smooth there (the saltation matrix, Eq. 32-35, grows like 1/|dh_i/dt|)
  and the curve ends.

A turning point of p1 along the curve (dp1/dp2 changes sign) is reported as a turn, not as
a codimension-two point.  A fold curve's **cusp** is where the fold's quadratic coefficient
vanishes and the curve turns back in both parameters as the other fold curve: followed in
p2 it ends there, and the end is reported as a cusp when the coefficient falls to zero
(:func:`~.curves._cusp_end`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .records import complex_pairs

__all__ = ["CurvePoint", "Codim2Point", "Curve", "CurvesResult", "CURVE_KINDS",
           "critical_indices", "codim2_tests", "RESONANT_ANGLES"]

#: the kinds of curves (the codimension-one points continued)
CURVE_KINDS = ("fold", "period-doubling", "neimark-sacker", "grazing")
#: the strong resonances of a Neimark-Sacker pair watched along its curve: angle -> name
RESONANT_ANGLES = {math.pi / 2.0: "1:4 resonance", 2.0 * math.pi / 3.0: "1:3 resonance"}

_IMAG = 1e-10


def critical_indices(kind: str, mu: np.ndarray, previous=None) -> list[int]:
    """The indices of the critical multipliers of ``kind`` in ``mu``: the real one nearest +1
    (fold) or -1 (period doubling), the pair of a Neimark-Sacker point (the two nearest the
    ``previous`` pair, else the complex pair nearest |μ| = 1); none for a grazing."""
    mu = np.asarray(mu, complex)
    if kind in ("fold", "period-doubling"):
        target = 1.0 if kind == "fold" else -1.0
        if previous is not None:
            return [int(np.argmin(np.abs(mu - previous[0])))]
        real = np.abs(mu.imag) <= _IMAG * np.maximum(1.0, np.abs(mu))
        pool = np.where(real, np.abs(mu - target), np.inf)
        if not np.isfinite(pool).any():
            pool = np.abs(mu - target)
        return [int(np.argmin(pool))]
    if kind == "neimark-sacker":
        if previous is not None:
            i = int(np.argmin(np.abs(mu - previous[0])))
            d = np.abs(mu - previous[1])
            d[i] = np.inf
            return [i, int(np.argmin(d))]
        upper = np.where(mu.imag > _IMAG, np.abs(np.abs(mu) - 1.0), np.inf)
        if not np.isfinite(upper).any():
            raise ValueError("neimark-sacker: the orbit has no complex pair of multipliers")
        i = int(np.argmin(upper))
        j = int(np.argmin(np.abs(mu - np.conj(mu[i]))))
        return [i, j]
    return []


def _sign(v: float) -> int:
    return 1 if v > 0 else -1 if v < 0 else 0


def codim2_tests(kind: str, mu: np.ndarray, crit: list[int]) -> dict[str, float]:
    """The codimension-two test functions at one curve point: name -> a value whose sign
    change between two points is that point (names as in the module docstring)."""
    mu = np.asarray(mu, complex)
    others = np.delete(mu, crit)
    cplx = np.abs(others.imag) > _IMAG * np.maximum(1.0, np.abs(others))
    fold = float(np.real(np.prod(others - 1.0)))
    flip = float(np.real(np.prod(others + 1.0)))
    pairs_out = float(((np.abs(others) > 1.0) & cplx).sum() - 0.5)  # its change: a pair
    # '#complex': the complex multipliers among the others (a pair test compares only points
    # with as many: two real multipliers meeting outside the circle is no crossing)
    out: dict[str, float] = {"#complex": float(cplx.sum())}
    if kind == "fold":
        out.update({"1:1 resonance": fold, "fold-flip": flip, "fold-neimark-sacker": pairs_out})
    elif kind == "period-doubling":
        out.update({"fold-flip": fold, "1:2 resonance": flip, "flip-neimark-sacker": pairs_out})
    elif kind == "neimark-sacker":
        a, b = mu[crit[0]], mu[crit[1]]
        theta = abs(math.atan2(a.imag, a.real))
        out.update({name: theta - ang for ang, name in RESONANT_ANGLES.items()})
        # the pair's discriminant (a - b)^2: negative while complex, positive once real
        out["pair turns real"] = float(np.real((a - b) ** 2))
        out.update({"fold-neimark-sacker": fold, "flip-neimark-sacker": flip,
                    "double neimark-sacker": pairs_out})
    elif kind == "grazing":
        allc = np.abs(mu.imag) > _IMAG * np.maximum(1.0, np.abs(mu))
        out = {"#complex": float(allc.sum()),
               "fold-grazing": float(np.real(np.prod(mu - 1.0))),
               "flip-grazing": float(np.real(np.prod(mu + 1.0))),
               "neimark-sacker-grazing": float(((np.abs(mu) > 1.0) & allc).sum() - 0.5)}
    return out


def _num(v):
    return None if v is None or not math.isfinite(v) else float(v)


@dataclass(frozen=True)
class CurvePoint:
    """One point of a curve: the parameters (p1, p2), the orbit's section state, multipliers
    (by decreasing modulus), the critical ones (none for a grazing), impacts per period, gap
    margin (Eq. 36; zero at a grazing from the side without the impact), the smallest impact
    rate, the max-norm residual |P^k(x) - x|, the Newton iterations of its solve and, on a
    fold curve, the fold's quadratic coefficient (zero at a cusp)."""

    p1: float
    p2: float
    state: tuple[float, ...]
    multipliers: tuple[complex, ...]
    critical: tuple[complex, ...]
    impacts_per_period: float
    gap_margin: float
    min_impact_speed: float | None
    residual: float
    iterations: int
    quadratic: float | None = None

    def to_dict(self) -> dict:
        return {"point": [self.p1, self.p2], "state": list(self.state),
                "quadratic_coefficient": self.quadratic,
                "multipliers": complex_pairs(self.multipliers),
                "multipliers_abs": [abs(complex(m)) for m in self.multipliers],
                "critical": complex_pairs(self.critical),
                "impacts_per_period": self.impacts_per_period,
                "gap_margin": _num(self.gap_margin), "min_impact_speed": self.min_impact_speed,
                "residual": self.residual, "iterations": self.iterations}


@dataclass(frozen=True)
class Codim2Point:
    """A codimension-two point (or a turn of p1) met on a curve: kind, (p1, p2), a bound on
    the distance to the true point in each parameter, and words."""

    kind: str
    point: tuple[float, float]
    precision: float
    detail: str = ""

    def to_dict(self) -> dict:
        return {"kind": self.kind, "point": list(self.point), "precision": self.precision,
                "detail": self.detail}


@dataclass(frozen=True)
class Curve:
    """One continued curve: its kind, parameter names, the one-parameter point it started
    from (``start``: the located bifurcation's JSON), its points ordered by p2, the
    codimension-two points met, the turns of p1 and both ends (direction, reason, point)."""

    kind: str
    params: tuple[str, str]
    period: int
    start: dict
    points: tuple[CurvePoint, ...]
    codim2: tuple[Codim2Point, ...] = ()
    turns: tuple[Codim2Point, ...] = ()
    ends: tuple[dict, ...] = ()
    wall_time: float = 0.0

    def p1_at(self, p2: float, tol: float = 1e-12) -> float:
        """p1 of the curve point at ``p2`` (a point of the curve's p2 grid, to ``tol``)."""
        for pt in self.points:
            if abs(pt.p2 - p2) <= tol:
                return pt.p1
        raise KeyError(f"{self.params[1]} = {p2!r}: not a point of the curve")

    def level(self, p1: float) -> list[float]:
        """The p2 values where the curve reaches p1 (linear between neighbouring points)."""
        out = []
        for a, b in zip(self.points, self.points[1:]):
            if (a.p1 - p1) * (b.p1 - p1) <= 0.0 and a.p1 != b.p1:
                out.append(a.p2 + (p1 - a.p1) * (b.p2 - a.p2) / (b.p1 - a.p1))
        return out

    def to_dict(self) -> dict:
        return {"kind": self.kind, "params": list(self.params), "period": self.period,
                "points": [[p.p1, p.p2] for p in self.points],
                "codim2": [c.to_dict() for c in self.codim2],
                "turns": [t.to_dict() for t in self.turns], "ends": [dict(e) for e in self.ends],
                "start": self.start, "orbits": [p.to_dict() for p in self.points],
                "wall_time": self.wall_time}


@dataclass(frozen=True)
class CurvesResult:
    """The curves of one ``mbxval curves`` run (:func:`~.curves.curves`)."""

    scenario: str
    kind: str
    params: tuple[str, str]
    ranges: tuple[tuple[float, float], tuple[float, float]]
    curves: tuple[Curve, ...]
    settings: dict = field(default_factory=dict)
    engine: str = "reference"
    wall_time: float = 0.0
    skipped: tuple[dict, ...] = ()

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "kind": self.kind, "params": list(self.params),
                "ranges": [list(r) for r in self.ranges], "engine": self.engine,
                "curves": [c.to_dict() for c in self.curves], "skipped": list(self.skipped),
                "settings": dict(self.settings), "wall_time": self.wall_time}

    def to_xarray(self):
        """One ``xarray.Dataset`` per curve's points: p1, p2, impacts, gap margin and |μ|
        along a ``point`` dimension (attributes: kind, parameter names)."""
        import xarray as xr
        out = []
        for c in self.curves:
            n = len(c.points)
            out.append(xr.Dataset(
                {c.params[0]: ("point", [p.p1 for p in c.points]),
                 c.params[1]: ("point", [p.p2 for p in c.points]),
                 "impacts_per_period": ("point", [p.impacts_per_period for p in c.points]),
                 "gap_margin": ("point", [p.gap_margin for p in c.points]),
                 "multipliers_abs": (("point", "index"),
                                     np.abs(np.array([p.multipliers for p in c.points],
                                                     complex)).reshape(n, -1))},
                attrs={"kind": c.kind, "params": ",".join(c.params), "period": c.period}))
        return out
