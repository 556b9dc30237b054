"""Two-parameter continuation of folds, period doublings, Neimark-Sacker points and grazings
(``mbxval curves``).

A codimension-one point of the period-k orbits (:mod:`.located`) located in p1 at the
scenario's value of p2 is continued in p2: the curve is stepped in p2 (secant predictor of
the state and p1 from the last two points, the step halved where a solve fails), and at each
p2 the point is solved for (x, p1):

* fold, period doubling, Neimark-Sacker point: Newton on the extended system -- the
  periodic-orbit equations P^k(x; p1, p2) - x = 0 (angles modulo 2π) and the defining
  condition g(x, p1) = 0 of the point, 7 equations in 7 unknowns: g = μ - 1 for the real
  multiplier nearest +1 (a fold, where det(DP^k - I) = 0), g = μ + 1 for the one nearest
  -1 (det(DP^k + I) = 0), g = μ_a μ_b - 1 for the Neimark-Sacker pair (|μ|² - 1 while it is
  complex: the product of the pair's moduli is 1; no bialternate matrix).  The Jacobian is
  [[DP^k - I, ∂P^k/∂p1], [∂g/∂x, ∂g/∂p1]]: the monodromy DP^k (variational equations with
  Müller's saltation matrices, Eq. 26-27 and 32-35, on the reference), ∂P^k/∂p1 by central
  differences (:func:`~.orbits.param_derivative`) and ∂g by forward differences of the
  multipliers.  The system is regular at a generic fold (where the orbit equations alone
  are singular), period doubling and Neimark-Sacker point, so Newton converges to the point
  itself; it stops when |P^k(x) - x| < ``newton_tol`` and the Newton step in p1 is below
  ``tol``, which then bounds the error in p1 (the convergence is at least linear with a
  small ratio: the finite differences only perturb the Jacobian);
* grazing: the orbit family at fixed p2 is followed in p1 by Newton shooting on the side
  where its impact pattern persists, and the measure that vanishes at the grazing -- the
  gap margin (the smallest non-impact minimum of a gap h_i, Eq. 36) or the square of the
  smallest impact rate (:func:`~.orbits.orbit_measures`), both linear in p1 there -- is
  driven to zero by secant steps, halved back into that side when one crosses (across the
  grazing the period map is not smooth); the last secant step bounds the error in p1.

Along the curve the codimension-two tests of :mod:`.curve_records` are evaluated at every
point and a sign change is located by regula falsi (Illinois) in p2, each iterate a solve
of the point.  A curve ends at the ends of the p2 range, when it leaves the p1 range, where
its orbit's impacts change (a grazing of the continued orbit: located by extrapolating the
vanishing measure), where a solve fails at the smallest step (a turn back in p2; on a fold
curve whose quadratic coefficient falls to zero there, a cusp, located by its normal form),
at ``max_points`` per direction, or at the curve's ``time_budget``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from mbxval.reference.params import NONDIM_FIELDS, ParameterError
from mbxval.reference.scenario import Scenario, ScenarioError

from .continuation import ContinuationSettings, continuation
from .curve_ends import cusp_end, grazing_end, turns, words
from .curve_records import CURVE_KINDS, Codim2Point, Curve, CurvePoint, CurvesResult
from .curve_solve import Solution, Solver
from .orbits import OrbitSettings, PeriodMaps

__all__ = ["CurveSettings", "curves", "continue_curve", "curves_summary"]


@dataclass(frozen=True)
class CurveSettings:
    """The numbers of a two-parameter continuation (parameter units unless said otherwise).

    orbit: the shooting (:class:`~.orbits.OrbitSettings`); step: the p2 step (None: a
    twentieth of the p2 range), halved where a solve fails down to ``step * min_step``;
    max_points: points per direction at most; newton_max: iterations of one solve; tol: the
    precision in p1 of every curve point (and of the one-parameter location of the start);
    codim2_tol: the p2 bracket at which a codimension-two point's location stops; fd_state:
    the forward-difference step of the defining condition in the state (the parameter's is
    ``orbit.fd_step``); time_budget: wall seconds per curve; max_curves: curves continued
    at most (the located points nearest ``at`` first); transient, max_period: of the
    one-parameter continuation's scenario seeds.
    """

    orbit: OrbitSettings = OrbitSettings()
    step: float | None = None
    min_step: float = 1.0 / 64.0
    max_points: int = 40
    newton_max: int = 10
    tol: float = 1e-8
    codim2_tol: float = 1e-7
    fd_state: float = 1e-6
    time_budget: float = 300.0
    max_curves: int = 4
    transient: int = 300
    max_period: int = 8

    def __post_init__(self):
        if self.step is not None and not (math.isfinite(self.step) and self.step > 0):
            raise ValueError(f"step: must be a positive number, got {self.step!r}")
        for name in ("min_step", "tol", "codim2_tol", "fd_state", "time_budget"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")
        for name in ("max_points", "newton_max", "max_curves", "max_period"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: must be at least 1, got {getattr(self, name)!r}")


def _record(sol: Solution, k: int) -> CurvePoint:
    m = sol.measures
    return CurvePoint(p1=sol.p1, p2=sol.p2, state=tuple(float(v) for v in sol.x),
                      multipliers=tuple(complex(v) for v in sol.mu),
                      critical=tuple(complex(sol.mu[i]) for i in sol.crit),
                      impacts_per_period=sol.impacts / k, gap_margin=float(m.gap_margin),
                      min_impact_speed=m.min_impact_speed, residual=sol.residual,
                      iterations=sol.iterations, quadratic=sol.quadratic)


def _locate(solver: Solver, a: Solution, b: Solution, name: str, s: CurveSettings,
            max_iter: int = 8) -> tuple[Solution | None, tuple[float, float], float]:
    """Regula falsi (Illinois) in p2 on the test ``name`` between a and b: (the last solved
    point, the located (p1, p2), a bound on its error in either parameter)."""
    ta, tb = solver.tests(a)[name], solver.tests(b)[name]
    last = None
    for _ in range(max_iter):
        if abs(b.p2 - a.p2) < s.codim2_tol or ta == tb:
            break
        w = ta / (ta - tb)
        p2 = a.p2 + w * (b.p2 - a.p2)
        m = solver.solve(a.x + w * (b.x - a.x), a.p1 + w * (b.p1 - a.p1), p2, a.crit_values)
        if m is None:
            break
        last = m
        tm = solver.tests(m)[name]
        if (tm > 0) == (ta > 0):
            a, ta, tb = m, tm, 0.5 * tb
        else:
            b, tb, ta = m, tm, 0.5 * ta
        if tm == 0.0:
            a = b = m
            break
    w = 0.5 if ta == tb else min(max(ta / (ta - tb), 0.0), 1.0)
    point = (a.p1 + w * (b.p1 - a.p1), a.p2 + w * (b.p2 - a.p2))
    return last, point, max(abs(b.p2 - a.p2), abs(b.p1 - a.p1))


def _follow(solver: Solver, first: Solution, direction: float, lo2: float, hi2: float,
            s: CurveSettings, step: float, deadline: float, progress=None):
    """The points beyond ``first`` in p2's ``direction``, the codimension-two points met, and
    the end (direction, reason, point)."""
    pts, found = [first], []
    h = step
    u = 0.0   # p2 - first.p2 in steps: whole steps give p2 = first.p2 ± n step exactly
    bound = hi2 if direction > 0 else lo2
    name = "up" if direction > 0 else "down"

    def end(reason, point=None):
        q = pts[-1]
        return pts[1:], found, {"direction": name, "reason": reason,
                                "point": list(point or (q.p1, q.p2))}

    while len(pts) <= s.max_points:
        a = pts[-1]
        if abs(a.p2 - bound) <= 1e-12 * max(1.0, abs(bound)):
            return end("end of the range")
        if time.monotonic() > deadline:
            return end(f"time budget ({s.time_budget:g} s)")
        p2 = first.p2 + direction * (u + h / step) * step
        if (p2 - bound) * direction > 0.0:
            p2 = bound
        if len(pts) >= 2:
            z = pts[-2]
            w = (p2 - a.p2) / (a.p2 - z.p2)
            x0, p10 = a.x + w * (a.x - z.x), a.p1 + w * (a.p1 - z.p1)
        else:
            x0, p10 = a.x, a.p1
        b = solver.solve(x0, p10, p2, a.crit_values)
        if b is not None and b.impacts != a.impacts:
            g = grazing_end(solver.kind, pts, p2)
            found.append(g or Codim2Point(
                kind=f"{solver.kind}-grazing", point=(0.5 * (a.p1 + b.p1), 0.5 * (a.p2 + b.p2)),
                precision=max(abs(b.p1 - a.p1), abs(b.p2 - a.p2)),
                detail=f"impacts per period {a.impacts / solver.k:g} -> {b.impacts / solver.k:g}"))
            return end("the orbit's impacts change (a grazing): the curve ends",
                       found[-1].point)
        if b is None or abs(b.p1 - a.p1) > 0.5 * (solver.hi - solver.lo):
            h *= 0.5
            if h >= step * s.min_step:
                continue
            g = grazing_end(solver.kind, pts, p2)
            if g is not None:
                found.append(g)
                return end("the orbit grazes: the curve ends", g.point)
            g = cusp_end(pts, p2) if solver.kind == "fold" else None
            if g is not None:
                found.append(g)
                return end("a cusp: the curve turns back in both parameters as the other "
                           "fold curve", g.point)
            return end("the solve failed at the smallest step (the curve turns back in "
                       f"{solver.param2}, a cusp, or the orbit is lost)")
        if not solver.lo <= b.p1 <= solver.hi:
            return end(f"left the {solver.param} range")
        ta, tb = solver.tests(a), solver.tests(b)
        ends_here = None
        for key in ta:
            if key.startswith("#") or (ta[key] > 0) == (tb[key] > 0):
                continue
            if key in ("fold-neimark-sacker", "flip-neimark-sacker", "double neimark-sacker",
                       "neimark-sacker-grazing") and ta.get("#complex") != tb.get("#complex"):
                continue   # two real multipliers meeting is no pair through the circle
            _, point, prec = _locate(solver, a, b, key, s)
            kind = key
            if key == "pair turns real":
                kind = "1:1 resonance" if np.real(b.mu[b.crit[0]]) > 0 else "1:2 resonance"
                ends_here = point
            found.append(Codim2Point(kind=kind, point=point, precision=prec,
                                     detail=words(kind)))
        if ends_here is not None:
            return end("the Neimark-Sacker pair turns real (beyond: a neutral saddle)",
                       ends_here)
        pts.append(b)
        if progress is not None:
            progress(1)
        u += h / step
        h = min(step, 2.0 * h)
    return end(f"max points ({s.max_points})")


def continue_curve(solver: Solver, first: Solution, *, lo2: float, hi2: float,
                   settings: CurveSettings, start: dict, progress=None) -> Curve:
    """The curve through ``first`` over [lo2, hi2] (both directions in p2)."""
    t0 = time.monotonic()
    step = settings.step or (hi2 - lo2) / 20.0
    deadline = t0 + settings.time_budget
    down, f_down, e_down = _follow(solver, first, -1.0, lo2, hi2, settings, step, deadline,
                                   progress)
    up, f_up, e_up = _follow(solver, first, 1.0, lo2, hi2, settings, step, deadline, progress)
    pts = list(reversed(down)) + [first] + up
    found = sorted(f_down + f_up, key=lambda c: c.point[1])
    return Curve(kind=solver.kind, params=(solver.param, solver.param2), period=solver.k,
                 start=start, points=tuple(_record(p, solver.k) for p in pts),
                 codim2=tuple(found), turns=tuple(turns(pts, solver.param)),
                 ends=(e_down, e_up), wall_time=time.monotonic() - t0)


def _check(scenario: Scenario, kind, param, lo, hi, param2, lo2, hi2) -> None:
    if kind not in CURVE_KINDS:
        raise ValueError(f"kind {kind!r}: one of {', '.join(CURVE_KINDS)}")
    for name, p in (("param", param), ("param2", param2)):
        if p not in NONDIM_FIELDS:
            raise ValueError(f"{name} {p!r}: not a non-dimensional parameter "
                             f"(one of {', '.join(NONDIM_FIELDS)})")
    if param == param2:
        raise ValueError(f"param2 {param2!r}: must differ from param")
    for name, (a, b) in (("lo, hi", (lo, hi)), ("lo2, hi2", (lo2, hi2))):
        if not (math.isfinite(a) and math.isfinite(b)) or b <= a:
            raise ValueError(f"{name}: need finite lo < hi, got {a}, {b}")
    if scenario.units != "nondimensional":
        raise ScenarioError(f"param {param}: scenario {scenario.name!r} is physical; curves "
                            "change non-dimensional parameters, use a [nondimensional] scenario")
    v2 = getattr(scenario.params, param2)
    if not lo2 <= v2 <= hi2:
        raise ValueError(f"lo2, hi2: the scenario's {param2} = {v2:g} (where the curve "
                         f"starts) is outside [{lo2:g}, {hi2:g}]")
    for v in (lo2, hi2):
        try:
            scenario.params.replace(**{param2: v})
        except ParameterError as exc:
            raise ValueError(f"lo2, hi2: {param2} = {v:g} is not a valid value ({exc})") from None


def curves(scenario: Scenario, *, kind: str, param: str = "q1", lo: float, hi: float,
           param2: str, lo2: float, hi2: float, seeds=(), starts=None, at: float | None = None,
           bounds: tuple[float, float] | None = None, engine: str = "reference", options: dict | None = None,
           settings: CurveSettings | None = None, progress=None) -> CurvesResult:
    """Continue the ``kind`` points of the scenario's periodic orbits in (param, param2).

    starts: located bifurcations (:class:`~.records.LocatedBifurcation`, at the scenario's
    param2) to start from; None: those of ``kind`` that the one-parameter
    :func:`~.continuation.continuation` in ``param`` over [lo, hi] from ``seeds`` (default:
    the scenario's own seed) locates, nearest ``at`` first, at most ``max_curves``.  Each is
    continued in param2 over [lo2, hi2] while p1 stays in ``bounds`` (default [lo, hi]; it
    must hold [lo, hi]).  progress: called with 1
    after each curve point.
    """
    s = settings or CurveSettings()
    _check(scenario, kind, param, lo, hi, param2, lo2, hi2)
    b_lo, b_hi = (lo, hi) if bounds is None else (float(bounds[0]), float(bounds[1]))
    if not b_lo <= lo < hi <= b_hi:
        raise ValueError(f"bounds: [{b_lo:g}, {b_hi:g}] must hold [lo, hi] = [{lo:g}, {hi:g}]")
    t0 = time.monotonic()
    maps = PeriodMaps(scenario, engine, dict(options or {}))
    skipped = []
    if starts is None:
        cs = ContinuationSettings(orbit=s.orbit, locate_tol=s.tol, transient=s.transient,
                                  max_period=s.max_period)
        res = continuation(scenario, param=param, lo=lo, hi=hi, seeds=seeds, engine=engine,
                           options=options, settings=cs)
        starts = [b for br in res.branches for b in br.bifurcations if b.kind == kind]
        if not starts:
            raise ValueError(f"kind {kind}: the continuation in {param} over [{lo:g}, {hi:g}] "
                             f"locates none (it locates: "
                             f"{', '.join(sorted({b.kind for br in res.branches for b in br.bifurcations})) or 'nothing'})")
    starts = sorted(starts, key=lambda b: abs(b.value - at) if at is not None else 0.0)
    out = []
    for bif in list(starts)[:s.max_curves]:
        solver = Solver(kind, scenario.params, param, param2, bif.period, settings=s, maps=maps,
                        lo=b_lo, hi=b_hi)
        first = solver.first(bif)
        if first is None:
            skipped.append({"start": bif.to_dict(), "reason": "the point does not solve at "
                            f"{param2} = {getattr(scenario.params, param2):g}"})
            continue
        out.append(continue_curve(solver, first, lo2=lo2, hi2=hi2, settings=s,
                                  start=bif.to_dict(), progress=progress))
    return CurvesResult(scenario=scenario.name, kind=kind, params=(param, param2),
                        ranges=((lo, hi), (lo2, hi2)), curves=tuple(out),
                        settings={"tol": s.tol, "codim2_tol": s.codim2_tol,
                                  "step": s.step or (hi2 - lo2) / 20.0,
                                  "max_points": s.max_points, "newton_tol": s.orbit.newton_tol,
                                  "rtol": s.orbit.rtol, "time_budget": s.time_budget},
                        engine=engine, wall_time=time.monotonic() - t0, skipped=tuple(skipped))


def curves_summary(res: CurvesResult) -> str:
    """Each curve: its start, range of points, codimension-two points, turns and ends."""
    p1, p2 = res.params
    lines = [f"{res.kind} curves of {res.scenario} in ({p1}, {p2}) on {res.engine}: "
             f"{len(res.curves)} curves, {sum(len(c.points) for c in res.curves)} points, "
             f"{res.wall_time:.1f} s"]
    for i, c in enumerate(res.curves):
        lines.append(f"  curve {i} (period {c.period}, from {p1} = {c.start['value']:.9f}): "
                     f"{len(c.points)} points, {p2} {c.points[0].p2:.6g} -> {c.points[-1].p2:.6g}, "
                     f"{p1} {min(p.p1 for p in c.points):.9f} .. {max(p.p1 for p in c.points):.9f}")
        for pt in c.points:
            lines.append(f"    {p1} = {pt.p1:.10f}  {p2} = {pt.p2:.8f}  "
                         f"{pt.impacts_per_period:g} impacts/T")
        for item in c.codim2 + c.turns:
            lines.append(f"    {item.kind}: ({p1}, {p2}) = ({item.point[0]:.9f}, "
                         f"{item.point[1]:.9f}) ± {item.precision:.1g}  {item.detail}")
        for e in c.ends:
            lines.append(f"    end ({e['direction']}): {e['reason']} at "
                         f"({e['point'][0]:.9f}, {e['point'][1]:.9f})")
    for sk in res.skipped:
        lines.append(f"  skipped start at {sk['start']['value']:.9f}: {sk['reason']}")
    return "\n".join(lines)
