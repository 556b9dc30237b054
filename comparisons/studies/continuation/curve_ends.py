"""What a two-parameter curve meets at its ends and along it (the helpers of :mod:`.curves`).

Extrapolations to where a curve cannot be solved any more -- a grazing of the continued
orbit (:func:`grazing_end`), a fold curve's cusp (:func:`cusp_end`) --, the turns of p1
along a curve (:func:`turns`) and the words of each codimension-two kind (:func:`words`).
"""
from __future__ import annotations

import math

import numpy as np

from .curve_records import Codim2Point
from .curve_solve import Solution

__all__ = ["grazing_end", "cusp_end", "turns", "words"]


def grazing_end(kind: str, pts: list[Solution], failed_p2: float) -> Codim2Point | None:
    """A grazing of the continued orbit ahead of the last points: the gap margin or the
    squared smallest impact rate, linear in p2 there, extrapolated to zero from the last two
    points (precision: the change when extrapolated from the third last instead), if the
    zero lies before ``failed_p2`` (within one more step)."""
    if len(pts) < 2:
        return None
    for what, f in (("gap margin", lambda q: q.measures.gap_margin),
                    ("impact rate", lambda q: (q.measures.min_impact_speed or math.inf) ** 2)):
        vals = [f(q) for q in pts[-3:]]
        if not all(math.isfinite(v) for v in vals) or vals[-1] >= vals[-2]:
            continue
        a, b = pts[-2], pts[-1]

        def zero(q, r, fq, fr):
            w = fr / (fr - fq)
            return r.p1 + w * (q.p1 - r.p1), r.p2 + w * (q.p2 - r.p2)

        p = zero(a, b, vals[-2], vals[-1])
        reach = 2.0 * abs(failed_p2 - b.p2)
        if not (0.0 <= (p[1] - b.p2) * math.copysign(1.0, failed_p2 - b.p2) <= reach):
            continue
        prec = reach
        if len(pts) >= 3:
            p3 = zero(pts[-3], b, vals[0], vals[-1])
            prec = max(abs(p3[0] - p[0]), abs(p3[1] - p[1]))
        return Codim2Point(kind=f"{kind}-grazing", point=p, precision=prec,
                           detail=f"the orbit's {what} vanishes (extrapolated from the last "
                                  "points): its impacts change and the curve ends")
    return None


def cusp_end(pts: list[Solution], failed_p2: float) -> Codim2Point | None:
    """A cusp ahead of the last fold points: where the quadratic coefficient a vanishes.  Near
    a cusp a is linear in the curve's coordinate u and the parameters are quadratic and cubic
    in it (the normal form's fold curve (β1, β2) = (2u³, -3u²), a ∝ u), so p1 and p2 are
    c0 + c2 a² + c3 a³ to O(a⁴): fitted through the last three points and taken at a = 0, if
    |a| fell along them and the zero lies within twice the failed step of the last point.
    Precision: the change from the lower-order estimate (a² linear, from the last two)."""
    if len(pts) < 3 or any(q.quadratic is None for q in pts[-3:]):
        return None
    q3 = pts[-3:]
    a = np.array([q.quadratic for q in q3])
    if not (abs(a[0]) > abs(a[1]) > abs(a[2]) and np.all(np.sign(a) == np.sign(a[0]))):
        return None
    A = np.stack([np.ones(3), a ** 2, a ** 3], axis=1)
    try:
        p = tuple(float(np.linalg.solve(A, [getattr(q, n) for q in q3])[0]) for n in ("p1", "p2"))
    except np.linalg.LinAlgError:
        return None
    b, c = q3[-1], q3[-2]
    w = a[2] ** 2 / (a[2] ** 2 - a[1] ** 2)
    low = (b.p1 + w * (c.p1 - b.p1), b.p2 + w * (c.p2 - b.p2))
    if not 0.0 <= (p[1] - b.p2) * math.copysign(1.0, failed_p2 - b.p2) <= 2.0 * abs(failed_p2 - b.p2):
        return None
    return Codim2Point(kind="cusp", point=p, precision=max(abs(low[0] - p[0]), abs(low[1] - p[1])),
                       detail="the fold's quadratic coefficient vanishes (extrapolated: the "
                              "curve cannot be stepped in p2 through it)")


def turns(pts: list[Solution], param: str) -> list[Codim2Point]:
    """Extrema of p1 along the curve: the vertex of the parabola p1(p2) through three points."""
    out = []
    for a, b, c in zip(pts, pts[1:], pts[2:]):
        if (b.p1 - a.p1) * (c.p1 - b.p1) < 0.0:
            x = np.array([a.p2, b.p2, c.p2])
            y = np.array([a.p1, b.p1, c.p1])
            cf = np.polyfit(x - b.p2, y, 2)
            u = -cf[1] / (2.0 * cf[0]) if cf[0] != 0 else 0.0
            out.append(Codim2Point(kind=f"turn in {param}",
                                   point=(float(np.polyval(cf, u)), float(b.p2 + u)),
                                   precision=float(max(abs(c.p2 - a.p2), abs(c.p1 - a.p1))),
                                   detail=f"{param} has an extremum along the curve"))
    return out


def words(kind: str) -> str:
    return {"1:1 resonance": "a double multiplier +1: the curve meets a fold curve",
            "1:2 resonance": "a double multiplier -1: the curve meets a period-doubling curve",
            "1:3 resonance": "the Neimark-Sacker pair at exp(±2πi/3)",
            "1:4 resonance": "the Neimark-Sacker pair at ±i",
            "fold-flip": "multipliers +1 and -1 at once",
            "fold-neimark-sacker": "a multiplier +1 and a pair on the unit circle at once",
            "flip-neimark-sacker": "a multiplier -1 and a pair on the unit circle at once",
            "double neimark-sacker": "two pairs on the unit circle at once",
            "fold-grazing": "the grazing orbit has a multiplier +1",
            "flip-grazing": "the grazing orbit has a multiplier -1",
            "neimark-sacker-grazing": "the grazing orbit has a pair on the unit circle"}.get(kind, "")
