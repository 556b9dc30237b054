"""Detection and location of the bifurcations of a continued branch of period-k orbits.

Between two consecutive points a, b of a branch (:mod:`.arclength`), with
Floquet multipliers μ (eigenvalues of the monodromy matrix DP^k):

* **grazing**: the number of impacts per period differs; at the located value
  a point of the orbit touches the wall with zero normal velocity (the gap
  margin of :func:`~mbxval.comparisons.studies.continuation.orbits.orbit_measures` tends to 0 on one side, the
  smallest impact rate |dh_i/dt| on the other).  The period map is not smooth
  there (the saltation matrix of Eq. 32-35 grows like 1/|dh_i/dt|), so the
  smooth tests below are not compared across a grazing;
* **fold**: a real multiplier through +1: the sign of det(DP^k - I) changes.
  A turning point (the tangent's parameter component dp/ds changes sign) is
  the generic case; a sign change without a turn is a branch point
  (a symmetry-breaking pitchfork of these Z2-symmetric orbits, or a
  transcritical point), said so in ``detail``;
* **period-doubling**: a real multiplier through -1: det(DP^k + I) changes sign;
* **neimark-sacker**: a complex pair through |μ| = 1: the number of complex
  multipliers outside the unit circle changes while the number of complex
  ones does not (two real multipliers meeting outside the circle is no
  crossing).

Each detected change is located in the arclength along the predictor of a
(every trial point is a converged orbit, :meth:`Problem.corrector`) until the
parameter is known to ``tol``: the bracket [p_lo, p_hi] is narrower than
``tol`` and |dp/ds| Δs, the most the parameter can move across it (this
bounds a fold's value, where p_lo and p_hi lie on the same side), is too.
Where the change has a continuous test function, smooth in the arclength and
of opposite signs on its two sides (dp/ds at a turning point, det(DP^k - I) at
a branch point, det(DP^k + I) at a period doubling, the product of |μ| - 1 over
the complex multipliers above the real axis at a Neimark-Sacker point), the
trial point is the Illinois (modified regula falsi) zero of the test across the
bracket, kept a hundredth of the bracket from its ends; else, and once a trial
point's test disagrees with its side, the bracket's midpoint (bisection).  The
bracket's guarantee is the same either way; the test's zero needs fewer orbits.
"""
from __future__ import annotations

import cmath
import math

import numpy as np

from mbxval.reference.geometry import POINT_NAMES

from .arclength import Point, Problem
from .records import LocatedBifurcation

__all__ = ["detect", "locate", "grazing_end", "pd_eigenvector"]

_IMAG = 1e-10


def _sign(v: float) -> int:
    return 1 if v > 0 else -1 if v < 0 else 0


def _det_minus(pt: Point) -> int:
    return _sign(float(np.real(np.prod(pt.mu - 1.0))))


def _det_plus(pt: Point) -> int:
    return _sign(float(np.real(np.prod(pt.mu + 1.0))))


def _complex_counts(pt: Point) -> tuple[int, int]:
    cplx = np.abs(pt.mu.imag) > _IMAG * np.maximum(1.0, np.abs(pt.mu))
    return int(cplx.sum()), int((cplx & (np.abs(pt.mu) > 1.0)).sum())


def _ns_test(pt: Point) -> float:
    """The product of |μ| - 1 over the complex multipliers above the real axis: its sign flips
    whenever a complex pair crosses the unit circle (while the complex count stays)."""
    mu = pt.mu
    upper = mu[mu.imag > _IMAG * np.maximum(1.0, np.abs(mu))]
    return float(np.prod(np.abs(upper) - 1.0)) if upper.size else math.nan


def _tested(side, test):
    """A side function carrying its continuous test function (``side.test``; see the module
    docstring)."""
    side.test = test
    return side


def detect(a: Point, b: Point) -> list[tuple[str, str, object]]:
    """The changes between consecutive points: (kind, detail, side function) each.

    The side function maps a point to a value that equals its value at a on
    a's side of the change; where it has one, its ``test`` attribute is the change's
    continuous test function (see the module docstring).
    """
    if a.impacts != b.impacts:
        return [("grazing", "", lambda pt: pt.impacts)]
    out = []
    if _sign(a.tau[6]) != _sign(b.tau[6]) and _sign(a.tau[6]) != 0:
        out.append(("fold", "turning point: the branch turns back in the parameter",
                    _tested(lambda pt: _sign(pt.tau[6]), lambda pt: float(pt.tau[6]))))
    elif _det_minus(a) != _det_minus(b):
        out.append(("fold", "branch point: a real multiplier through +1 without a turn of "
                    "the branch (a symmetry-breaking pitchfork or a transcritical point)",
                    _tested(lambda pt: _det_minus(pt),
                            lambda pt: float(np.real(np.prod(pt.mu - 1.0))))))
    if _det_plus(a) != _det_plus(b):
        out.append(("period-doubling", "", _tested(lambda pt: _det_plus(pt),
                                                   lambda pt: float(np.real(np.prod(pt.mu + 1.0))))))
    ca, cb = _complex_counts(a), _complex_counts(b)
    if ca[0] == cb[0] and ca[1] != cb[1]:
        out.append(("neimark-sacker", "", _tested(lambda pt: _complex_counts(pt)[1], _ns_test)))
    return out


def _illinois(test, hi, f_lo, f_hi, s_lo, s_hi) -> float | None:
    """The trial arclength of the Illinois step across [s_lo, s_hi] (None: bisect)."""
    if test is None or hi is None or not (math.isfinite(f_lo) and math.isfinite(f_hi)) \
            or f_lo * f_hi >= 0.0:
        return None
    w = s_hi - s_lo
    s = s_lo + w * f_lo / (f_lo - f_hi)
    return min(max(s, s_lo + 0.01 * w), s_hi - 0.01 * w)


def _side(prob: Problem, pt: Point) -> dict:
    m = pt.measures
    return {"value": pt.p, "impacts_per_period": pt.impacts / prob.k, "stable": pt.stable,
            "multipliers_abs": [float(v) for v in np.abs(pt.mu)],
            "gap_margin": None if not math.isfinite(m.gap_margin) else float(m.gap_margin),
            "gap_margin_constraint": int(m.gap_margin_constraint),
            "min_impact_speed": m.min_impact_speed}


def _critical(kind: str, mu: np.ndarray) -> complex | None:
    if kind == "fold":
        real = mu[np.abs(mu.imag) <= _IMAG * np.maximum(1.0, np.abs(mu))]
        pool = real if real.size else mu
        return complex(pool[np.argmin(np.abs(pool - 1.0))])
    if kind == "period-doubling":
        return complex(mu[np.argmin(np.abs(mu + 1.0))])
    if kind == "neimark-sacker":
        upper = mu[mu.imag > _IMAG]
        pool = upper if upper.size else mu
        return complex(pool[np.argmin(np.abs(np.abs(pool) - 1.0))])
    return None


def pd_eigenvector(monodromy) -> np.ndarray:
    """The unit (real) eigenvector of the multiplier nearest -1."""
    w, v = np.linalg.eig(np.asarray(monodromy, float))
    i = int(np.argmin(np.abs(w + 1.0)))
    vec = np.real(v[:, i])
    return vec / np.linalg.norm(vec)


def _detail(kind: str, detail: str, crit, lo: Point, hi: Point | None, k: int) -> str:
    if kind == "neimark-sacker" and crit is not None:
        turns = abs(cmath.phase(crit)) / (2.0 * math.pi)
        near = [f"{n}/{d}" for d in (3, 4) for n in range(1, d) if math.gcd(n, d) == 1
                and abs(turns - n / d) < 0.02]
        return (f"pair at angle {turns:.4f} turns (arg μ / 2π)"
                + (f", near the strong resonance {near[0]}" if near else ""))
    if kind == "grazing":
        if hi is None:
            m = lo.measures
            if m.gap_margin <= (m.min_impact_speed or math.inf):
                j = m.gap_margin_constraint
                what = (f"h{j} (point {POINT_NAMES.get(j, '?')}) touches the wall "
                        f"(gap margin {m.gap_margin:.3g})")
            else:
                what = f"an impact's rate goes to zero ({m.min_impact_speed:.3g})"
            return (f"{what}; the branch ends there: no periodic orbit continues it on the "
                    f"other side (Newton shooting from the grazing orbit fails), {lo.impacts / k:g} "
                    "impacts per period on this side")
        few, many = (lo, hi) if lo.impacts < hi.impacts else (hi, lo)
        j = few.measures.gap_margin_constraint
        return (f"h{j} (point {POINT_NAMES.get(j, '?')}) touches the wall: {few.impacts / k:g} -> "
                f"{many.impacts / k:g} impacts per period; gap margin {few.measures.gap_margin:.3g} "
                f"on one side, smallest impact rate {many.measures.min_impact_speed:.3g} on the other")
    return detail


def _vanishing(pts: list[Point]) -> list[float]:
    """The measure that goes to zero at a grazing approached along ``pts``, linear in the
    parameter: the gap margin, or the square of the smallest impact rate (the virtual
    penetration it comes from is linear), whichever falls more relative to the first point."""
    first, last = pts[0].measures, pts[-1].measures
    gm = [pt.measures.gap_margin for pt in pts]
    v2 = [(pt.measures.min_impact_speed or 0.0) ** 2 for pt in pts]
    r_gm = last.gap_margin / first.gap_margin if math.isfinite(first.gap_margin) else math.inf
    r_v2 = v2[-1] / v2[0] if v2[0] > 0 else math.inf
    return gm if r_gm <= r_v2 else v2


def _extrapolate_grazing(los: list[Point]) -> tuple[float, float]:
    """The parameter where the vanishing measure reaches zero, extrapolated from the last two
    orbits; precision: the difference to the extrapolation from the third last and the last
    (the error of a linear extrapolation from farther away, an overestimate)."""
    f = _vanishing(los)
    p = [pt.p for pt in los]

    def zero(i, j):
        return p[j] - f[j] * (p[j] - p[i]) / (f[j] - f[i]) if f[j] != f[i] else p[j]

    v1, v2 = zero(-2, -1), zero(-3 if len(los) > 2 else -2, -1)
    return v1, abs(v1 - v2)


def locate(prob: Problem, a: Point, b: Point | None, kind: str, detail: str, side, *,
           tol: float = 1e-8, span: float | None = None, before: tuple = (),
           max_bisections: int = 80) -> LocatedBifurcation | None:
    """Locate the change ``kind`` between points a and b (see the module docstring).

    The bracket [s_lo, s_hi] is in arclength from a (s_hi = τ_a·(z_b - z_a),
    or ``span`` when b is None: a grazing where the branch ends, the corrector
    failing beyond it).  Each trial point (the Illinois zero of ``side.test``
    where it applies, else the midpoint) is predicted from the current lo point
    along its tangent and corrected on the hyperplane normal to it; a
    trial point with ``side(pt) == side(a)`` becomes lo.  For a grazing, a
    midpoint whose corrector fails counts as the far side, and when the far
    side never converges the grazing value is extrapolated from the orbits on
    this side (``before``: branch points before a, to have some even if no
    midpoint converges).  None if nothing can be said.
    """
    def z(pt):
        return np.r_[pt.x / prob.a, pt.p / prob.b]

    s_lo = 0.0
    s_hi = float(a.tau @ (z(b) - z(a))) if b is not None else float(span)
    lo, hi = a, b
    want = side(a)

    def hi_p():
        return hi.p if hi is not None else float(lo.p + prob.b * lo.tau[6] * (s_hi - s_lo))

    def bound():
        taus = [abs(lo.tau[6])] + ([abs(hi.tau[6])] if hi is not None else [])
        return prob.b * max(taus) * (s_hi - s_lo)

    los = list(before) + [a]
    test = getattr(side, "test", None)
    f_lo = test(a) if test else math.nan
    f_hi = test(b) if test and b is not None else math.nan
    moved = None   # the end the last trial point replaced (Illinois: halve the other's test)
    known = False  # the bracket is within tol (possibly a and b themselves: nothing to refine)
    for _ in range(max_bisections):
        if abs(hi_p() - lo.p) < tol and bound() < tol:
            known = True
            break
        s_rf = _illinois(test, hi, f_lo, f_hi, s_lo, s_hi)
        s_mid = 0.5 * (s_lo + s_hi) if s_rf is None else s_rf
        pt = prob.corrector(z(lo) + (s_mid - s_lo) * lo.tau, lo.tau, jacobian=lo.jacobian)
        if pt is None and kind != "grazing":
            break
        f = test(pt) if test and pt is not None else math.nan
        if pt is not None and side(pt) == want:
            if not f * f_lo > 0.0:
                test = None   # the test disagrees with the side: bisect from here on
            lo, s_lo, f_lo = pt, s_mid, f
            if moved == "lo":
                f_hi *= 0.5
            moved = "lo"
            los.append(pt)
        else:
            if pt is not None and not f * f_hi > 0.0:
                test = None
            hi, s_hi, f_hi = pt, s_mid, f
            if moved == "hi":
                f_lo *= 0.5
            moved = "hi"
    if lo is a and hi is b and not known and not (kind == "grazing" and len(los) >= 2):
        return None
    precision = max(abs(hi_p() - lo.p), bound())
    ref = lo
    if kind == "grazing" and hi is None and len(los) >= 2:
        # the corrector fails before the grazing itself (an iterate off the orbit hits
        # the wall): extrapolate the vanishing measure, linear in the parameter, to zero
        value, precision = _extrapolate_grazing(los)
    elif kind == "fold" and hi is not None and _sign(lo.tau[6]) != _sign(hi.tau[6]):
        # the turning point: where dp/ds, linear across the small bracket, vanishes
        w = lo.tau[6] / (lo.tau[6] - hi.tau[6])
        ref = prob.corrector(z(lo) + w * (s_hi - s_lo) * lo.tau, lo.tau, jacobian=lo.jacobian) or lo
        value = ref.p
    elif kind == "grazing" and hi is not None:
        value = 0.5 * (lo.p + hi_p())
    elif kind == "grazing":
        value = lo.p
    else:
        ref = prob.corrector(z(lo) + 0.5 * (s_hi - s_lo) * lo.tau, lo.tau, jacobian=lo.jacobian) or lo
        value = ref.p
    crit = _critical(kind, ref.mu)
    eigvec = pd_eigenvector(ref.monodromy) if kind == "period-doubling" else None
    sides = (_side(prob, lo),) + ((_side(prob, hi),) if hi is not None else
                                  ({"value": hi_p(), "impacts_per_period": None,
                                    "stable": None, "multipliers_abs": None,
                                    "orbit": "none (the corrector fails)"},))
    return LocatedBifurcation(
        kind=kind, value=float(value), bracket=(float(lo.p), float(hi_p())),
        precision=float(precision), s=float(a.s + 0.5 * (s_lo + s_hi)),
        state=tuple(float(v) for v in ref.x), multipliers=tuple(complex(m) for m in ref.mu),
        critical=crit, sides=sides, detail=_detail(kind, detail, crit, lo, hi, prob.k),
        eigenvector=None if eigvec is None else tuple(float(v) for v in eigvec), period=prob.k)


def grazing_end(prob: Problem, a: Point, span: float, *, tol: float = 1e-8,
                before: tuple = ()):
    """Where the corrector fails within ``span`` of a: a grazing that ends the branch, or None.

    Bisects between a and the failure (orbits with a's impacts on one side) and
    accepts the end as a grazing when, at the last orbit, the gap margin or the
    smallest impact rate is as small as it would be had it gone to zero at the
    located value from its value at the first of ``before`` (or a): linearly for a margin,
    like a square root for an impact rate, within a factor 10.
    """
    bif = locate(prob, a, None, "grazing", "", lambda pt: pt.impacts, tol=tol, span=span,
                 before=before)
    if bif is None:
        return None
    lo = bif.sides[0]
    ref = before[0] if before else a
    frac = abs(bif.value - bif.bracket[0]) / max(abs(bif.bracket[0] - ref.p), 1e-300)
    # a gap margin vanishes linearly in the parameter, an impact rate like its square root
    for key, start, power in (("gap_margin", ref.measures.gap_margin, 1.0),
                              ("min_impact_speed", ref.measures.min_impact_speed, 0.5)):
        v = lo.get(key)
        if v is not None and start is not None and math.isfinite(start) \
                and v <= 10.0 * frac ** power * start:
            return bif
    return None
