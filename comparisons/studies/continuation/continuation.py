"""Numerical continuation of the periodic orbits of the impacting pendulum (``mbxval continuation``).

Where the bifurcation sweep (:mod:`..sweeps.bifurcation`, Fig. 4) integrates each
parameter value from the previous state and classifies the section, so that
it sees stable attractors only and a transition late or early where the
section converges slowly, continuation follows the periodic orbits
themselves: a period-k orbit is a fixed point of the period map P^k, found by
Newton shooting with the monodromy matrix (variational equations and
Müller's saltation matrices through every impact where the engine has them, else
central differences of restarts: :mod:`.orbits`), and
continued in any non-dimensional parameter by pseudo-arclength
(:mod:`.arclength`), so that a branch goes round a fold and its unstable part
is followed too.  The parameter derivative ∂P^k/∂p is a central difference
(:func:`~mbxval.comparisons.studies.continuation.orbits.param_derivative`).  Along each branch: Floquet
multipliers, stability, impacts per period, the gap margin; between points,
folds, period doublings, Neimark-Sacker points and grazings are detected and
located (:mod:`.located`); at a period doubling the period-2k
branch is started from the doubled orbit along the -1 eigenvector.

Seeds: a scenario's state after a transient (:func:`scenario_seed`) or the
periodic points of a bifurcation sweep (:func:`sweep_seeds`).

Every run goes through the engine protocol (:class:`~mbxval.comparisons.studies.continuation.orbits.PeriodMaps`): an
``engine`` name and its ``options`` (default the reference at DOPRI5, rtol 1e-12),
:meth:`Engine.flow` for the state, :meth:`Engine.tangent` for the monodromy.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from mbxval.reference.params import NONDIM_FIELDS
from mbxval.reference.scenario import Scenario, ScenarioError

from .arclength import Point, Problem
from .located import detect, grazing_end, locate
from .orbits import (
    OrbitSettings,
    PeriodMaps,
    angle_residual,
    period_map,
    probed_settings,
    with_value,
)
from .records import KINDS, Branch, BranchSeed, ContinuationResult

__all__ = ["ContinuationSettings", "continuation", "continue_branch", "scenario_seed",
           "sweep_seeds", "continuation_summary"]


@dataclass(frozen=True)
class ContinuationSettings:
    """The numbers of a continuation (parameter units unless said otherwise).

    orbit: shooting tolerances (:class:`~mbxval.comparisons.studies.continuation.orbits.OrbitSettings`); step: the
    largest parameter change per step (None: a fortieth of the range);
    max_state_step: the largest state change per step (radians, rad per unit
    time); arclength runs in units of these two, and ``first_step``,
    ``min_step`` are arclengths; max_points: points per direction at most;
    corrector_max: corrector iterations at most (a step that needs more is
    halved); locate_tol: the parameter precision of every located
    bifurcation; transient: forcing periods before the Newton shooting of a
    scenario seed; switch_period_doubling: start the period-2k branch at each
    period doubling, up to period ``max_period``; stop_at: kinds of bifurcation after whose
    first located one a direction ends (a study that wants one transition, not the branch);
    noise: the period map's noise ``orbit`` was raised to
    (:func:`~mbxval.comparisons.studies.continuation.orbits.probed_settings`), None until it
    is measured: a continuation on a perturbation tangent measures it at its first seed (at the
    scenario's x0 without one) and shoots and differences at what it allows; 0 runs at
    ``orbit`` as given.
    """

    orbit: OrbitSettings = OrbitSettings()
    step: float | None = None
    max_state_step: float = 0.02
    first_step: float = 0.1
    min_step: float = 1e-6
    max_points: int = 300
    corrector_max: int = 8
    locate_tol: float = 1e-8
    transient: int = 300
    switch_period_doubling: bool = True
    max_period: int = 8
    stop_at: tuple[str, ...] = ()
    noise: float | None = None

    def __post_init__(self):
        if self.step is not None and not (math.isfinite(self.step) and self.step > 0):
            raise ValueError(f"step: must be a positive number, got {self.step!r}")
        for name in ("max_state_step", "first_step", "min_step", "locate_tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")
        for name in ("max_points", "corrector_max", "max_period"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: must be at least 1, got {getattr(self, name)!r}")
        for kind in self.stop_at:
            if kind not in KINDS:
                raise ValueError(f"stop_at: unknown kind {kind!r} (known: {', '.join(KINDS)})")
        if int(self.transient) < 0:
            raise ValueError(f"transient: must be at least 0, got {self.transient!r}")
        if self.noise is not None and not (isinstance(self.noise, (int, float))
                                           and math.isfinite(self.noise) and self.noise >= 0):
            raise ValueError(f"noise: must be None or a finite non-negative number, "
                             f"got {self.noise!r}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["parameter_derivative"] = (f"central difference, step {self.orbit.fd_step:g}")
        d["integrator"] = f"dopri5, rtol {self.orbit.rtol:g}, atol {0.1 * self.orbit.rtol:g}"
        return d


# ---------------------------------------------------------------- seeds ----

def _check_param(scenario: Scenario, param: str) -> None:
    if param not in NONDIM_FIELDS:
        raise ValueError(f"param {param!r}: not a non-dimensional parameter "
                         f"(one of {', '.join(NONDIM_FIELDS)})")
    if scenario.units != "nondimensional":
        raise ScenarioError(f"param {param}: scenario {scenario.name!r} is physical; "
                            "continuation changes non-dimensional parameters, use a "
                            "[nondimensional] scenario")


def scenario_seed(scenario: Scenario, *, param: str = "q1", x0=None, label: str | None = None,
                  period: int | None = None, transient: int = 300,
                  settings: OrbitSettings | None = None, max_period: int = 8,
                  engine: str = "reference", options: dict | None = None,
                  maps: PeriodMaps | None = None) -> BranchSeed:
    """A seed from a scenario's state (default its x0) after ``transient`` forcing periods.

    period: of the orbit in forcing periods (None: the smallest k <= max_period
    whose return |P^k(x) - x| after the transient is within a factor 10 of the
    smallest return; Newton shooting then converges it).  engine, options: what runs
    it (:class:`~mbxval.comparisons.studies.continuation.orbits.PeriodMaps`; or ``maps`` itself).
    """
    _check_param(scenario, param)
    settings = settings or OrbitSettings()
    maps = maps or PeriodMaps(scenario, engine, options)
    params = scenario.params
    eng = maps.at(params, settings)
    T = eng.scenario.period
    x = np.asarray(scenario.x0 if x0 is None else x0, float)
    if transient:
        flow = eng.flow(x, 0.0)
        flow.advance(int(transient) * T)
        x = np.asarray(flow.x, float)
    if period is None:
        flow = eng.flow(x, 0.0)
        res = []
        for j in range(1, int(max_period) + 1):
            flow.advance(j * T)
            res.append(float(np.abs(angle_residual(flow.x, x)).max()))
        # the smallest k whose return is as close as the best one (within 10x): a slowly
        # converging period-1 orbit (a complex pair near the unit circle) also returns
        # nearly after a few turns of its pair
        period = next(j + 1 for j, r in enumerate(res) if r <= 10.0 * min(res))
    return BranchSeed(label=label or scenario.name, value=float(getattr(params, param)),
                      state=tuple(float(v) for v in x), period=int(period), origin="scenario")


def sweep_seeds(sweep, *, lo: float | None = None, hi: float | None = None) -> list[BranchSeed]:
    """Seeds from the periodic points of a bifurcation sweep (a ``BifurcationResult`` or its JSON).

    Along each sweep branch (in sweep order), each run of consecutive periodic
    points with one period and one impact rate gives one seed: its middle
    point's final state (on the section phase) and period.  Runs outside
    [lo, hi] are skipped.
    """
    d = sweep.to_dict() if hasattr(sweep, "to_dict") else dict(sweep)
    by: dict[str, list] = {}
    for p in d.get("points", []):
        if p.get("status", "ok") == "ok":
            by.setdefault(p["branch"], []).append(p)
    out = []
    for name, ps in sorted(by.items()):
        ps.sort(key=lambda p: p["index"])
        runs, cur = [], []
        for p in ps:
            key = (p.get("period"), round(float(p.get("impacts_per_period") or 0.0), 3))
            if p.get("kind") == "periodic" and p.get("period") and (
                    not cur or cur[0][0] == key):
                cur.append((key, p))
            else:
                if cur:
                    runs.append(cur)
                cur = [(key, p)] if p.get("kind") == "periodic" and p.get("period") else []
        if cur:
            runs.append(cur)
        for run in runs:
            key, p = run[len(run) // 2]
            v = float(p["value"])
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                continue
            out.append(BranchSeed(
                label=f"sweep {name} period-{key[0]} ({key[1]:g} impacts/T) at {v:.6g}",
                value=v, state=tuple(float(c) for c in p["carry"]), period=int(key[0]),
                origin="sweep"))
    return out


# ------------------------------------------------------------- branches ----

def _z(prob: Problem, pt: Point) -> np.ndarray:
    return np.r_[pt.x / prob.a, pt.p / prob.b]


def _follow(prob: Problem, start: Point, lo: float, hi: float, s: ContinuationSettings,
            sign: float) -> tuple[list[Point], list, dict]:
    """Walk from ``start`` along start.tau until the branch leaves [lo, hi] (arclength sign ``sign``).

    A start outside [lo, hi] walks towards the range unrecorded (and stops if
    the branch moves away from it); a step that crosses an end of the range is
    replaced by the orbit at that end.
    """
    pts, bifs = [], []
    a, ds = start, s.first_step
    if (a.tau[6] < 0 and a.p <= lo) or (a.tau[6] > 0 and a.p >= hi):
        if lo <= a.p <= hi:
            return pts, bifs, {"reason": "at the end of the range", "value": a.p}

    def outside(v):
        return max(lo - v, 0.0, v - hi)

    failed_at = None   # the first arclength that failed from a
    steps = 0
    while len(pts) < s.max_points and steps < 4 * s.max_points:
        steps += 1
        b = prob.corrector(_z(prob, a) + ds * a.tau, a.tau, jacobian=a.jacobian)
        bad = b is None or abs(b.p - a.p) > 1.5 * prob.b \
            or np.abs(angle_residual(b.x, a.x)).max() > 1.5 * prob.a \
            or (a.tau @ b.tau < 0.8 and ds > 8 * s.min_step)
        if bad:
            failed_at = ds if failed_at is None else failed_at
            ds *= 0.5
            if ds >= s.min_step:
                continue
            bif = grazing_end(prob, a, failed_at, tol=s.locate_tol,
                              before=tuple(([start] + pts)[-3:-1]))
            if bif is None:
                return pts, bifs, {"reason": "corrector failed", "value": a.p}
            bifs.append(dataclasses.replace(bif, s=a.s + sign * (bif.s - a.s)))
            if bif.kind in s.stop_at:
                return pts, bifs, {"reason": f"stopped at the first {bif.kind}",
                                   "value": bif.value}
            across = _across_grazing(prob, a, bif, s)
            if across is None:
                return pts, bifs, {"reason": "grazing: no orbit continues the branch",
                                   "value": bif.value}
            across.s = a.s + sign * float(a.tau @ (_z(prob, across) - _z(prob, a)))
            b = across
        crossed = failed_at is not None and ds < s.min_step   # over a grazing just located
        failed_at = None
        b.s = a.s + sign * float(a.tau @ (_z(prob, b) - _z(prob, a)))
        if outside(a.p) > 0.0:   # walking towards the range
            if outside(b.p) > outside(a.p):
                return pts, bifs, {"reason": "outside the range, moving away", "value": b.p}
            if outside(b.p) > 0.0:
                a = b
                continue
            bound = hi if a.p > hi else lo
            w = (bound - a.p) / (b.p - a.p)
            e = prob.at_value(a.x + w * (b.x - a.x), bound, tau_prev=a.tau)
            if e is None:
                return pts, bifs, {"reason": "corrector failed entering the range",
                                   "value": b.p}
            e.s = a.s + sign * float(a.tau @ (_z(prob, e) - _z(prob, a)))
            pts.append(e)
            a = e
            continue
        out = b.p < lo or b.p > hi
        if out:
            bound = lo if b.p < lo else hi
            w = (bound - a.p) / (b.p - a.p)
            e = prob.at_value(a.x + w * (b.x - a.x), bound, tau_prev=a.tau)
            if e is None:
                return pts, bifs, {"reason": "left the range", "value": a.p}
            e.s = a.s + sign * float(a.tau @ (_z(prob, e) - _z(prob, a)))
            b = e
        for kind, detail, side in ([] if crossed else detect(a, b)):
            bif = locate(prob, a, b, kind, detail, side, tol=s.locate_tol)
            if bif is not None:
                bifs.append(dataclasses.replace(bif, s=a.s + sign * (bif.s - a.s)))
        pts.append(b)
        if out:
            return pts, bifs, {"reason": "left the range", "value": b.p}
        hit = next((f for f in bifs if f.kind in s.stop_at), None)
        if hit is not None:
            return pts, bifs, {"reason": f"stopped at the first {hit.kind}", "value": b.p}
        a = b
        if crossed:
            ds = s.first_step
        else:
            ds = min(1.0, ds * 1.5) if b.iterations <= 3 else ds if b.iterations <= 5 else ds / 1.5
    return pts, bifs, {"reason": "max points", "value": a.p}


def _across_grazing(prob: Problem, a: Point, bif, s: ContinuationSettings) -> Point | None:
    """The orbit just beyond a grazing that ends the corrector's reach, if Newton finds one.

    Natural-parameter Newton shooting from the grazing orbit at parameter
    values 10 tol, 1e-6 and 1e-5 beyond the grazing; accepted when it has a
    different number of impacts than a.
    """
    lo, far = bif.bracket
    direction = 1.0 if far > lo else -1.0
    x0 = np.asarray(bif.state, float)
    for d in (10.0 * s.locate_tol, 1e-6, 1e-5):
        pt = prob.at_value(x0, bif.value + direction * d, tau_prev=a.tau)
        if pt is not None and pt.impacts != a.impacts:
            return pt
    return None


def continue_branch(prob: Problem, start: Point, *, lo: float, hi: float,
                    settings: ContinuationSettings, directions=("down", "up")):
    """Points (ordered by arclength), bifurcations and ends of the branch through ``start``."""
    pts_all, bifs_all, ends = ([start] if lo <= start.p <= hi else []), [], []
    base = start.tau.copy()
    for d in directions:
        # 'forward': along start.tau as it is (a switched branch leaving its period doubling)
        want = {"down": -1.0, "up": 1.0, "forward": 0.0}[d]
        t0 = -base if base[6] * want < 0 or (base[6] == 0 and want < 0) else base
        st = dataclasses.replace(start, tau=t0.copy())
        sign = -1.0 if d == "down" else 1.0
        pts, bifs, end = _follow(prob, st, lo, hi, settings, sign)
        pts_all += pts
        bifs_all += bifs
        ends.append({"direction": d, **end})
    pts_all.sort(key=lambda p: p.s)
    bifs_all.sort(key=lambda b: b.s)
    return pts_all, bifs_all, ends


def _on_branch(branch_pts: list[Point], k: int, value: float, x: np.ndarray,
               tol: float = 1e-3) -> bool:
    """Whether the period-k orbit through x at ``value`` lies on a branch (interpolated)."""
    for p, q in zip(branch_pts, branch_pts[1:]):
        if not (min(p.p, q.p) <= value <= max(p.p, q.p)) or p.p == q.p:
            continue
        w = (value - p.p) / (q.p - p.p)
        sec_p = np.asarray(p.measures.section)
        sec_q = np.asarray(q.measures.section)
        sec = sec_p + w * (sec_q - sec_p)
        for row in sec:
            if np.abs(angle_residual(row, x)).max() < tol:
                return True
    return False


def _mirror(prob: Problem, pt: Point) -> np.ndarray:
    """The section state of the mirror orbit: -x(T/2) (the equations, the forcing q1 cos ω1 t
    and the wall are invariant under ψ -> -ψ, t -> t + T/2, so this maps orbits to orbits)."""
    eng = prob.maps.at(with_value(prob.params, prob.param, pt.p), prob.settings)
    flow = eng.flow(pt.x, 0.0)
    flow.advance(0.5 * eng.scenario.period)
    return -np.asarray(flow.x, float)


def _minimal_period(prob: Problem, pt: Point) -> int:
    """The smallest divisor d of k with P^d(x) = x (to 1000 times the Newton tolerance)."""
    params = with_value(prob.params, prob.param, pt.p)
    for d in range(1, prob.k):
        if prob.k % d == 0:
            ev = period_map(params, pt.x, d, prob.settings, variational=False, maps=prob.maps)
            if np.abs(ev.residual).max() < 1e3 * prob.settings.newton_tol:
                return d
    return prob.k


def _start_point(prob: Problem, seed: BranchSeed) -> Point | None:
    pt = prob.at_value(np.asarray(seed.state, float), seed.value)
    if pt is not None:
        pt.s = 0.0
    return pt


def _switch(prob: Problem, bif, s: ContinuationSettings) -> tuple[Problem, Point] | None:
    """The first point of the period-2k branch born at a located period doubling.

    At the doubled orbit z* the branch of P^{2k} fixed points is tangent to the
    -1 eigenvector v with no parameter change (a pitchfork of P^{2k}); the
    predictor z* + ds (v, 0) is corrected on the hyperplane normal to (v, 0),
    with growing ds until the converged orbit is not the period-k one.
    """
    k2 = 2 * prob.k
    prob2 = Problem(prob.params, prob.param, k2, settings=prob.settings, step=prob.b,
                    max_state_step=prob.a, corrector_max=prob.corrector_max, maps=prob.maps)
    x0, p0 = np.asarray(bif.state, float), bif.value
    v = np.asarray(bif.eigenvector, float)
    tau0 = np.r_[v / prob2.a, 0.0]
    tau0 /= np.linalg.norm(tau0)
    z0 = np.r_[x0 / prob2.a, p0 / prob2.b]
    ds = 0.05
    for _ in range(6):
        pt = prob2.corrector(z0 + ds * tau0, tau0)
        if pt is not None:
            params = with_value(prob.params, prob.param, pt.p)
            half = period_map(params, pt.x, prob.k, prob.settings, variational=False,
                              maps=prob.maps)
            if np.abs(half.residual).max() > 1e3 * prob.settings.newton_tol:
                if pt.tau @ tau0 < 0:
                    pt.tau = -pt.tau
                pt.s = 0.0
                return prob2, pt
        ds *= 2.0
    return None


def continuation(scenario: Scenario, *, param: str = "q1", lo: float, hi: float, seeds=(),
                 directions=("down", "up"), engine: str = "reference",
                 options: dict | None = None,
                 settings: ContinuationSettings | None = None) -> ContinuationResult:
    """Continue the periodic orbits through ``seeds`` in ``param`` over [lo, hi].

    seeds: :class:`BranchSeed` records (default: :func:`scenario_seed` of the
    scenario), each continued in ``directions`` from its own parameter value
    (which need not lie in [lo, hi]: a seed outside is first continued into
    it only if its branch reaches it); the scenario gives every other
    parameter.  A seed whose orbit lies on a branch already continued, or is
    the mirror image of one (:func:`_mirror`), is skipped, as is one whose
    shooting fails.  Period-doubled branches are
    added after their parent (``settings.switch_period_doubling``).

    engine, options: the engine every period map runs on (:class:`~mbxval.comparisons.studies.continuation.orbits.PeriodMaps`:
    ``make_engine(engine, scenario at the map's parameters, **options)``, run options
    DOPRI5 at ``settings.orbit.rtol``); its monodromy is its variational tangent where it
    declares one (the reference), else its perturbation tangent
    (``settings.orbit.tangent_eps``, ``tangent_scheme``).  An engine that offers neither
    is refused (ValueError) before any run.  On a perturbation tangent the maps' noise is
    measured first (``settings.noise``) and every shooting runs at what it allows.
    """
    settings = settings or ContinuationSettings()
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        raise ValueError(f"lo, hi: need finite lo < hi, got {lo}, {hi}")
    _check_param(scenario, param)
    for d in directions:
        if d not in ("up", "down"):
            raise ValueError(f"directions: expected up and/or down, got {d!r}")
    options = dict(options or {})
    maps = PeriodMaps(scenario, engine, options)
    method = maps.tangent_method(scenario.params, settings.orbit)
    caps = maps.at(scenario.params, settings.orbit).capabilities
    if method is None or method not in caps.spectra or (method == "perturbation"
                                                        and not caps.restart):
        raise ValueError(f"engine {engine}: offers no {method or 'tangent'} map "
                         f"(spectra: {', '.join(caps.spectra) or 'none'}; restart: "
                         f"{caps.restart}), which the shooting needs for its monodromy matrix")
    step = settings.step or (hi - lo) / 40.0
    t_start = time.perf_counter()
    seeds = list(seeds)
    if method == "perturbation" and settings.noise is None:
        first = seeds[0] if seeds else None
        orbit, noise = probed_settings(
            settings.orbit, with_value(scenario.params, param, first.value) if first
            else scenario.params, first.state if first else scenario.x0,
            first.period if first else 1, maps=maps)
        settings = dataclasses.replace(settings, orbit=orbit, noise=noise)
    seeds = seeds or [scenario_seed(scenario, param=param, transient=settings.transient,
                                          settings=settings.orbit,
                                          max_period=settings.max_period, maps=maps)]
    branches, skipped, done = [], [], []   # done: (k, points) of continued branches
    queue = [(seed, None, None) for seed in seeds]
    n = 0
    while queue:
        seed, prob, start = queue.pop(0)
        if prob is None:
            params = with_value(scenario.params, param, seed.value)
            prob = Problem(params, param, seed.period, settings=settings.orbit, step=step,
                           max_state_step=settings.max_state_step,
                           corrector_max=settings.corrector_max, maps=maps)
            start = _start_point(prob, seed)
            if start is None:
                skipped.append({"seed": seed.to_dict(), "reason": "Newton shooting did not "
                                f"converge at {param} = {seed.value:g}"})
                continue
            d = _minimal_period(prob, start)
            if d < prob.k:   # e.g. a slowly converging period-1 orbit a sweep called period 6
                prob = Problem(params, param, d, settings=settings.orbit, step=step,
                               max_state_step=settings.max_state_step,
                               corrector_max=settings.corrector_max, maps=maps)
                start = _start_point(prob, dataclasses.replace(seed, state=tuple(start.x)))
                seed = dataclasses.replace(seed, period=d)
                if start is None:
                    skipped.append({"seed": seed.to_dict(), "reason": "Newton shooting did not "
                                    f"converge at period {d}"})
                    continue
            dup = next((i for i, (k, pts) in enumerate(done) if k == prob.k
                        and _on_branch(pts, k, start.p, start.x)), None)
            if dup is not None:
                skipped.append({"seed": seed.to_dict(),
                                "reason": f"on branch {branches[dup].name}"})
                continue
            image = _mirror(prob, start)
            dup = next((i for i, (k, pts) in enumerate(done) if k == prob.k
                        and _on_branch(pts, k, start.p, image)), None)
            if dup is not None:
                skipped.append({"seed": seed.to_dict(),
                                "reason": f"mirror image of branch {branches[dup].name} "
                                "(psi -> -psi half a period later: the same bifurcations)"})
                continue
            name = f"b{n}"
            n += 1
            dirs = directions
        else:
            name = seed.label.split(" ")[0]
            dirs = ("forward",)  # along the tangent it was started with
        pts, bifs, ends = continue_branch(prob, start, lo=lo, hi=hi, settings=settings,
                                          directions=dirs)
        done.append((prob.k, pts))
        branches.append(Branch(name=name, seed=seed, period=prob.k,
                               points=tuple(prob.record(p) for p in pts),
                               bifurcations=tuple(bifs), ends=tuple(ends)))
        if settings.switch_period_doubling:
            j = 0
            for bif in bifs:
                if bif.kind != "period-doubling" or 2 * prob.k > settings.max_period \
                        or not lo <= bif.value <= hi:
                    continue
                sw = _switch(prob, bif, settings)
                if sw is None:
                    continue
                child = BranchSeed(label=f"{name}.pd{j} from the period doubling of {name} at "
                                   f"{param} = {bif.value:.8f}", value=bif.value,
                                   state=bif.state, period=2 * prob.k,
                                   origin="period-doubling", parent=name)
                j += 1
                queue.insert(0, (child, sw[0], sw[1]))
    run = maps.describe(scenario.params, settings.orbit)
    return ContinuationResult(param=param, lo=lo, hi=hi, scenario=scenario.name,
                              branches=tuple(branches), settings=settings.to_dict() | {
                                  "step": step, "directions": list(directions),
                                  "integrator": run["integrator"], "tangent": run["tangent"]},
                              skipped=tuple(skipped), wall_time=time.perf_counter() - t_start,
                              engine=engine, options=options)


def continuation_summary(res: ContinuationResult, figures=()) -> str:
    """Branches (seed, points, stability and impact runs), located bifurcations, ends."""
    tangent = res.settings.get("tangent") or {}
    how = ", ".join(v for v in (res.settings.get("integrator"), tangent.get("method") and (
        f"{tangent['method']} tangent" + (f" (eps {tangent['eps']:g}, {tangent['scheme']})"
                                          if "eps" in tangent else ""))) if v)
    if res.settings.get("noise") is not None:
        how += (f"; map noise {res.settings['noise']:.2g}, Newton's tolerance "
                f"{res.settings['orbit']['newton_tol']:.2g}")
    lines = [f"continuation of {res.scenario} in {res.param} over [{res.lo:g}, {res.hi:g}] on "
             f"{res.engine}" + (f" ({how})" if how else "") + ": "
             f"{len(res.branches)} branches, {sum(len(b.points) for b in res.branches)} orbits, "
             f"{res.wall_time:.1f} s"]
    for b in res.branches:
        vals = [p.value for p in b.points]
        lines.append(f"  {b.name} (period {b.period}, seed {b.seed.label} at {b.seed.value:g}): "
                     f"{len(b.points)} orbits on [{min(vals):.7f}, {max(vals):.7f}]")
        runs, cur = [], None
        for p in b.points:
            sig = (p.stable, p.impacts_per_period)
            if cur is None or cur[0] != sig:
                cur = [sig, p.value, p.value]
                runs.append(cur)
            cur[2] = p.value
        for (stable, ipp), v0, v1 in runs:
            lines.append(f"    {'stable  ' if stable else 'unstable'} {ipp:g} impacts/T  "
                         f"{res.param} {v0:.7f} -> {v1:.7f}")
        for f in b.bifurcations:
            mu = ", ".join(f"{abs(m):.6f}" for m in f.multipliers[:3])
            crit = "" if f.critical is None else f" critical μ = {f.critical.real:+.6f}" + (
                f"{f.critical.imag:+.6f}i" if abs(f.critical.imag) > 1e-12 else "")
            lines.append(f"    {f.kind:<15} {res.param} = {f.value:.9f} (± {f.precision:.1g})"
                         f"{crit}; |μ| = {mu}, ...; {f.detail}")
        for e in b.ends:
            lines.append(f"    end ({e['direction']}): {e['reason']} at {e['value']:.9f}")
    for s in res.skipped:
        lines.append(f"  skipped seed {s['seed']['label']}: {s['reason']}")
    for f in figures:
        lines.append(f"wrote {f}")
    return "\n".join(lines)
