"""What the studies ask of an engine: section samples, span-by-span runs, exponents, observables.

Every study runs on any engine through the engine protocol
(:func:`mbxval.engines.make_engine`): :meth:`Engine.simulate` for one run,
:meth:`Engine.flow` for a trajectory advanced span by span (the reference
engine's persistent integrator keeps the contact mode between spans; other
engines restart a run from the last state), and
:func:`~mbxval.comparisons.analysis.lyapunov.lyapunov_spectrum` for exponents.
Time is non-dimensional (t = α1 τ, Eq. 16), the forcing period is
T = 2π/ω1 (Eq. 8) and the Poincaré section is the stroboscopic one,
x(t0 + kT), k = 0, 1, ... (phase ω1 t = 0 mod 2π).
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass

import numpy as np

from mbxval.engines import make_engine, spectrum_method
from mbxval.reference.geometry import points, state_distance, wrap_angle
from mbxval.reference.scenario import Scenario

from ...analysis.lyapunov import lyapunov_spectrum
from .classify import ClassifySettings, cycle_distance, detect_period
from .recurrence import KnownAttractor, RecurrenceSettings

__all__ = ["STATE_NAMES", "OBSERVABLES", "make_study_engine", "Settling", "event_times", "SectionRun", "sample_section",
           "run_section", "exponents", "observable"]

STATE_NAMES = ("psi1", "psi2", "psi3", "dpsi1", "dpsi2", "dpsi3")
OBSERVABLES = STATE_NAMES + ("yO2", "yO3", "yO4", "xO4")

_ENGINES: dict = {}


def make_study_engine(engine: str, scenario: Scenario, options: dict | None = None):
    """The engine for ``scenario``, cached per process (workers reuse it across points)."""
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


@dataclass(frozen=True, eq=False)
class SectionRun:
    """A stroboscopic run: section points after the transient and the impacts among them.

    section: x(t0 + kT) for the sampled periods, shape (n, 6);
    impacts: impacts (plus persistent-contact phases) in the sampled window;
    x_final, t_final: where the run ended; periods: sampled periods (n - 1 intervals
    when the first sample is the transient's end); recognised: the run stopped
    on a known cycle (:func:`run_section`'s ``reference``).
    """

    section: np.ndarray
    impacts: int
    periods: int
    x_final: np.ndarray
    t_final: float
    ok: bool = True
    message: str = ""
    wall_time: float = 0.0
    recognised: bool = False

    @property
    def impacts_per_period(self) -> float:
        return self.impacts / self.periods if self.periods else 0.0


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
    res = engine.simulate(x0=np.asarray(x0, float), t0=t0,
                          t_end=t0 + (transient_periods + periods) * T, dt_out=T)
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
                settings: ClassifySettings | None = None, early_stop: bool = True,
                chunk: int = 20, min_samples: int = 40, reference: KnownAttractor | None = None,
                recurrence: RecurrenceSettings | None = None) -> SectionRun:
    """Like :func:`sample_section`, but span by span (:meth:`Engine.flow`), stopping early on a
    periodic attractor.

    After ``transient_periods`` the section is sampled in spans of ``chunk``
    periods; with ``early_stop``, from ``min_samples`` samples on, sampling
    ends once two checks in a row find the same cycle (:func:`detect_period`),
    since more samples of a periodic orbit add nothing.  Starts at t = 0 (the
    section phase).  Returns up to ``periods + 1`` section points.  ``settings``: of
    :func:`detect_period` (None: the defaults).

    ``reference`` (with ``recurrence`` and ``early_stop``): a known periodic
    cycle, the previous point's of a continuation.  Every ``recurrence.span``
    periods from the start (the transient included), the run stops once it has
    *settled on that cycle*: :func:`detect_period` (periods up to the
    reference's) finds the reference's period on the tail, with a cycle within
    ``recurrence.radius`` (plus its residual) of the reference's, and whole
    cycles of the tail have the reference's impacts per cycle.  The run's
    section is then that tail (``recognised``); a cycle that changed
    (another period: a period doubling; other impacts: a grazing; no period: a
    torus) is not recognised, and the run goes on by the rules above.
    """
    settings = settings or ClassifySettings()
    T = engine.scenario.period
    start = time.perf_counter()
    flow = engine.flow(np.asarray(x0, float), 0.0)
    x = np.asarray(x0, float)
    k = 0
    watch = None
    if (early_stop and reference is not None and recurrence is not None
            and reference.periodic and reference.period):
        watch = Settling(reference, recurrence, settings, T)

    def fail(msg, sec):
        return SectionRun(section=np.array(sec).reshape(-1, 6), impacts=0, periods=0,
                          x_final=x, t_final=k * T, ok=False, message=msg,
                          wall_time=time.perf_counter() - start)

    if transient_periods > 0:
        if watch is None:
            span = flow.advance(transient_periods * T, t_out=np.array([transient_periods * T]))
            if not span.status.ok:
                return fail(span.message or span.status.message, [])
            x, k = np.asarray(span.x[-1], float), transient_periods
        else:  # watched: the transient in spans with every period sampled
            watch.add(x, ())
            while k < transient_periods:
                m = min(recurrence.span, transient_periods - k)
                span = flow.advance((k + m) * T, t_out=T * np.arange(k + 1, k + m + 1))
                if not span.status.ok:
                    return fail(span.message or span.status.message, [])
                x, k = np.asarray(span.x[-1], float), k + m
                watch.add(span.x, event_times(span))
                # inside the requested transient only a converged cycle counts: near a fold
                # the ghost of the lost orbit looks settled by extrapolation for tens of periods
                got = watch.settled(converged_only=True)
                if got is not None:
                    return _settled_run(got, x, k * T, start)
    sec = [x]
    impacts = 0
    prev = None
    if watch is not None and not watch.rows:
        watch.add(x, ())
    while len(sec) - 1 < periods:
        m = min(chunk, periods - (len(sec) - 1))
        if watch is not None:
            m = min(m, recurrence.span)
        span = flow.advance((k + m) * T, t_out=T * np.arange(k + 1, k + m + 1))
        if not span.status.ok:
            return fail(span.message or span.status.message, sec)
        sec.extend(span.x)
        impacts += len(span.impacts) + len(span.contacts)
        x, k = np.asarray(span.x[-1], float), k + m
        if watch is not None:
            watch.add(span.x, event_times(span))
            got = watch.settled()
            if got is not None:
                return _settled_run(got, x, k * T, start)
            if (len(sec) - 1) % chunk and len(sec) - 1 < periods:
                continue  # not one of the checks of the rules above
        if early_stop and len(sec) >= min_samples and len(sec) - 1 < periods:
            p, _, resid, cyc = detect_period(np.array(sec), settings)
            cand = None if p is None else (p, cyc, resid)
            if (cand is not None and prev is not None and prev[0] == p
                    and cycle_distance(prev[1], cyc) < settings.match_tol + prev[2] + resid):
                break
            prev = cand
    return SectionRun(section=np.array(sec), impacts=impacts, periods=len(sec) - 1, x_final=x,
                      t_final=k * T, ok=True, wall_time=time.perf_counter() - start)


def event_times(span) -> list[float]:
    """The times of ``span``'s impacts and contact-phase starts (what a settled section's impacts are counted by)."""
    return [i.t for i in span.impacts] + [c.t_start for c in span.contacts]


def _settled_run(got, x, t_final, start) -> SectionRun:
    tail, impacts = got
    return SectionRun(section=tail, impacts=impacts, periods=len(tail) - 1, x_final=x,
                      t_final=t_final, ok=True, wall_time=time.perf_counter() - start,
                      recognised=True)


class Settling:
    """The test of :func:`run_section` for a run settling on a reference cycle.

    Keeps the last section points (one per period, the first at t = 0) and the
    impact times among them; :meth:`settled` returns ``(tail, impacts in it)``
    once settled.
    """

    def __init__(self, reference: KnownAttractor, recurrence: RecurrenceSettings,
                 settings: ClassifySettings, period: float):
        self.ref = reference
        self.p = int(reference.period)
        self.cycle = np.asarray(reference.points, float)
        self.radius = recurrence.radius
        self.T = period
        self.settings = dataclasses.replace(settings, max_period=self.p)
        # the longest tail detect_period reads at this period (fit_points iterates per
        # phase, at least 14, for the extrapolation; fewer for a converged cycle)
        self.keep = self.p * max(14, settings.fit_points) + 1
        self.rows: list = []
        self.times: list[float] = []
        self.k = -1  # period of the last row

    def add(self, xs, times):
        xs = np.asarray(xs, float).reshape(-1, 6)
        self.rows.extend(xs)
        self.k += len(xs)
        self.times.extend(times)
        del self.rows[:-self.keep]

    def settled(self, converged_only: bool = False):
        p, n = self.p, len(self.rows)
        whole = ((n - 1) // p) * p  # the tail: whole cycles, in periods
        if whole < p or state_distance(self.rows[-1], self.cycle).min() >= self.radius:
            return None
        tail = np.array(self.rows[n - 1 - whole:])
        fit = detect_period(tail, self.settings)
        if converged_only and fit.how != "converged":
            return None
        if fit.period != p or (cycle_distance(fit.cycle, self.cycle)
                               >= self.radius + fit.residual + self.ref.residual):
            return None
        t0 = (self.k - whole) * self.T
        self.times = [t for t in self.times if t > t0]
        if not self.ref.impacts_agree(len(self.times), whole):
            return None
        return tail, len(self.times)


def exponents(engine, x0, *, t0: float = 0.0, t_transient: float | None = None, t_end: float,
              k: int = 2) -> tuple[float, ...] | None:
    """The ``k`` largest non-trivial exponents (nats per unit time) of the trajectory through x0.

    The spectrum by the best method the engine declares
    (:func:`mbxval.engines.spectrum_method`: variational, else perturbation),
    averaged over [t_transient (default t0), t_end]; ``None`` if the engine has
    neither.  The trivial zero exponent of the autonomous 7-D system (Eq. 24) is
    not among the six of the non-autonomous state, so these are the paper's
    "two largest except of zero exponent".
    """
    if spectrum_method(engine.capabilities) is None:
        return None
    spec = lyapunov_spectrum(engine, x0=np.asarray(x0, float), t0=t0,
                             t_transient=t0 if t_transient is None else t_transient, t_end=t_end)
    return tuple(float(v) for v in spec.exponents[:k])  # descending


def observable(name: str, x: np.ndarray, params) -> np.ndarray:
    """An observable of states (..., 6): a state component (angles wrapped into (-π, π]), or
    yO2/yO3/yO4/xO4 in units of l1.

    y_O4 (Fig. 4's axis) = -(cos ψ1 + λ2 cos ψ2 + λ3 cos ψ3), the tip's height
    relative to O1 (world y up).
    """
    x = np.asarray(x, float)
    if name in STATE_NAMES:
        v = x[..., STATE_NAMES.index(name)]
        return wrap_angle(v) if name.startswith("psi") else v
    if name in ("yO2", "yO3", "yO4"):  # O_{i+1} is the end of rod i
        return points(params, x)[..., int(name[2]) - 2, 1]
    if name == "xO4":
        return points(params, x)[..., 2, 0]
    raise ValueError(f"observable {name!r}: unknown (known: {', '.join(OBSERVABLES)})")
