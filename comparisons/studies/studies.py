"""The paper's studies (Section 5): Poincaré sections, bifurcation diagrams, basins, Fig. 8.

Every study runs on any engine through the engine protocol
(:func:`mbxval.engines.make_engine`, :meth:`Engine.simulate`); the reference
engine is the default for speed.  Time is non-dimensional (t = α1 τ, Eq. 16),
the forcing period is T = 2π/ω1 (Eq. 8) and the Poincaré section is the
stroboscopic one, x(t0 + kT), k = 0, 1, ... (phase ω1 t = 0 mod 2π).

Attractor identification (:func:`classify_section`, :func:`basin_cell`), the
same for the bifurcation diagram and the basins:

1. *Period detection on the section* (:func:`detect_period`).  The
   trajectory has period p (in forcing periods) if the last ``repeats`` cycles
   repeat, |x_k - x_{k-p}| < ``tol`` (max-norm, angles compared modulo 2π),
   or if the p-th return map, fitted as an affine map to the last
   ``fit_points`` returns of each phase, contracts (multipliers inside
   ``max_multiplier``) to a fixed point within ``linear_radius`` whose
   position is certain to ``max_residual`` (:func:`linear_fixed_point`): this
   extrapolation recognises weakly stable orbits long before they converge
   (the blue orbit at q1 = 0.7885 spirals in by 0.7 % per period).  The
   smallest such p <= ``max_period`` is taken.
2. *Impact rate*: impacts (and persistent-contact phases) per forcing
   period over the analysed window; a periodic attractor has an integer
   number of impacts per cycle.
3. *Largest exponents, when needed*: a trajectory with no period is
   non-periodic; if exponents are computed (variational spectrum of the
   engine, the two largest of the six non-trivial ones, nats per unit time) it
   is ``quasi-periodic`` (λ1 < ``chaos_eps``), ``chaotic`` (λ1 >= eps > λ2) or
   ``hyperchaotic`` (λ2 >= eps); otherwise plain ``non-periodic``.

Early stopping: a basin cell is checked every ``chunk`` periods from
``min_periods`` on and stops when two checks in a row find the same cycle
(a passage near a saddle can look periodic for a while); from
``settle_periods`` on it stops as non-periodic when no return distance of
any period trends down (:func:`settled_nonperiodic`); at ``max_periods`` it is
non-periodic anyway.  A bifurcation point stops sampling likewise once its
cycle is confirmed.  Cells are merged into attractors by
:func:`merge_attractors` (periodic: same period, same impacts per cycle,
cycles equal up to a cyclic shift within ``match_tol`` plus their
uncertainties; non-periodic: both impact-free or both impacting with impact
rates within 20 % + 0.05 per period), in grid order, so the labels do not
depend on the order in which parallel workers finish.  An initial state that
penetrates the wall (some h_i < 0, Eq. 36) is labelled :data:`INFEASIBLE`
and not run; a run that fails is :data:`FAILED`.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from mbxval.reference.params import NONDIM_FIELDS
from mbxval.reference.scenario import Scenario, ScenarioError

from ..runs import sweep as _sweep

__all__ = [
    "INFEASIBLE", "FAILED", "OBSERVABLES", "STATE_NAMES", "ClassifySettings", "SectionRun",
    "wrap_angles", "state_distance", "observable", "gaps", "sample_section", "detect_period",
    "classify_section", "exponents", "run_section", "bifurcation", "bifurcation_point",
    "find_transitions", "find_windows", "refine_transitions", "discover_seeds",
    "settled_nonperiodic", "bifurcation_summary", "basins_summary", "PAPER_TRANSITIONS",
    "PAPER_WINDOWS",
    "linear_fixed_point", "poincare", "basins", "basin_cell",
    "merge_attractors", "exponent_vs_step", "engine_runs", "tasks_run", "make_study_engine",
]

#: label of an initial state that penetrates the wall (Eq. 36)
INFEASIBLE = -1
#: label of a cell whose run failed (engine error, impact accumulation, ...)
FAILED = -2
STATE_NAMES = ("psi1", "psi2", "psi3", "dpsi1", "dpsi2", "dpsi3")
OBSERVABLES = STATE_NAMES + ("yO2", "yO3", "yO4", "xO4")


# ------------------------------------------------------------- engines ----

_ENGINES: dict = {}
_RUNS = {"simulate": 0, "tasks": 0}


def engine_runs() -> int:
    """How many engine runs (``simulate`` calls and flow spans) the studies made in this process."""
    return _RUNS["simulate"]


def tasks_run() -> int:
    """How many sweep tasks (bifurcation points, basin cells) ran in this process."""
    return _RUNS["tasks"]


def make_study_engine(engine: str, scenario: Scenario, options: dict | None = None):
    """The engine for ``scenario``, cached per process (workers reuse it across points)."""
    from mbxval.engines import make_engine

    options = dict(options or {})
    # everything an engine is built from (with_run/with_params change the fields, not only data)
    key = (engine, json.dumps(scenario.data, sort_keys=True, default=str),
           repr(scenario.params), repr(scenario.run), json.dumps(options, sort_keys=True,
                                                                  default=str))
    eng = _ENGINES.get(key)
    if eng is None:
        if len(_ENGINES) > 64:
            _ENGINES.clear()
        eng = _ENGINES[key] = make_engine(engine, scenario, **options)
    return eng


def _with_param(scenario: Scenario, param: str, value: float) -> Scenario:
    if param not in NONDIM_FIELDS:
        raise ValueError(f"--param {param!r}: not a non-dimensional parameter "
                         f"(one of {', '.join(NONDIM_FIELDS)})")
    if scenario.units != "nondimensional":
        raise ScenarioError(f"--param {param}: scenario {scenario.name!r} is physical; sweeps "
                            "change non-dimensional parameters, use a [nondimensional] scenario")
    return scenario.with_params(**{param: float(value)})


# ------------------------------------------------------------- helpers ----

def wrap_angles(x: np.ndarray) -> np.ndarray:
    """States with ψ1..ψ3 wrapped into (-π, π]; shape (..., 6) kept."""
    x = np.array(x, dtype=float, copy=True)
    x[..., :3] = -np.remainder(-x[..., :3] + math.pi, 2 * math.pi) + math.pi
    return x


def state_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Max-norm distance of states, angles compared modulo 2π; shapes broadcast over (..., 6)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    d[..., :3] = np.remainder(d[..., :3] + math.pi, 2 * math.pi) - math.pi
    return np.abs(d).max(axis=-1)


def gaps(params, x: np.ndarray) -> np.ndarray:
    """Gaps h_i = η - depth of O2, O3, O4 (Eq. 36) for states (..., 6) -> (..., 3)."""
    x = np.asarray(x, float)
    lam = np.array([1.0, params.lambda2, params.lambda3])
    depth = np.cumsum(lam * np.cos(x[..., :3]), axis=-1)
    return params.eta - depth


def observable(name: str, x: np.ndarray, params) -> np.ndarray:
    """An observable of states (..., 6): a state component, or yO2/yO3/yO4/xO4 in units of l1.

    y_O4 (Fig. 4's axis) = -(cos ψ1 + λ2 cos ψ2 + λ3 cos ψ3), the tip's height
    relative to O1 (world y up).
    """
    x = np.asarray(x, float)
    if name in STATE_NAMES:
        v = x[..., STATE_NAMES.index(name)]
        return wrap_angles(x)[..., STATE_NAMES.index(name)] if name.startswith("psi") else v
    lam = np.array([1.0, params.lambda2, params.lambda3])
    if name in ("yO2", "yO3", "yO4"):  # O_{i+1} is the end of rod i
        return -np.cumsum(lam * np.cos(x[..., :3]), axis=-1)[..., int(name[2]) - 2]
    if name == "xO4":
        return np.sum(lam * np.sin(x[..., :3]), axis=-1)
    raise ValueError(f"--observable {name!r}: unknown (known: {', '.join(OBSERVABLES)})")


# ------------------------------------------------------------ sections ----

@dataclass
class SectionRun:
    """A stroboscopic run: section points after the transient and the impacts among them.

    section: x(t0 + kT) for the sampled periods, shape (n, 6);
    impacts: impacts (plus persistent-contact phases) in the sampled window;
    x_final, t_final: where the run ended; periods: sampled periods (n - 1 intervals
    when the first sample is the transient's end).
    """

    section: np.ndarray
    impacts: int
    periods: int
    x_final: np.ndarray
    t_final: float
    ok: bool = True
    message: str = ""
    wall_time: float = 0.0

    @property
    def impacts_per_period(self) -> float:
        return self.impacts / self.periods if self.periods else 0.0


def _simulate(engine, x0, t0, t1, dt_out):
    _RUNS["simulate"] += 1
    return engine.simulate(x0=x0, t0=t0, t_end=t1, dt_out=dt_out)


class _Runner:
    """One trajectory advanced span by span.

    The engine's own persistent integrator (``engine.flow(x0, t0)``, the
    reference engine's :class:`~mbxval.reference.driver.flow.Flow`, which keeps
    the contact mode between spans) where it has one; otherwise restarts of
    :meth:`Engine.simulate` from the last state.  ``advance(t1, t_out)``
    returns an object with ``t``, ``x`` (samples at ``t_out``), ``impacts``,
    ``contacts``, ``status``, ``message``.
    """

    def __init__(self, engine, x0, t0):
        self.engine = engine
        self.flow = engine.flow(np.asarray(x0, float), float(t0))

    def advance(self, t1, t_out):
        _RUNS["simulate"] += 1
        return self.flow.advance(t1, t_out=t_out)


def sample_section(engine, x0, *, t0: float = 0.0, transient_periods: int = 100,
                   periods: int = 100) -> SectionRun:
    """Run ``transient_periods`` forcing periods, then sample ``periods`` more on the section.

    Uses one ``simulate`` with ``dt_out = T`` (the engine samples at the section
    times exactly).  ``t0`` should be a multiple of T for the section phase to
    be ω1 t = 0.  Returns ``periods + 1`` section points (the transient's end
    and one per sampled period).
    """
    T = engine.scenario.period
    start = time.perf_counter()
    res = _simulate(engine, np.asarray(x0, float), t0, t0 + (transient_periods + periods) * T, T)
    ts = t0 + transient_periods * T
    keep = res.t >= ts - 1e-9 * max(1.0, abs(ts))
    n_imp = sum(1 for i in res.impacts if i.t > ts) + sum(1 for c in res.contacts if c.t_start > ts)
    ok = res.status.ok
    sec = res.x[keep]
    return SectionRun(section=sec, impacts=n_imp, periods=max(len(sec) - 1, 0),
                      x_final=np.asarray(res.x_final, float), t_final=float(res.t_final), ok=ok,
                      message="" if ok else (res.message or res.status.message),
                      wall_time=time.perf_counter() - start)


def run_section(engine, x0, *, transient_periods: int, periods: int,
                settings: "ClassifySettings | None" = None, early_stop: bool = True,
                chunk: int = 20, min_samples: int = 40) -> SectionRun:
    """Like :func:`sample_section`, but span by span, stopping early on a periodic attractor.

    After ``transient_periods`` the section is sampled in spans of ``chunk``
    periods; with ``early_stop``, from ``min_samples`` samples on, sampling
    ends once two checks in a row find the same cycle (:func:`detect_period`),
    since more samples of a periodic orbit add nothing.  Starts at t = 0 (the
    section phase).  Returns up to ``periods + 1`` section points.
    """
    settings = settings or ClassifySettings()
    T = engine.scenario.period
    start = time.perf_counter()
    runner = _Runner(engine, x0, 0.0)
    x = np.asarray(x0, float)
    k = 0

    def fail(msg, sec):
        return SectionRun(section=np.array(sec).reshape(-1, 6), impacts=0, periods=0,
                          x_final=x, t_final=k * T, ok=False, message=msg,
                          wall_time=time.perf_counter() - start)

    if transient_periods > 0:
        span = runner.advance(transient_periods * T, np.array([transient_periods * T]))
        if not span.status.ok:
            return fail(span.message or span.status.message, [])
        x, k = np.asarray(span.x[-1], float), transient_periods
    sec = [x]
    impacts = 0
    prev = None
    while len(sec) - 1 < periods:
        m = min(chunk, periods - (len(sec) - 1))
        span = runner.advance((k + m) * T, T * np.arange(k + 1, k + m + 1))
        if not span.status.ok:
            return fail(span.message or span.status.message, sec)
        sec.extend(span.x)
        impacts += len(span.impacts) + len(span.contacts)
        x, k = np.asarray(span.x[-1], float), k + m
        if early_stop and len(sec) >= min_samples and len(sec) - 1 < periods:
            p, _, resid, cyc = detect_period(np.array(sec), settings)
            cand = None if p is None else (p, cyc, resid)
            if (cand is not None and prev is not None and prev[0] == p
                    and _cycle_distance(prev[1], cyc) < settings.match_tol + prev[2] + resid):
                break
            prev = cand
    return SectionRun(section=np.array(sec), impacts=impacts, periods=len(sec) - 1, x_final=x,
                      t_final=k * T, ok=True, wall_time=time.perf_counter() - start)


# ------------------------------------------------------- classification ----

@dataclass(frozen=True)
class ClassifySettings:
    """Tolerances of the attractor identification (see the module docstring).

    tol: period detection of converged cycles; fit_points, fit_tol,
    max_multiplier, linear_radius, max_residual: the linearised-return-map test
    of :func:`detect_period` (an extrapolated cycle must be certain to
    ``max_residual``); loose_tol, window: :func:`settled_nonperiodic`;
    max_period: longest period looked for (forcing periods); repeats: cycles
    that must repeat; match_tol: merging cycles of different runs; chaos_eps:
    exponent threshold (nats per unit time); jump_tol: section distance that
    marks a jump between attractors.
    """

    tol: float = 1e-6
    fit_points: int = 20
    fit_tol: float = 1e-2
    max_multiplier: float = 0.999
    linear_radius: float = 0.15
    max_residual: float = 0.01
    loose_tol: float = 5e-2
    window: int = 60
    max_period: int = 16
    repeats: int = 3
    match_tol: float = 0.1
    chaos_eps: float = 0.005
    jump_tol: float = 0.1

    def to_dict(self):
        return dataclasses.asdict(self)


def _quarters(d: np.ndarray) -> np.ndarray:
    n = len(d) // 4
    return d[len(d) - 4 * n:].reshape(4, n).max(axis=1)


def _wrapped_diff(a, b):
    d = np.asarray(a, float) - np.asarray(b, float)
    d[..., :3] = np.remainder(d[..., :3] + math.pi, 2 * math.pi) - math.pi
    return d


def linear_fixed_point(points: np.ndarray, settings: ClassifySettings = ClassifySettings()):
    """Fixed point of the return map fitted to iterates ``points`` (J, 6), chronological.

    Fits the affine map u_{j+1} = A u_j + b (least squares, coordinates
    relative to the last point, angles modulo 2π) and accepts it when it
    explains every step to ``fit_tol`` of the step size, its multipliers
    (eigenvalues of A) are inside ``max_multiplier`` and the fixed point
    u* = (I - A)^-1 b lies within ``linear_radius`` of the last point.
    Returns ``(x_star (6,), error_bound, multipliers)`` or ``None``; the bound
    is fit residual / (1 - |multiplier|max), the distance a contraction at
    that rate can still carry the estimate.
    """
    y = np.asarray(points, float)
    u = _wrapped_diff(y, y[-1])
    X = np.hstack([u[:-1], np.ones((len(u) - 1, 1))])
    Y = u[1:]
    coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
    r = np.abs(X @ coef - Y).max()
    step = np.abs(Y - u[:-1]).max()
    if not step > 0 or r > settings.fit_tol * step:
        return None
    A, b = coef[:6].T, coef[6]
    mult = np.linalg.eigvals(A)
    rho = float(np.abs(mult).max())
    if rho >= settings.max_multiplier:
        return None
    try:
        ustar = np.linalg.solve(np.eye(6) - A, b)
    except np.linalg.LinAlgError:
        return None
    if np.abs(ustar).max() > settings.linear_radius:
        return None
    return y[-1] + ustar, float(r / (1.0 - rho)), mult


def detect_period(section: np.ndarray, settings: ClassifySettings = ClassifySettings()):
    """``(p, how, residual, cycle)``: the smallest period p of the section's tail, or
    ``(None, "", inf, None)``.

    section: shape (n, 6), chronological.  ``how`` is ``"converged"`` when the
    last ``repeats`` cycles repeat within ``tol`` (cycle: the last p points) or
    ``"extrapolated"`` when the p-th iterate map, linearised on the last
    ``fit_points`` iterates of each phase (:func:`linear_fixed_point`),
    contracts to a fixed point (cycle: those fixed points, p of them, the
    last one the phase of the last section point).  ``residual`` bounds the
    distance of the cycle from the true limit cycle.  The extrapolation
    recognises weakly stable orbits early (the blue orbit at q1 = 0.7885
    spirals in by 0.7 % per period); the smallest p is taken, so such a
    spiral is period 1 even though its 5-period returns come closer.
    """
    sec = np.asarray(section, float)
    n = len(sec)
    s = settings
    J = max(14, s.fit_points)
    for p in range(1, s.max_period + 1):
        m = max(s.repeats * p, 6)
        if n < m + p:
            break
        d = state_distance(sec[n - m:], sec[n - m - p:n - p])
        if d.max() < s.tol:
            return p, "converged", float(d[-p:].max()), sec[-p:].copy()
        Jp = min(J, (n - p + 1) // p)  # iterates per phase: fit_points, at least 14
        if Jp < 14:
            continue
        cyc, res = [], 0.0
        for r in range(p - 1, -1, -1):  # phases, oldest first; r = 0 is the last point
            idx = np.arange(n - 1 - r - (Jp - 1) * p, n - r, p)
            fit = linear_fixed_point(sec[idx], s)
            if fit is None or fit[1] > s.max_residual:
                break
            cyc.append(fit[0])
            res = max(res, fit[1])
        else:
            return p, "extrapolated", res, np.array(cyc)
    return None, "", math.inf, None


def settled_nonperiodic(section: np.ndarray,
                        settings: ClassifySettings = ClassifySettings()) -> bool:
    """True when the tail shows no sign of converging to a cycle of any period <= max_period.

    For every p, the distances |x_k - x_{k-p}| over the last ``window`` periods
    do not trend down (quarter maxima falling, the last below half the first
    and below 0.2).  Used to stop a non-periodic basin cell early; a
    trajectory that looks like converging runs on (up to ``max_periods``).
    """
    sec = np.asarray(section, float)
    n = len(sec)
    W = max(8, settings.window)
    if n < W + settings.max_period:
        return False
    for p in range(1, settings.max_period + 1):
        d = state_distance(sec[n - W:], sec[n - W - p:n - p])
        q = _quarters(d)
        if np.all(q[1:] < q[:-1]) and q[-1] < 0.5 * q[0] and q[-1] < 0.2:
            return False
        if d[-W // 4:].max() < settings.loose_tol:
            return False
    return True


def classify_section(section: np.ndarray, impacts_per_period: float, exps=None,
                     settings: ClassifySettings = ClassifySettings()) -> dict:
    """The attractor a sampled section shows: ``{"kind", "period", "how", "residual", "cycle"}``.

    kind: 'periodic' | 'quasi-periodic' | 'chaotic' | 'hyperchaotic' |
    'non-periodic' (no exponents to tell); cycle: the last ``period`` section
    points (periodic only), shape (p, 6).
    """
    p, how, resid, cyc = detect_period(section, settings)
    if p is not None:
        return {"kind": "periodic", "period": p, "how": how, "residual": resid,
                "cycle": cyc.tolist()}
    kind = "non-periodic"
    if exps is not None and len(exps) >= 1 and exps[0] is not None:
        l1 = exps[0]
        l2 = exps[1] if len(exps) > 1 and exps[1] is not None else -math.inf
        kind = ("hyperchaotic" if l2 >= settings.chaos_eps else
                "chaotic" if l1 >= settings.chaos_eps else "quasi-periodic")
    return {"kind": kind, "period": None, "how": "", "residual": None, "cycle": None}


def _cycle_distance(a, b) -> float:
    """Distance of two periodic cycles (p, 6) of equal length, minimised over cyclic shifts."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return min(float(state_distance(a, np.roll(b, k, axis=0)).max()) for k in range(len(b)))


def _set_distance(a, b) -> float:
    """Symmetric max-min distance of two section point sets (n, 6), (m, 6)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if not len(a) or not len(b):
        return math.inf
    D = state_distance(a[:, None, :], b[None, :, :])
    return float(max(D.min(axis=1).max(), D.min(axis=0).max()))


def exponents(engine, x0, *, t0: float = 0.0, t_transient: float | None = None, t_end: float,
              k: int = 2):
    """The ``k`` largest non-trivial exponents (nats per unit time) of the trajectory through x0.

    The engine's variational spectrum where it has one; otherwise the
    perturbation spectrum (:func:`~mbxval.comparisons.analysis.lyapunov.lyapunov_spectrum`);
    ``None`` if neither is available.  The trivial zero exponent of the
    autonomous 7-D system (Eq. 24) is not among the six of the non-autonomous
    state, so these are the paper's "two largest except of zero exponent".
    """
    from mbxval.engines import spectrum_method

    from ..analysis.lyapunov import lyapunov_spectrum
    t_transient = t0 if t_transient is None else t_transient
    if spectrum_method(engine.capabilities) is None:
        return None
    spec = lyapunov_spectrum(engine, x0=np.asarray(x0, float), t0=t0, t_transient=t_transient,
                             t_end=t_end)
    return [float(v) for v in _spectrum_values(spec)[:k]]


def _spectrum_values(spec) -> list:
    for attr in ("exponents", "spectrum", "lambdas"):
        if hasattr(spec, attr):
            return sorted(np.asarray(getattr(spec, attr), float).ravel().tolist(), reverse=True)
    if isinstance(spec, dict):
        for attr in ("exponents", "spectrum"):
            if attr in spec:
                return sorted(np.asarray(spec[attr], float).ravel().tolist(), reverse=True)
    return sorted(np.asarray(spec, float).ravel().tolist(), reverse=True)


# ---------------------------------------------------------- bifurcation ----

def bifurcation_point(task) -> dict:
    """One point of a continuation chain (runs in a worker).

    task: ``(payload, carry)``; payload has engine, scenario, options, param,
    value, branch, transient, periods, exponent settings and classify
    settings; carry is the start state (shape (6,)): the seed or the previous
    point's final state.  Returns the point's record (JSON-able), whose
    ``carry`` is its final state, on the section phase.
    """
    pl, carry = task
    _RUNS["tasks"] += 1
    sc = _with_param(pl["scenario"], pl["param"], pl["value"])
    eng = make_study_engine(pl["engine"], sc, pl["options"])
    x_start = np.asarray(carry, float)
    T = sc.period
    settings = ClassifySettings(**pl["classify"])
    rec = {"value": pl["value"], "branch": pl["branch"], "index": pl["index"]}
    if sc.params.has_wall and np.any(gaps(sc.params, x_start) < -1e-12):
        rec.update(status="failed", section=[], impacts_per_period=None, exponents=None,
                   kind="failed", period=None, carry=x_start.tolist(), wall_time=0.0,
                   message=f"the start state penetrates the wall at {pl['param']} = "
                           f"{pl['value']:g} (Eq. 36)")
        return rec
    try:
        run = run_section(eng, x_start, transient_periods=pl["transient"],
                          periods=pl["periods"], settings=settings,
                          early_stop=pl.get("early_stop", True))
    except Exception as exc:  # an engine error ends nothing but this point
        rec.update(status="failed", message=f"{type(exc).__name__}: {exc}", section=[],
                   impacts_per_period=None, exponents=None, kind="failed", period=None,
                   carry=x_start.tolist(), wall_time=0.0)
        return rec
    exps = None
    if pl.get("exponent_periods") and run.ok:
        try:
            exps = exponents(eng, run.x_final, t0=0.0, t_end=pl["exponent_periods"] * T)
        except Exception as exc:  # exponents are an extra; the section stands
            rec["exponents_error"] = f"{type(exc).__name__}: {exc}"
    cls = classify_section(run.section, run.impacts_per_period, exps, settings)
    rec.update(status="ok" if run.ok else "failed", message=run.message,
               section=np.round(run.section, 12).tolist(),
               impacts_per_period=run.impacts_per_period, exponents=exps,
               kind=cls["kind"] if run.ok else "failed", period=cls["period"], how=cls["how"],
               residual=cls["residual"],
               carry=(run.x_final if run.ok else x_start).tolist(), wall_time=run.wall_time)
    return rec


def discover_seeds(scenario: Scenario, branches: int, *, engine: str = "reference",
                   options: dict | None = None, classify: ClassifySettings = ClassifySettings(),
                   tries: int | None = None, max_periods: int = 400) -> list[dict]:
    """Seeds on distinct attractors of the scenario, for the continuation.

    The scenario's own x0 first, then deterministic pseudo-random initial
    states of the basin family (ψ1 = 0, ψ2, ψ3 uniform in (-π, π), at rest;
    NumPy generator seeded with 1000 + k), each classified as a basin cell
    (:func:`basin_cell`) until ``branches`` different attractors
    (:func:`merge_attractors`) are found or ``tries`` (default 10 per branch)
    states are used up.  Returns ``[{"state" (6,) on the section phase,
    "from" (initial state), "kind", "period", "impacts_per_period"}]``.
    """
    options = dict(options or {})
    payload = {"engine": engine, "scenario": scenario, "options": options, "min_periods": 40,
               "settle_periods": 120, "max_periods": int(max_periods), "chunk": 20,
               "window": 100, "classify": classify.to_dict()}
    tries = 10 * branches if tries is None else tries
    cells, starts = [], []
    k = 0
    candidates = [np.asarray(scenario.x0, float)]
    while len(candidates) < tries + 1:
        rng = np.random.default_rng(1000 + k)
        k += 1
        x = np.zeros(6)
        x[1:3] = rng.uniform(-math.pi, math.pi, 2)
        if not scenario.params.has_wall or np.all(gaps(scenario.params, x) >= 0):
            candidates.append(x)
    failures = []
    for x in candidates:
        cell = basin_cell(dict(payload, x0=x.tolist()))
        if cell.get("status") != "ok":
            failures.append(cell.get("message", cell.get("status")))
            continue
        cells.append(cell)
        starts.append(x)
        if len(merge_attractors(cells, classify)[1]) >= branches:
            break
    if not cells:
        raise ValueError(f"--branches: no seed state could be classified on engine {engine} "
                         f"(first failure: {failures[0] if failures else 'none'})")
    ids, atts = merge_attractors(cells, classify)
    out = []
    for a in atts[:branches]:
        c = cells[a["example_cell"]]
        out.append({"state": c["x_final"], "from": starts[a["example_cell"]].tolist(),
                    "kind": c["kind"], "period": c.get("period"),
                    "impacts_per_period": c["impacts_per_period"]})
    return out


def bifurcation(scenario: Scenario, *, param: str = "q1", lo: float, hi: float,
                points: int, branches: int = 1, seeds=None, directions=("down", "up"),
                engine: str = "reference", options: dict | None = None,
                transient: int = 50, first_transient: int = 500, periods: int = 100,
                exponent_periods: int = 0, classify: ClassifySettings = ClassifySettings(),
                store_path=None, resume: bool = False, workers: int | None = None,
                scheduler=None, progress: bool = True, refine: float = 0.0) -> dict:
    """A Poincaré-section bifurcation diagram with continuation (Fig. 4).

    Seeds: the given ``seeds`` (states, shape (6,) each), completed to
    ``branches`` by :func:`discover_seeds` (the scenario's x0, then states on
    further distinct attractors at the scenario's own parameter value).  For
    each seed and each direction, a chain of ``points`` parameter values from
    one end of [lo, hi] to the other; each point starts from the previous
    point's final state (on the section phase), runs ``transient`` forcing
    periods (the first point of a chain ``first_transient``) and samples up to
    ``periods`` section points (fewer once a cycle is confirmed,
    :func:`run_section`); ``exponent_periods > 0`` adds the two largest
    exponents over that many periods (Fig. 4b).  Chains run in parallel
    (:func:`mbxval.comparisons.runs.sweep.run_chains`); every finished point is
    stored at once and ``resume`` reuses a store made with the same settings.
    ``refine > 0`` bisects every transition to that width
    (:func:`refine_transitions`).

    Returns ``{"param", "range", "seeds", "points": [{"value", "branch",
    "section" (n, 6), "impacts_per_period", "exponents", "kind", "period",
    ...}], "transitions": [{"kind", "value", "branch", "between", "from", "to",
    "jump", "distance"}], "windows": [...], "refined" (with ``refine``),
    "settings", "sweep", "store"}``; branch names are
    ``"s<seed>-<direction>"``, e.g. ``"s0-down"``.
    """
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        raise ValueError(f"--range: need lo < hi, got {lo}:{hi}")
    if points < 2:
        raise ValueError(f"--points: need at least 2, got {points}")
    if branches < 1:
        raise ValueError(f"--branches: need at least 1, got {branches}")
    _with_param(scenario, param, lo)  # validates param and scenario kind early
    for d in directions:
        if d not in ("up", "down"):
            raise ValueError(f"--directions: expected up and/or down, got {d!r}")
    values = np.linspace(lo, hi, points)
    seed_info = [{"state": np.asarray(x, float).tolist(), "from": "given"} for x in (seeds or [])]
    if len(seed_info) < branches:
        seed_info += discover_seeds(scenario, branches - len(seed_info), engine=engine,
                                    options=options, classify=classify)
    seed_states = [np.asarray(si["state"], float) for si in seed_info]
    for i, s in enumerate(seed_states):
        if s.shape != (6,) or not np.all(np.isfinite(s)):
            raise ValueError(f"--seed {i}: expected 6 finite numbers, got {s.tolist()}")
        if scenario.params.has_wall and np.any(gaps(scenario.params, s) < 0):
            raise ValueError(f"--seed {i}: the state penetrates the wall (Eq. 36)")
    options = dict(options or {})
    common = {"engine": engine, "scenario": scenario, "options": options, "param": param,
              "periods": int(periods), "exponent_periods": int(exponent_periods),
              "classify": classify.to_dict()}
    chains = []
    for si, seed in enumerate(seed_states):
        for d in directions:
            vals = values[::-1] if d == "down" else values
            name = f"s{si}-{d}"
            items = []
            for k, v in enumerate(vals):
                pl = dict(common, value=float(v), branch=name, index=k,
                          transient=int(first_transient if k == 0 else transient))
                items.append((f"{name}/{k}", pl))
            chains.append(_sweep.ListChain(name, items, carry0=seed.tolist()))
    config = {"study": "bifurcation", "scenario": scenario.data,
              "run": dataclasses.asdict(scenario.run), "param": param, "lo": lo,
              "hi": hi, "points": points, "seeds": [s.tolist() for s in seed_states],
              "directions": list(directions), "engine": engine, "options": options,
              "transient": transient, "first_transient": first_transient, "periods": periods,
              "exponent_periods": exponent_periods, "classify": classify.to_dict()}
    store = _open_store(store_path, "bifurcation", config, resume, scenario.name)
    prog = _sweep.Progress(sum(len(c) for c in chains), "points", enabled=progress,
                           title="bifurcation")
    try:
        results, stats = _sweep.run_chains(bifurcation_point, chains, store=store,
                                           workers=workers, scheduler=scheduler, progress=prog)
    finally:
        if store is not None:
            store.close()
    pts = sorted(results.values(), key=lambda r: (r["branch"], r["value"]))
    transitions = find_transitions(pts, classify)
    out = {"param": param, "range": [lo, hi], "scenario": scenario.name, "engine": engine,
           "seeds": seed_info, "points": pts, "transitions": transitions,
           "windows": find_windows(pts),
           "settings": {"transient": transient, "first_transient": first_transient,
                        "periods": periods, "exponent_periods": exponent_periods,
                        "branches": len(seed_states), "directions": list(directions),
                        "classify": classify.to_dict(), "exponent_unit": "nats per unit time"},
           "sweep": stats.to_dict(), "store": str(store.path) if store is not None else None,
           "config_hash": _sweep.config_hash(config)}
    if refine and transitions:
        out["refined"] = refine_transitions(out, scenario, common=common, tol=refine,
                                            transient=transient, workers=workers,
                                            scheduler=scheduler, progress=progress,
                                            store_path=store_path, resume=resume)
    return out


def _open_store(store_path, study, config, resume, scenario_name):
    path = _sweep.store_path(None if store_path is None else str(store_path),
                             scenario=scenario_name, config=config)
    if path is None:
        return None
    return _sweep.Store(path, study=study, config=config, resume=resume)


def _signature(rec) -> tuple:
    ipp = rec.get("impacts_per_period")
    return (rec.get("kind"), rec.get("period"), bool(ipp) if ipp is not None else None)


def _label(sig) -> str:
    kind, period, impacting = sig
    s = f"period-{period}" if kind == "periodic" else str(kind)
    return s + (" with impacts" if impacting else " without impacts" if impacting is False else "")


def _transition_kind(a, b) -> str:
    ka, kb = a[0], b[0]
    if ka == kb == "periodic" and a[1] != b[1]:
        return "period-doubling" if b[1] == 2 * a[1] else "period-change"
    if ka != kb:
        return f"{ka}-to-{kb}"
    if a[2] != b[2]:
        return "impacts-onset" if b[2] else "impacts-end"
    return "jump"


def _tail(rec):
    sec = rec["section"]
    if rec.get("kind") == "periodic" and rec.get("period"):
        return sec[-rec["period"]:]
    return sec[-40:]


def _jump(a, b, settings: ClassifySettings) -> tuple[bool, float | None]:
    """Whether neighbouring points a, b lie on different attractors, and the section distance.

    With a periodic side: the symmetric max-min distance of the cycle(s) and
    the other section exceeds ``jump_tol`` (a torus or a period doubling grows
    continuously out of the cycle, a jump does not).  Both non-periodic: the
    impact rates differ by more than 20 % + 0.05 per period (sparse chaotic
    clouds are not compared point by point).
    """
    if a.get("kind") == "periodic" or b.get("kind") == "periodic":
        d = _set_distance(_tail(a), _tail(b))
        return d > settings.jump_tol, d
    ra, rb = a.get("impacts_per_period") or 0.0, b.get("impacts_per_period") or 0.0
    return abs(ra - rb) > 0.2 * max(ra, rb) + 0.05, None


#: points a new non-periodic kind must persist for to count as a transition
_PERSIST = 3


def _smoothed_signatures(rs: list[dict]) -> list[tuple]:
    """Signatures along a branch with short flickers between non-periodic kinds removed.

    A run of fewer than ``_PERSIST`` points of one non-periodic kind between
    points of another non-periodic kind (same impacting status) takes the
    preceding kind: quasi-periodic, chaotic and hyperchaotic are told apart by
    finite-time exponents, which wander across the thresholds.
    """
    sigs = [_signature(r) for r in rs]
    out = list(sigs)
    i = 1
    while i < len(out):
        prev = out[i - 1]
        if sigs[i] != prev and "periodic" not in (sigs[i][0], prev[0]) and sigs[i][2] == prev[2]:
            j = i
            while j < len(sigs) and sigs[j] == sigs[i]:
                j += 1
            nxt = sigs[j] if j < len(sigs) else None
            if j - i < _PERSIST and (nxt is None or nxt[0] != "periodic"):
                out[i:j] = [prev] * (j - i)
            i = j
        else:
            i += 1
    return out


def find_transitions(points: list[dict],
                     settings: ClassifySettings = ClassifySettings()) -> list[dict]:
    """Transitions along each branch, in the branch's sweep direction.

    Between consecutive points a -> b of a branch: a change of the signature
    (kind, period, impacting or not) is a transition named by
    :func:`_transition_kind` (``periodic-to-quasi-periodic``, ``period-doubling``,
    ``impacts-onset``, ``chaotic-to-periodic``, ...); a section that moves by
    more than ``jump_tol`` (symmetric max-min distance of the two sections) is
    a ``jump`` (the followed attractor vanished; :func:`_jump`), flagged on any
    transition.
    ``value`` is the midpoint of ``between`` = [a, b].  A change between two
    non-periodic kinds (quasi-periodic, chaotic, hyperchaotic: told apart by
    finite-time exponents near their thresholds) counts only if the new kind
    persists for ``_PERSIST`` points (:func:`_smoothed_signatures`).  Failed points are skipped.
    """
    out = []
    for name, rs in _ok_by_branch(points, "index"):
        sigs = _smoothed_signatures(rs)
        for i, (a, b) in enumerate(zip(rs, rs[1:])):
            sa, sb = sigs[i], sigs[i + 1]
            jump, dist = _jump(a, b, settings)
            if sa == sb and not jump:
                continue
            kind = _transition_kind(sa, sb) if sa != sb else "jump"
            out.append({"kind": kind, "value": 0.5 * (a["value"] + b["value"]), "branch": name,
                        "between": [a["value"], b["value"]], "from": _label(sa), "to": _label(sb),
                        "jump": bool(jump), "distance": dist})
    return out


def _ok_by_branch(points: list[dict], order: str):
    """(branch, its successful points sorted by ``order``) for each branch, by name."""
    by_branch: dict[str, list] = {}
    for r in points:
        if r.get("status") == "ok":
            by_branch.setdefault(r["branch"], []).append(r)
    return [(name, sorted(rs, key=lambda r: r[order])) for name, rs in sorted(by_branch.items())]


def find_windows(points: list[dict]) -> list[dict]:
    """Periodic windows: maximal runs of periodic points with non-periodic points on both sides.

    Returns ``[{"kind": "periodic-window", "branch", "range": [lo, hi], "period"}]``
    with the outermost periodic values of each run (sorted by parameter).
    """
    out = []
    for name, rs in _ok_by_branch(points, "value"):
        per = [r["kind"] == "periodic" for r in rs]
        i = 0
        while i < len(rs):
            if per[i]:
                j = i
                while j + 1 < len(rs) and per[j + 1]:
                    j += 1
                if i > 0 and j + 1 < len(rs):
                    periods = sorted({rs[k]["period"] for k in range(i, j + 1)})
                    out.append({"kind": "periodic-window", "branch": name,
                                "range": [rs[i]["value"], rs[j]["value"]], "period": periods})
                i = j + 1
            else:
                i += 1
    return out


@dataclass
class _Bisect(_sweep.Chain):
    """Bisects one transition bracket [a, b] by continuation from a's final state.

    A midpoint is on a's side when it keeps a's signature and, for a
    transition flagged as a jump, does not jump from a (:func:`_jump`).
    """

    name: str
    a: float
    b: float
    rec_a: dict
    payload: dict
    tol: float
    settings: ClassifySettings
    jump: bool = False

    def _task(self):
        if abs(self.b - self.a) <= self.tol:
            return None
        mid = 0.5 * (self.a + self.b)
        pl = dict(self.payload, value=float(mid), branch=self.name, index=0)
        return f"refine/{self.name}/{mid:.12g}", (pl, self.rec_a["carry"])

    def first(self):
        return self._task()

    def next(self, record):
        same = record.get("status") == "ok" and _signature(record) == _signature(self.rec_a)
        if same and self.jump:
            same = not _jump(self.rec_a, record, self.settings)[0]
        if same:
            self.a, self.rec_a = record["value"], record
        else:
            self.b = record["value"]
        return self._task()


def refine_transitions(result: dict, scenario: Scenario, *, common: dict, tol: float,
                       transient: int, workers=None, scheduler=None, progress=True,
                       store_path=None, resume=False) -> list[dict]:
    """Bisect every transition of a :func:`bifurcation` result to width ``tol``.

    Each bracket [a, b] of a branch is halved by continuation from the last
    state known to be on a's attractor: the midpoint keeps a's signature (and,
    for a jump, does not jump from a) or not.  Brackets are refined in
    parallel; with a store, the bisection points go to ``<store>-refine.jsonl``
    (resumable too).  Returns the transitions with ``value`` the refined
    midpoint and ``between`` the final bracket.
    """
    pts = {(r["branch"], r["value"]): r for r in result["points"]}
    settings = ClassifySettings(**common["classify"])
    chains, trans = [], []
    for n, tr in enumerate(result["transitions"]):
        a, b = tr["between"]
        pl = dict(common, transient=int(transient))
        chains.append(_Bisect(name=f"{tr['branch']}#{n}", a=a, b=b, rec_a=pts[(tr["branch"], a)],
                              payload=pl, tol=tol, settings=settings, jump=tr["jump"]))
        trans.append(tr)
    store = None
    if result.get("store"):
        p = str(result["store"])
        cfg = {"refine_of": result.get("config_hash"), "tol": tol, "transient": transient}
        store = _sweep.Store(p[:-6] + "-refine.jsonl" if p.endswith(".jsonl") else p + ".refine",
                             study="bifurcation-refine", config=cfg, resume=resume)
    prog = _sweep.Progress(None, "bisections", enabled=progress, title="refine")
    try:
        _sweep.run_chains(bifurcation_point, chains, store=store, workers=workers,
                          scheduler=scheduler, progress=prog)
    finally:
        if store is not None:
            store.close()
    return [dict(tr, value=0.5 * (c.a + c.b), between=sorted([c.a, c.b]))
            for c, tr in zip(chains, trans)]


# -------------------------------------------------------------- poincaré ----

def poincare(scenario: Scenario, *, engine: str = "reference", options: dict | None = None,
             t_transient: float = 2000.0, t_end: float = 10000.0,
             trajectory: tuple[float, float] | None = None, dt_trajectory: float | None = None,
             exponent_periods: int = 0) -> dict:
    """A Poincaré map (Figs. 5c, 7b, 7c) and a phase trajectory (Figs. 5b, 5d, 6b-d, 7a).

    Integrates the scenario from its x0 at t0; the section points are x(t0 + kT)
    for t in [t_transient, t_end]; the trajectory is sampled every
    ``dt_trajectory`` (default T/200) on the window ``trajectory`` (default the
    last 50 time units, like the paper's t in (5000, 5050)).  Returns
    ``{"scenario", "period", "section": [[6]], "section_times", "impacts_per_period",
    "classification", "trajectory": {"t", "x"}, "exponents"}``.
    """
    eng = make_study_engine(engine, scenario, options)
    T = scenario.period
    t0 = scenario.t0
    if t_end <= t_transient or t_transient < t0:
        raise ValueError(f"--t-end/--t-transient: need t0 <= t_transient < t_end, got "
                         f"{t0}, {t_transient}, {t_end}")
    n_tr = int(math.ceil((t_transient - t0) / T - 1e-9))
    n = int(math.floor((t_end - t0) / T + 1e-9)) - n_tr
    if n < 1:
        raise ValueError("--t-end: the window holds no full forcing period")
    run = sample_section(eng, scenario.x0, t0=t0, transient_periods=n_tr, periods=n)
    if not run.ok:
        raise ValueError(f"poincare: the run failed: {run.message}")
    w0, w1 = trajectory if trajectory is not None else (max(t_end - 50.0, t_transient), t_end)
    if not (t0 <= w0 < w1):
        raise ValueError(f"--trajectory: need t0 <= start < end, got {w0}:{w1}")
    dt = dt_trajectory or T / 200.0
    # restart at the section point just before the window (exactly reproducible)
    k0 = int(math.floor((w0 - t0) / T + 1e-9))
    pre = _simulate(eng, scenario.x0, t0, t0 + k0 * T, 0.0) if k0 > 0 else None
    xs = pre.x_final if pre is not None else scenario.x0
    traj = _simulate(eng, xs, t0 + k0 * T, w1, dt)
    keep = traj.t >= w0 - 1e-12
    exps = None
    if exponent_periods:
        exps = exponents(eng, run.x_final, t0=run.t_final, t_end=run.t_final + exponent_periods * T)
    cls = classify_section(run.section, run.impacts_per_period, exps)
    return {"scenario": scenario.name, "engine": engine, "q1": scenario.params.q1,
            "period": T, "t_window": [t0 + n_tr * T, t0 + (n_tr + n) * T],
            "section": run.section.tolist(),
            "section_times": (t0 + T * np.arange(n_tr, n_tr + len(run.section))).tolist(),
            "impacts_per_period": run.impacts_per_period, "exponents": exps,
            "classification": {k: v for k, v in cls.items() if k != "cycle"},
            "trajectory": {"t": traj.t[keep].tolist(), "x": traj.x[keep].tolist(),
                           "window": [w0, w1]}}


# ---------------------------------------------------------------- basins ----

def basin_cell(payload) -> dict:
    """Classify one initial state (runs in a worker), stopping as soon as it is classified.

    payload: engine, scenario, options, x0 (6,), and the settings
    min_periods, settle_periods, max_periods, chunk, window, classify.  Every
    ``chunk`` periods from ``min_periods`` on the section's tail is checked:
    periodic (:func:`detect_period`) stops the run; from ``settle_periods`` on,
    a tail that shows no sign of converging (:func:`settled_nonperiodic`)
    stops it as non-periodic; at ``max_periods`` it is non-periodic anyway.
    Returns ``{"feasible", "kind", "period", "how", "residual",
    "impacts_per_period", "cycle", "periods_run", "x_final", "status"}``.
    """
    _RUNS["tasks"] += 1
    sc = payload["scenario"]
    x0 = np.asarray(payload["x0"], float)
    if sc.params.has_wall and np.any(gaps(sc.params, x0) < 0):
        return {"feasible": False, "kind": "infeasible", "status": "infeasible"}
    eng = make_study_engine(payload["engine"], sc, payload["options"])
    s = ClassifySettings(**payload["classify"])
    T = sc.period
    chunk, max_p, min_p = payload["chunk"], payload["max_periods"], payload["min_periods"]
    settle, window = payload["settle_periods"], payload["window"]
    sec = [x0]
    impact_t: list[float] = []
    x, k = x0, 0
    start = time.perf_counter()
    tail_len = max(window, s.window, s.fit_points * s.max_period) + s.max_period + 1
    runner = _Runner(eng, x0, 0.0)
    prev = None

    def rate(w):
        return sum(1 for t in impact_t if t > (k - w) * T) / w

    while k < max_p:
        m = min(chunk, max_p - k)
        try:
            res = runner.advance((k + m) * T, T * np.arange(k + 1, k + m + 1))
        except Exception as exc:
            return {"feasible": True, "kind": "failed", "status": "failed",
                    "message": f"{type(exc).__name__}: {exc}", "periods_run": k}
        if not res.status.ok:
            return {"feasible": True, "kind": "failed", "status": "failed",
                    "message": res.message or res.status.message, "periods_run": k}
        sec.extend(res.x)
        impact_t.extend(i.t for i in res.impacts)
        impact_t.extend(c.t_start for c in res.contacts)
        x, k = np.asarray(res.x[-1], float), k + m
        del sec[:-tail_len]
        if k < min_p:
            continue
        tail = np.array(sec)
        p, how, resid, cyc = detect_period(tail, s)
        # a classification counts once two checks in a row agree (a passage near a
        # saddle can look like convergence for a while)
        cand = None if p is None else (p, cyc, resid)
        confirmed = (cand is not None and prev is not None and prev[0] == p
                     and _cycle_distance(prev[1], cyc) < s.match_tol + prev[2] + resid)
        prev = cand
        if confirmed:
            reps = max(s.repeats, 1)
            return {"feasible": True, "kind": "periodic", "period": p, "how": how,
                    "residual": resid, "impacts_per_period": rate(reps * p),
                    "cycle": cyc.tolist(), "periods_run": k, "x_final": x.tolist(),
                    "status": "ok", "wall_time": time.perf_counter() - start}
        if p is None and k >= settle and k >= window and settled_nonperiodic(tail, s):
            break
    w = min(window, k)
    return {"feasible": True, "kind": "non-periodic", "period": None, "how": "",
            "residual": None, "impacts_per_period": rate(w), "cycle": None, "periods_run": k,
            "x_final": x.tolist(), "status": "ok", "wall_time": time.perf_counter() - start}


def merge_attractors(cells: list[dict], settings: ClassifySettings = ClassifySettings()):
    """Group classified cells into attractors; returns ``(ids, attractors)``.

    cells: records of :func:`basin_cell` in grid order; ids[i] is the
    attractor id of cell i (or :data:`INFEASIBLE` / :data:`FAILED`).
    Periodic cells join an attractor with the same period, the same impacts
    per cycle and a cycle within ``match_tol`` (up to a cyclic shift);
    non-periodic cells join one that is likewise impact-free or impacting
    with an impact rate within 20 % + 0.05 per period.  Attractors are
    numbered by first appearance in grid order (deterministic whatever the
    order in which cells finished).
    """
    atts: list[dict] = []
    ids = []
    for i, c in enumerate(cells):
        if c is None or c.get("kind") == "failed":
            ids.append(FAILED)
            continue
        if not c.get("feasible", True):
            ids.append(INFEASIBLE)
            continue
        ipp = float(c["impacts_per_period"])
        found = None
        for a in atts:
            if c["kind"] == "periodic" and a["kind"] == "periodic":
                if (a["period"] == c["period"]
                        and round(a["impacts_per_period"] * a["period"]) == round(ipp * c["period"])
                        and _cycle_distance(a["cycle"], c["cycle"])
                        < settings.match_tol + (a["residual"] or 0.0) + (c.get("residual") or 0.0)):
                    found = a
            elif c["kind"] != "periodic" and a["kind"] != "periodic":
                r = a["impacts_per_period"]
                if (r > 0) == (ipp > 0) and abs(r - ipp) <= 0.2 * max(r, ipp) + 0.05:
                    found = a
            if found is not None:
                break
        if found is None:
            found = {"id": len(atts), "kind": c["kind"], "period": c.get("period"),
                     "impacts_per_period": ipp, "cycle": c.get("cycle"), "cells": 0,
                     "residual": c.get("residual"),
                     "example_cell": i, "x_final": c.get("x_final")}
            atts.append(found)
        found["cells"] += 1
        ids.append(found["id"])
    return ids, atts


_BASIN_KEYS = ("min_periods", "settle_periods", "max_periods", "chunk", "window", "classify")


def basins(scenario: Scenario, *, grid=("psi2", "psi3"), resolution=(50, 50),
           ranges=((-math.pi, math.pi), (-math.pi, math.pi)), base=None,
           engine: str = "reference", options: dict | None = None,
           min_periods: int = 40, settle_periods: int = 120, max_periods: int = 400,
           chunk: int = 20, window: int = 100,
           classify: ClassifySettings = ClassifySettings(), exponent_periods: int = 200,
           store_path=None, resume: bool = False, workers=None, scheduler=None,
           progress: bool = True) -> dict:
    """Basins of attraction on a grid of initial states (Figs. 5a, 6a).

    The initial states are ``base`` (default the paper's: ψ1 = 0, ψ̇ = 0, all
    zero) with the two ``grid`` components set to the cell centres of
    ``resolution`` cells over ``ranges`` (the paper's (-π, π)); t0 = 0.  Each
    cell is classified by :func:`basin_cell` (early stop once periodic), cells
    are merged into attractors by :func:`merge_attractors`, and each
    non-periodic attractor gets its largest exponents over
    ``exponent_periods`` periods from its example's final state, when the
    engine can compute them ("largest exponent when needed").

    Returns ``{"axes": {g0: [...], g1: [...]}, "labels": [[...]] (labels[i][j]
    is cell g0[i], g1[j]; INFEASIBLE = -1, FAILED = -2), "attractors": [{"id",
    "kind", "impacts_per_period", "period", "fraction", "cells",
    "example_initial_state", "cycle", "exponents"}], "infeasible_fraction",
    "sweep", "settings"}``; fractions are of the feasible cells.
    """
    if len(grid) != 2 or grid[0] == grid[1] or any(g not in STATE_NAMES for g in grid):
        raise ValueError(f"--grid: expected two different state components out of "
                         f"{', '.join(STATE_NAMES)}, got {','.join(grid)}")
    res = tuple(int(r) for r in (resolution if np.ndim(resolution) else (resolution,) * 2))
    if len(res) != 2 or min(res) < 1:
        raise ValueError(f"--resolution: expected a positive size, got {resolution}")
    settle_periods = min(settle_periods, max_periods)
    if not 1 <= min_periods <= max_periods:
        raise ValueError(f"--min-periods/--max-periods: need 1 <= min <= max, got "
                         f"{min_periods}, {max_periods}")
    if settle_periods < min_periods:
        raise ValueError(f"--settle-periods: must be at least --min-periods ({min_periods}), "
                         f"got {settle_periods}")
    if chunk < 1:
        raise ValueError(f"--chunk: must be at least 1, got {chunk}")
    if window < 8:
        raise ValueError(f"--window: must be at least 8 periods, got {window}")
    base = np.zeros(6) if base is None else np.asarray(base, float)
    if base.shape != (6,):
        raise ValueError(f"--base: expected 6 numbers, got {base.tolist()}")
    axes = []
    for (a, b), n in zip(ranges, res):
        if not b > a:
            raise ValueError(f"--range: need lo < hi, got {a}:{b}")
        axes.append(a + (np.arange(n) + 0.5) * (b - a) / n)
    gi = [STATE_NAMES.index(g) for g in grid]
    options = dict(options or {})
    common = {"engine": engine, "scenario": scenario, "options": options,
              "min_periods": int(min_periods), "settle_periods": int(settle_periods),
              "max_periods": int(max_periods),
              "chunk": int(chunk), "window": int(window), "classify": classify.to_dict()}
    items, states = [], []
    for i, u in enumerate(axes[0]):
        for j, v in enumerate(axes[1]):
            x = base.copy()
            x[gi[0]], x[gi[1]] = u, v
            states.append(x)
            items.append((f"{i},{j}", dict(common, x0=x.tolist())))
    config = {"study": "basins", "scenario": scenario.data, "params": scenario.params.as_dict(),
              "run": dataclasses.asdict(scenario.run), "grid": list(grid),
              "resolution": list(res), "ranges": [list(r) for r in ranges],
              "base": base.tolist(), "engine": engine, "options": options,
              **{k: common[k] for k in _BASIN_KEYS}}
    store = _open_store(store_path, "basins", config, resume, scenario.name)
    prog = _sweep.Progress(len(items), "cells", enabled=progress, title="basins")
    try:
        results, stats = _sweep.run_map(basin_cell, items, store=store, workers=workers,
                                        scheduler=scheduler, progress=prog)
    finally:
        if store is not None:
            store.close()
    cells = [results[k] for k, _ in items]
    ids, atts = merge_attractors(cells, classify)
    labels = np.array(ids, dtype=int).reshape(res).tolist()
    n_feasible = sum(1 for c in cells if c.get("feasible", True))
    attractors = []
    for a in atts:
        exps = None
        if a["kind"] != "periodic" and exponent_periods and a.get("x_final") is not None:
            try:
                eng = make_study_engine(engine, scenario, options)
                exps = exponents(eng, a["x_final"], t0=cells[a["example_cell"]]["periods_run"]
                                 * scenario.period,
                                 t_end=(cells[a["example_cell"]]["periods_run"] + exponent_periods)
                                 * scenario.period)
            except Exception as exc:  # the labels stand without the exponent
                exps = None
                a["exponents_error"] = f"{type(exc).__name__}: {exc}"
        kind = a["kind"]
        if kind != "periodic" and exps:
            kind = classify_section(np.zeros((0, 6)), a["impacts_per_period"], exps,
                                    classify)["kind"]
        attractors.append({
            "id": a["id"], "kind": kind, "impacts_per_period": a["impacts_per_period"],
            "period": a["period"], "fraction": a["cells"] / n_feasible if n_feasible else 0.0,
            "cells": a["cells"], "example_initial_state": states[a["example_cell"]].tolist(),
            "cycle": a["cycle"], "exponents": exps,
            **({"exponents_error": a["exponents_error"]} if "exponents_error" in a else {})})
    periods_run = [c.get("periods_run", 0) for c in cells if c.get("feasible", True)]
    return {"scenario": scenario.name, "engine": engine, "q1": scenario.params.q1,
            "grid": list(grid), "axes": {grid[0]: axes[0].tolist(), grid[1]: axes[1].tolist()},
            "index": f"labels[i][j] is the cell {grid[0]}[i], {grid[1]}[j]",
            "labels": labels, "label_codes": {"infeasible": INFEASIBLE, "failed": FAILED},
            "attractors": attractors,
            "infeasible_fraction": 1.0 - n_feasible / len(cells),
            "failed": sum(1 for c in cells if c.get("kind") == "failed"),
            "mean_periods_per_cell": float(np.mean(periods_run)) if periods_run else 0.0,
            "base_state": base.tolist(),
            "settings": {k: common[k] for k in _BASIN_KEYS},
            "sweep": stats.to_dict(), "store": str(store.path) if store is not None else None}


# ----------------------------------------------------------------- Fig. 8 ----

def exponent_vs_step(scenario: Scenario, *, engine: str = "reference",
                     steps_per_period=(1000, 400, 200), adaptive: bool = True,
                     t_transient: float | None = None, t_end: float | None = None) -> dict:
    """Fig. 8: the largest exponent of one solution for RK4 steps 2π/N, and adaptive.

    For each N the scenario's run options are set to ``integrator='rk4',
    steps_per_period=N`` (and once ``integrator='dopri5'``); the variational
    spectrum is computed from the scenario's x0 over [t_transient, t_end]
    (default the scenario's ``[lyapunov]`` times).  Returns ``{"runs": [{"label",
    "integrator", "step", "lambda1", "history": {"t", "lambda1"}}]}``; the
    history is the running estimate when the engine reports one.
    """
    from ..analysis.lyapunov import lyapunov_spectrum
    ly = scenario.lyapunov
    t_transient = ly.t_transient if t_transient is None else float(t_transient)
    t_end = ly.t_end if t_end is None else float(t_end)
    cases = [("rk4", int(n)) for n in steps_per_period] + ([("dopri5", None)] if adaptive else [])
    runs = []
    for integ, n in cases:
        sc = scenario.with_run(integrator=integ, **({"steps_per_period": n} if n else {}))
        eng = make_study_engine(engine, sc, {})
        if "variational" not in eng.capabilities.spectra:
            raise ValueError(f"--engine {engine}: Fig. 8 needs a variational spectrum")
        start = time.perf_counter()
        spec = lyapunov_spectrum(eng, method="variational", x0=np.asarray(sc.x0, float), t0=sc.t0,
                                 t_transient=t_transient, t_end=t_end)
        vals = _spectrum_values(spec)
        hist = _history(spec)
        runs.append({"label": (f"h = 2π/{n}" if n else "adaptive (dopri5)"), "integrator": integ,
                     "step": (sc.period / n if n else None), "steps_per_period": n,
                     "lambda1": vals[0], "exponents": vals, "history": hist,
                     "wall_time": time.perf_counter() - start})
    return {"scenario": scenario.name, "engine": engine, "q1": scenario.params.q1,
            "t_transient": t_transient, "t_end": t_end, "unit": "nats per unit time",
            "runs": runs}


def _history(spec) -> dict | None:
    """The running estimate of λ1 from a spectrum object (``history_t``, ``history`` (k, 6))."""
    t = getattr(spec, "history_t", None)
    h = getattr(spec, "history", None)
    if isinstance(spec, dict):
        t, h = spec.get("history_t"), spec.get("history")
    if t is None or h is None or not len(t):
        return None
    h = np.asarray(h, float)
    return {"t": np.asarray(t, float).tolist(),
            "lambda1": (h.max(axis=1) if h.ndim == 2 else h).tolist()}


def default_workers() -> int:
    return os.cpu_count() or 1


# -------------------------------------------------------------- summaries ----

#: Section 5 of the paper: where the branches of Fig. 4 change (q1, decreasing)
PAPER_TRANSITIONS = (
    {"what": "red branch (periodic, impacts) vanishes", "value": 0.788106},
    {"what": "blue branch: periodic -> quasi-periodic", "value": 0.788232},
    {"what": "blue branch: transition to chaos", "value": 0.7715},
    {"what": "blue branch: periodic domain begins", "value": 0.7700},
    {"what": "blue branch: periodic domain ends (hyperchaos below)", "value": 0.7659},
)
#: the narrow periodic windows inside the hyperchaotic range
PAPER_WINDOWS = ((0.7530, 0.7543), (0.7566, 0.7576))


def bifurcation_summary(res: dict) -> str:
    """A plain-text account of a :func:`bifurcation` result (branches, transitions, windows)."""
    lines = [f"bifurcation of {res['scenario']} in {res['param']} over "
             f"[{res['range'][0]:g}, {res['range'][1]:g}] (engine {res['engine']}): "
             f"{len(res['points'])} points, {res['sweep']['ran']} run, "
             f"{res['sweep']['reused']} from the store, {res['sweep']['wall_time']:.1f} s on "
             f"{res['sweep']['executor']}"]
    by: dict[str, list] = {}
    for p in res["points"]:
        by.setdefault(p["branch"], []).append(p)
    for name, ps in sorted(by.items()):
        kinds: dict[str, int] = {}
        for p in ps:
            k = p["kind"] + (f"-{p['period']}" if p.get("period") else "")
            kinds[k] = kinds.get(k, 0) + 1
        lines.append(f"  {name}: " + ", ".join(f"{v} {k}" for k, v in sorted(kinds.items())))
    trans = res.get("refined") or res["transitions"]
    lines.append(f"transitions ({'refined' if res.get('refined') else 'between neighbours'}):")
    for t in sorted(trans, key=lambda t: (t["branch"], -t["value"])):
        lines.append(f"  {t['branch']:<10} {res['param']} = {t['value']:.6f} "
                     f"[{t['between'][0]:.6f}, {t['between'][1]:.6f}]  {t['kind']}"
                     f"{' (jump)' if t['jump'] and t['kind'] != 'jump' else ''}: "
                     f"{t['from']} -> {t['to']}")
    if res.get("windows"):
        lines.append("periodic windows:")
        for w in res["windows"]:
            lines.append(f"  {w['branch']:<10} [{w['range'][0]:.5f}, {w['range'][1]:.5f}] "
                         f"period {w['period']}")
    if res["param"] == "q1":
        lines.append("paper (Section 5): " + "; ".join(f"{t['what']} at {t['value']}"
                                                       for t in PAPER_TRANSITIONS)
                     + "; windows " + ", ".join(f"({a}, {b})" for a, b in PAPER_WINDOWS))
    if res.get("store"):
        lines.append(f"store: {res['store']} (rerun with --resume to reuse it)")
    for f in res.get("figures", []):
        lines.append(f"wrote {f}")
    return "\n".join(lines)


def basins_summary(res: dict) -> str:
    """A plain-text account of a :func:`basins` result."""
    lab = np.asarray(res["labels"])
    lines = [f"basins of {res['scenario']} (q1 = {res['q1']}, engine {res['engine']}) on "
             f"{res['grid'][0]} x {res['grid'][1]}, {lab.shape[0]}x{lab.shape[1]} cells: "
             f"{100 * res['infeasible_fraction']:.1f} % infeasible, {res['failed']} failed, "
             f"{res['mean_periods_per_cell']:.0f} periods per cell on average, "
             f"{res['sweep']['wall_time']:.1f} s on {res['sweep']['executor']}"]
    for a in res["attractors"]:
        ex = ("" if not a.get("exponents") else
              ", exponents " + ", ".join(f"{v:+.3f}" for v in a["exponents"]))
        lines.append(f"  attractor {a['id']}: {a['kind']}"
                     + (f" period {a['period']}" if a.get("period") else "")
                     + f", {a['impacts_per_period']:.3g} impacts/period, "
                       f"{100 * a['fraction']:.2f} % of feasible cells ({a['cells']}){ex}; "
                       "e.g. x0 = "
                     + "[" + ", ".join(f"{v:.3f}" for v in a["example_initial_state"]) + "]")
    if res.get("store"):
        lines.append(f"store: {res['store']} (rerun with --resume to reuse it)")
    for f in res.get("figures", []):
        lines.append(f"wrote {f}")
    return "\n".join(lines)
