"""Section 5's transitions located on one engine: by continuation where it has a usable flow,
by the bifurcation sweep's classifier where it has not (``mbxval dynamics``).

The transitions (:data:`TRANSITIONS`) are those continuation finds on the reference over
q1 ∈ [0.75, 0.7885] (``reports/figures/README.md``, "What the branches are"): the 6d orbit's
fold, blue's Neimark-Sacker point, the 2-impact orbit's grazing, the period-5 fold and grazing,
the period-7 window's Neimark-Sacker point and fold.  Each is located in a window around the
reference's value, from the reference's orbit at the window's start (:func:`reference_orbit`:
Newton shooting after a transient from a scenario's x0, Section 5's solutions, walked to the
start by the reference's continuation).

How an engine is treated is read off its declarations (:func:`engine_plan`), never its name:

* a rigid wall whose impacts are *located* (event-driven) and a tangent map (variational, or
  the perturbation tangent of restarts): **continuation** (:func:`locate_by_continuation`,
  shooting and pseudo-arclength of :mod:`..continuation`, each transition located to
  ``locate_tol``) with its Floquet multipliers there; on a perturbation tangent the cell first
  measures its map's noise (:func:`~..continuation.orbits.map_noise`: an error-controlled
  integrator's map is smooth only piecewise) and shoots and differences at what that noise
  allows (:func:`~..continuation.orbits.noise_settings`);
* a compliant wall (``Engine.dynamics_compliance``, else ``Engine.compliance``: the option and
  its values from soft to stiff) with
  located events: continuation at each of its stiffnesses, and the fitted order of convergence
  of the value to the rigid one against the contact time (:func:`convergence_order`);
* impacts resolved only within a time step (``capabilities.impacts == "stepped"``): the period
  map is not differentiable at the step's resolution (an impact moves by whole steps), so a
  perturbation tangent of step 1e-5 is no tangent: **sweep** (:func:`locate_by_sweep`, the
  classifier of ``mbxval bifurcation`` on a grid over the window, bisected).
"""
from __future__ import annotations

import dataclasses
import math
import time
from contextlib import nullcontext
from dataclasses import dataclass

import numpy as np

from mbxval.engines import get_engine, spectrum_method
from mbxval.reference import clock, load_scenario

from ...analysis.calibration import order_band
from .._execution import SweepOptions
from .._metering import counted_periods, uncounted
from ..continuation.continuation import ContinuationSettings, continuation, scenario_seed
from ..continuation.orbits import (
    PERTURBATION_RUNS,
    OrbitSettings,
    PeriodMaps,
    newton_orbit,
    orbit_measures,
    period_map,
    probed_settings,
)
from ..continuation.records import BranchSeed, complex_pairs

__all__ = ["TransitionSpec", "TRANSITIONS", "QUICK", "transition_spec", "engine_plan", "reference_orbit",
           "cell_periods", "OverBudget",
           "locate_by_continuation", "locate_by_sweep", "locate", "convergence_order"]


@dataclass(frozen=True)
class TransitionSpec:
    """One transition of Section 5 and the window it is located in.

    key: its name in the matrix; orbit, kind (as ``mbxval continuation``: fold,
    neimark-sacker, grazing, period-doubling); period: of the orbit in forcing periods;
    reference: the reference's committed value (``reports/figures/README.md``), which sets the
    window; seed: the scenario whose x0, after ``transient`` periods at q1 = ``seed_value``, is
    on the orbit; start: the q1 where every engine starts (the reference's orbit there);
    direction: from start towards the transition ('down' or 'up'); width: the window beyond the
    reference's value; step: the continuation's largest parameter step.
    """

    key: str
    orbit: str
    kind: str
    period: int
    reference: float
    seed: str
    seed_value: float
    transient: int
    start: float
    direction: str
    width: float
    step: float

    def window(self, reach: float = 0.0) -> tuple[float, float]:
        """[lo, hi] from the start past the reference's value by ``width`` (and ``reach``)."""
        far = self.reference + (-1.0 if self.direction == "down" else 1.0) * (self.width + reach)
        return (min(far, self.start), max(far, self.start))


#: Section 5's transitions over q1 in [0.75, 0.7885] (reference values: continuation on the
#: reference, ``reports/figures/README.md``)
TRANSITIONS = (
    TransitionSpec("6d fold", "6d", "fold", 1, 0.788307729, "paper-q07885-table1-6d",
                   0.788315, 300, 0.788315, "down", 1e-5, 5e-6),
    TransitionSpec("blue NS", "blue", "neimark-sacker", 1, 0.788263654, "paper-q07885-blue",
                   0.78828, 300, 0.78828, "down", 1.5e-5, 5e-6),
    TransitionSpec("2-impact grazing", "2-impact", "grazing", 1, 0.765127852, "paper-q07885-red",
                   0.7885, 300, 0.76520, "down", 5e-5, 2e-5),
    TransitionSpec("period-5 fold", "period-5", "fold", 5, 0.769969840, "paper-q07885-red",
                   0.767, 2000, 0.76990, "up", 5e-5, 1e-5),
    TransitionSpec("period-5 grazing", "period-5", "grazing", 5, 0.765661144, "paper-q07885-red",
                   0.767, 2000, 0.76580, "down", 5e-5, 2e-5),
    TransitionSpec("period-7 NS", "period-7", "neimark-sacker", 7, 0.753701710,
                   "paper-q07885-red", 0.754, 2000, 0.75380, "down", 5e-5, 2e-5),
    TransitionSpec("period-7 fold", "period-7", "fold", 7, 0.754300168, "paper-q07885-red",
                   0.754, 2000, 0.75425, "up", 3e-5, 1e-5),
)

#: what ``--quick`` locates: the 6d fold and blue's Neimark-Sacker point
QUICK = ("6d fold", "blue NS")


#: a sweep's periods per value: the transient, then at most this many classified
SWEEP_TRANSIENT, SWEEP_PERIODS = 50, 100
#: the sweep's refinement: about this many bisections of the bracket (window / points to
#: sweep_tol 1e-6 over the windows of TRANSITIONS)
SWEEP_REFINE = 3
def cell_periods(spec: TransitionSpec, plan: dict, *, sweep_points: int = 12) -> float:
    """The forcing periods a sweep cell of ``spec`` integrates: (points + SWEEP_REFINE) ×
    (SWEEP_TRANSIENT + SWEEP_PERIODS), for the estimate that decides before it runs whether its
    budget can hold it, and for the projection it makes as it runs (:class:`OverBudget`; a
    continuation cell projects its own from the reference's work)."""
    if plan["method"] != "sweep":
        raise ValueError(f"cell_periods: a {plan['method']} cell projects its own cost")
    return (sweep_points + SWEEP_REFINE) * (SWEEP_TRANSIENT + SWEEP_PERIODS)


class OverBudget(BaseException):
    """A cell's projected time past its budget (raised by :func:`_projection`; a
    BaseException, as the clock's deadline: no corrector, shooting or sweep swallows it)."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


def _projection(work: dict | None, budget: float, t0: float):
    """The watch (:func:`~.._metering.counted_periods`) that ends a cell whose projected time
    exceeds ``budget``: the seconds so far plus the work left -- ``work``, periods by kind
    ('flow', 'tangent') still to run: of a continuation cell, those the reference's own
    location of the transition through its perturbation tangent integrated (the same
    shooting, continuation and location steps); of a sweep cell, its points' periods
    (:func:`cell_periods`) -- at the cell's own measured seconds per period of each kind.  A
    cost is measured on the calls after each kind's first, whose time may hold the engine's
    construction; from the first call alone a projection must exceed twice the budget (a
    period-5 tangent map of a slow engine takes a minute: the second would spend the budget
    to learn what the first says).  A kind not yet measured is costed from the other by their
    runs per period (a tangent map's 13 runs of the flow), until it is."""
    def watch(tally):
        if not work:
            return
        rates, margin = {}, 1.0
        for k in ("flow", "tangent"):
            m = tally[k]
            if m["periods"] > 0:
                rates[k] = m["seconds"] / m["periods"]
        if not rates:   # first calls only
            for k in ("flow", "tangent"):
                if tally[k]["calls"]:
                    periods, seconds = tally[k]["first"]
                    rates[k], margin = seconds / max(periods, 1e-300), 2.0
        if not rates:
            return
        runs = tally["tangent"]["runs"] or PERTURBATION_RUNS["central"]
        if "flow" not in rates:
            rates["flow"] = rates["tangent"] / runs
        if "tangent" not in rates:
            rates["tangent"] = rates["flow"] * runs
        spent, left, how = time.perf_counter() - t0, 0.0, []
        for kind, total in work.items():
            rest = max(total - tally[kind]["done"], 0.0)
            if rest <= 0:
                continue
            left += rates[kind] * rest
            how.append(f"{rates[kind]:.2g} s per period of a "
                       f"{'tangent map' if kind == 'tangent' else 'run'} × {rest:.0f} periods")
        if spent + left > margin * budget:
            raise OverBudget(f"stopped after {spent:.0f} s: projected {spent + left:.0f} s "
                             f"({' and '.join(how)} still to run) over its budget of {budget:g} s")
    return watch


def transition_spec(key: str) -> TransitionSpec:
    """The transition of :data:`TRANSITIONS` named ``key`` (ValueError naming the known ones)."""
    for spec in TRANSITIONS:
        if spec.key == key:
            return spec
    raise ValueError(f"transition: unknown {key!r} (known: {', '.join(t.key for t in TRANSITIONS)})")


def engine_plan(name: str) -> dict:
    """How engine ``name`` is studied, from its declarations: method 'continuation' (a located
    rigid or compliant wall with a tangent map) or 'sweep' (impacts stepped, or no tangent), the
    tangent, the options its maps run at (``Engine.dynamics_options``), and for a compliant
    wall its stiffness option and values (``Engine.dynamics_compliance``, else
    ``Engine.compliance``) with each value's options (``rungs``, ``Engine.dynamics_rung``)."""
    cls = get_engine(name)
    caps = cls.capabilities_at(cls.dynamics_options)
    tangent = spectrum_method(caps)
    flow = tangent is not None and caps.impacts == "located"
    why = ("" if flow else
           "impacts resolved within a time step: the period map moves by whole steps, no tangent"
           if caps.impacts != "located" else "no tangent map (no variational equations, no restart)")
    plan = {"engine": name, "method": "continuation" if flow else "sweep", "tangent": tangent,
            "impacts": caps.impacts, "contact": list(caps.contact), "why_sweep": why,
            "compliant": cls.compliance is not None, "setting": None, "values": [],
            "rungs": [], "options": dict(cls.dynamics_options)}
    comp = cls.dynamics_compliance or cls.compliance
    if comp is not None:
        plan["setting"], plan["values"] = comp[0], [float(v) for v in comp[1]]
        plan["rungs"] = [cls.dynamics_rung(v) for v in plan["values"]]
    return plan


def reference_orbit(spec: TransitionSpec, *, settings: OrbitSettings | None = None) -> dict:
    """The reference's orbit at ``spec.start``: {state, period, multipliers}.

    A transient of ``spec.transient`` periods from the seed scenario's x0 at ``spec.seed_value``
    and Newton shooting of period ``spec.period``, then (start elsewhere) the reference's
    continuation walks the orbit to ``spec.start`` (a range end is always a point of the branch).
    """
    settings = settings or OrbitSettings()
    sc = load_scenario(spec.seed)
    seed = scenario_seed(sc.with_params(q1=spec.seed_value), transient=spec.transient,
                         period=spec.period, settings=settings)
    if spec.seed_value != spec.start:
        lo, hi = sorted((spec.seed_value, spec.start))
        d = "down" if spec.start < spec.seed_value else "up"
        res = continuation(sc, lo=lo, hi=hi, seeds=[seed], directions=(d,),
                           settings=ContinuationSettings(orbit=settings, step=(hi - lo) / 10,
                                                         first_step=1.0, max_points=200,
                                                         switch_period_doubling=False))
        pts = [p for b in res.branches for p in b.points if p.value == spec.start]
        if not pts:
            raise RuntimeError(f"{spec.key}: the reference's branch from {spec.seed} at "
                               f"q1 = {spec.seed_value} does not reach start {spec.start}")
        seed = BranchSeed(label=spec.orbit, value=spec.start, state=tuple(pts[0].state),
                          period=spec.period, origin="reference")
    sh = newton_orbit(sc.with_params(q1=spec.start).params, seed.state, spec.period, settings)
    if not sh.converged:
        raise RuntimeError(f"{spec.key}: Newton shooting on the reference at q1 = {spec.start} "
                           f"did not converge ({sh.message})")
    return {"state": [float(v) for v in sh.x], "period": spec.period}


def _scenario(spec: TransitionSpec):
    return load_scenario(spec.seed).with_params(q1=spec.start)


def _test_function(spec, params, sh, settings, maps) -> float:
    """The kind's test function at a converged orbit, positive on the orbit's side: 1 - |μ|max
    (Neimark-Sacker: linear in q1), 1 - μ (fold: the largest real multiplier, ∝ sqrt|q1 - q*|),
    the gap margin or smallest impact rate (grazing: linear)."""
    mu = np.linalg.eigvals(sh.monodromy)
    if spec.kind == "neimark-sacker":
        return float(1.0 - np.abs(mu).max())
    if spec.kind == "fold":
        return float(1.0 - np.max(mu.real[np.abs(mu.imag) < 1e-9], initial=-1.0))
    m = orbit_measures(params, sh.x, spec.period, settings, maps=maps)
    return float(min(m.gap_margin, m.min_impact_speed or math.inf))


#: how far off a compliant wall's predicted move may be (:func:`_predicted_start`): the test
#: function's extrapolation from the start put MuJoCo's blue NS 1.17, 1.49 and 2.02 times as
#: far as it was located at contact times 1e-3, 2e-3, 3e-3, and its 6d fold 8.3 to 2.7 times
#: (a fold starts at the start: only its far end matters; reports/dynamics/mujoco); the range
#: searched runs from the move over this factor to the move times it
PREDICTION_SPREAD = 3.0


def _predicted_range(move: float) -> tuple[float, float]:
    """(near, far): the predicted move's range, ``move`` over and times
    :data:`PREDICTION_SPREAD` (for a negative move, the move times it is the nearer)."""
    return tuple(sorted((move / PREDICTION_SPREAD, move * PREDICTION_SPREAD)))


def _window(spec, start, move) -> tuple[float, float]:
    """[lo, hi] of a continuation from ``start``: to the far end of the predicted range
    (:func:`_predicted_range`) and the width past it (``move`` 0: the spec's own window)."""
    towards = -1.0 if spec.direction == "down" else 1.0
    far = _predicted_range(move)[1]
    return tuple(sorted((start, spec.reference + towards * (far + spec.width))))


#: forcing periods of a compliant wall's own flow from the reference's orbit at start when Newton
#: shooting from it does not converge (:func:`_settled`), a choice, not a derived number: the
#: orbit at start attracts, slowly near a transition (a multiplier of 0.95 shrinks the distance
#: by 0.006 over 100 periods, one of 0.99 by 0.37).  (An ad hoc run, not reproduced by a
#: test: MuJoCo at contact time 3e-3 on blue at 0.78828 starts 1.3e-2 from its orbit, where
#: Newton wandered; after 100 periods the residual was 4.3e-4 and Newton converged in three
#: steps.)
SETTLE_PERIODS = 100


def _settled(spec, params, x, settings, maps) -> np.ndarray:
    """The state ``SETTLE_PERIODS`` × the orbit's period after ``x`` on the engine's maps: the
    orbit at start is an attractor of every engine near the reference's (its multipliers
    below one there), so its flow brings a start too far for Newton into its reach."""
    try:
        ev = period_map(params, x, SETTLE_PERIODS * spec.period, settings, variational=False,
                        maps=maps)
    except Exception:   # the flow stopped: no better start than the reference's
        return x
    return np.asarray(ev.x_end, float) if ev.ok else x


def _predicted_start(spec, maps, orbit, settings) -> tuple[float, list, float, list | None]:
    """Where a compliant wall's continuation starts, its state there, how far its transition
    is predicted to lie from the reference's (signed: positive in the transition's direction),
    and the engine's orbit at the spec's start (None where Newton did not find it).

    The transition moves with the wall's contact time; its predicted move is the reference's
    distance start -> transition times (ratio - 1), the ratio of the test functions at start
    (engine over reference, :func:`_test_function`; squared for a fold, whose test function
    vanishes like sqrt|q1 - q*|).  The test function is linear (a fold's square root) only
    near the transition, so a far transition's move is known to a factor
    :data:`PREDICTION_SPREAD` only: the continuation starts on the engine's orbit at the near
    end of that range (the move over the spread, less the window's width), reached by Newton
    shooting from its orbit at start instead of walking there, and its window reaches the far
    end (the move times the spread, :func:`_window`).  An engine's orbit already past a
    Neimark-Sacker point or a grazing at start (its test function negative there: the
    transition moved against the direction, beyond the start) has a negative move, and its
    range lies beyond the start.  A fold's continuation starts at the start itself, on the
    engine's orbit there: a start past the fold is on the branch beyond it, where no fold lies
    ahead (Drake and Exudyn's penalty wall at k = 1e6: a window missed a fold the walk
    reaches); its ratio is never negative (no orbit past a fold).
    The engine's orbit at start is shot from the reference's, and where that does not
    converge from the state :data:`SETTLE_PERIODS` of the engine's flow later
    (:func:`_settled`: a soft wall's orbit may lie beyond Newton's reach of the rigid one).
    """
    params = _scenario(spec).params
    x = np.asarray(orbit["state"], float)
    tests, xs = [], []
    for m in (maps, PeriodMaps(_scenario(spec))):
        with (uncounted() if m is not maps else nullcontext()):   # the cell's work is the engine's
            sh = newton_orbit(params, x, spec.period, settings, maps=m)
            if not sh.converged and m is maps:
                sh = newton_orbit(params, _settled(spec, params, x, settings, maps),
                                  spec.period, settings, maps=maps)
            if not sh.converged:
                return spec.start, list(x), 0.0, None
            tests.append(_test_function(spec, params, sh, settings, m))
        xs.append(sh.x)
    e, r = tests
    home = list(xs[0])
    if not (r > 0 and (e > 0 or (e < 0 and spec.kind != "fold"))):
        return spec.start, home, 0.0, home
    ratio = e / r if spec.kind != "fold" else (e / r) ** 2
    towards = -1.0 if spec.direction == "down" else 1.0
    move = (ratio - 1.0) * abs(spec.start - spec.reference)
    near = _predicted_range(move)[0]
    start = spec.reference + towards * (near - spec.width)
    if spec.kind == "fold" or (e > 0 and towards * (start - spec.start) <= 0):
        return spec.start, home, move, home   # begin at the start
    sh = newton_orbit(_scenario(spec).with_params(q1=start).params, xs[0], spec.period,
                      settings, maps=maps)
    if not sh.converged:
        return spec.start, home, move if e > 0 else 0.0, home
    return float(start), list(sh.x), move, home


def locate_by_continuation(spec: TransitionSpec, engine: str, options: dict, orbit: dict, *,
                           settings: OrbitSettings | None = None, locate_tol: float = 1e-8,
                           predict: bool = False, max_points: int = 60) -> dict:
    """The transition on ``engine`` by continuation from the reference's ``orbit`` at start.

    Continues the period-k orbit in the transition's direction over its window (with ``predict``,
    from the engine's orbit near its predicted value, :func:`_predicted_start`: a compliant
    wall's transition moves with its contact time; where nothing is located from there, once
    more from the engine's orbit at the start, over the whole predicted range) and returns
    the first located bifurcation of the kind: value,
    precision (the located bracket's width), Floquet multipliers there.  A perturbation
    tangent's cell first measures the engine's map noise at the start (:func:`probed_settings`;
    ``noise``) and shoots and differences at what it allows (``newton_tol``, ``tangent_eps``).
    """
    settings = settings or OrbitSettings()
    maps = PeriodMaps(_scenario(spec), engine, options)
    settings, noise = probed_settings(settings, _scenario(spec).params, orbit["state"],
                                      spec.period, maps=maps)
    start, state, move, home = (_predicted_start(spec, maps, orbit, settings) if predict
                                else (spec.start, orbit["state"], 0.0, None))
    # from the predicted start, then (nothing located there) walking from the spec's start:
    # a shot far from the start may land on another branch (MuJoCo at contact time 3e-3: from
    # its shot 7.4e-4 below blue's start no NS, from the start 0.7871631, reports/dynamics/mujoco)
    tries = [(start, state)] + ([(spec.start, home)] if home is not None and start != spec.start
                                else [])
    missed = []
    for start, state in tries:
        res, (lo, hi) = _continue(spec, engine, options, start, state, move, settings, noise,
                                  locate_tol, max_points)
        bifs = [b for br in res.branches for b in br.bifurcations if b.kind == spec.kind]
        out = {"window": [lo, hi], "start": float(start),
               "points": sum(len(b.points) for b in res.branches),
               "tangent": res.settings.get("tangent"), "integrator": res.settings.get("integrator"),
               "noise": noise, "newton_tol": settings.newton_tol, "tangent_eps": settings.tangent_eps}
        turned = _turning_point(res, spec.direction) if not bifs and spec.kind == "fold" else None
        if turned is not None:
            return {**out, **turned, "message": turned["message"] + "".join(f"; {m}" for m in missed)}
        if bifs:
            b = min(bifs, key=lambda b: abs(b.value - start))
            return {**out, "status": "ok", "value": float(b.value), "precision": float(b.precision),
                    "multipliers": complex_pairs(b.multipliers),
                    "critical_abs": None if b.critical is None else float(abs(complex(b.critical))),
                    "message": b.detail + "".join(f"; {m}" for m in missed)}
        ends = "; ".join(f"{e['reason']} at {e['value']:.8f}" for b in res.branches for e in b.ends)
        skipped = "; ".join(s["reason"] for s in res.skipped)
        missed.append(f"no {spec.kind} in [{lo:.7f}, {hi:.7f}] from {start:.7f}" +
                      (f" (branch: {ends})" if ends else "") +
                      (f" (seed: {skipped})" if skipped else ""))
    return {**out, "status": "not located", "value": None, "message": "; ".join(missed)}


def _continue(spec, engine, options, start, state, move, settings, noise, locate_tol,
              max_points):
    """The continuation of one cell from (``start``, ``state``) over its window
    (:func:`_window`), stopping at the first located bifurcation of the kind."""
    lo, hi = _window(spec, start, move)
    step = max(spec.step, (hi - lo) / 6.0)
    seed = BranchSeed(label=spec.orbit, value=start, state=tuple(state),
                      period=spec.period, origin="reference")
    res = continuation(_scenario(spec).with_params(q1=start), lo=lo, hi=hi, seeds=[seed],
                       directions=(spec.direction,), engine=engine, options=options,
                       settings=ContinuationSettings(orbit=settings, step=step, first_step=1.0,
                                                     max_points=max_points, locate_tol=locate_tol,
                                                     switch_period_doubling=False,
                                                     max_period=spec.period,
                                                     stop_at=(spec.kind,),
                                                     noise=noise))
    return res, (lo, hi)


def _turning_point(res, direction: str) -> dict | None:
    """A fold the detector passed (a branch that goes beyond the window's start and comes back
    within the window, with no sign change caught between its points): the extreme orbit in
    the direction, its precision the larger distance to its two neighbours."""
    for br in res.branches:
        pts = sorted(br.points, key=lambda p: p.s)
        vals = [p.value * (1.0 if direction == "up" else -1.0) for p in pts]
        i = max(range(len(vals)), key=vals.__getitem__)
        if 0 < i < len(pts) - 1:
            p = pts[i]
            prec = max(abs(p.value - pts[i - 1].value), abs(p.value - pts[i + 1].value))
            return {"status": "ok", "value": float(p.value), "precision": float(prec),
                    "multipliers": complex_pairs(p.multipliers), "critical_abs": None,
                    "message": "turning point of the branch (its extreme orbit; the fold "
                               "detector caught no sign change between its points)"}
    return None


def locate_by_sweep(spec: TransitionSpec, engine: str, options: dict, orbit: dict, *,
                    points: int = 12, tol: float = 1e-6, periods: int = SWEEP_PERIODS,
                    transient: int = SWEEP_TRANSIENT) -> dict:
    """The transition on ``engine`` by the sweep's classifier (:func:`..sweeps.bifurcation.
    bifurcation`): a chain of ``points`` values over the window from the reference's orbit at
    start, each ``transient`` + up to ``periods`` periods; the transition nearest the start
    bisected to ``tol``.  What a sweep sees is the end of an attractor, not the bifurcation: a
    Neimark-Sacker point late or early by the slow convergence around it (Section 5's table)."""
    from ..sweeps.bifurcation import BifurcationSettings, bifurcation
    lo, hi = spec.window(3 * spec.width)
    res = bifurcation(_scenario(spec), lo=lo, hi=hi, points=points,
                      seeds=[np.asarray(orbit["state"], float)], directions=(spec.direction,),
                      engine=engine, options=options,
                      settings=BifurcationSettings(transient=transient, first_transient=transient,
                                                   periods=periods, refine=tol),
                      run=SweepOptions(workers=1, progress=False))
    trs = list(res.refined or res.transitions)
    out = {"window": [lo, hi], "points": len(res.points)}
    if not trs:
        kinds = sorted({p.kind for p in res.points})
        return {**out, "status": "not located", "value": None,
                "message": f"no transition in [{lo:.7f}, {hi:.7f}] (points: {', '.join(kinds)})"}
    t = min(trs, key=lambda t: abs(t.value - spec.start))
    return {**out, "status": "ok", "value": float(t.value),
            "precision": float(abs(t.between[1] - t.between[0])), "multipliers": None,
            "critical_abs": None, "message": f"{t.kind}: {t.from_} -> {t.to}"}


def locate(task: dict) -> dict:
    """One cell of the study (a sweep task: picklable dict in, record out): ``task`` has spec
    (key), engine, options, method, orbit, budget (seconds; the named status 'time budget
    exceeded' past it), and the locators' settings."""
    spec = transition_spec(task["transition"])
    t0 = time.perf_counter()
    tally = {"periods": math.nan}   # until the count starts
    base = {"engine": task["engine"], "transition": spec.key, "orbit": spec.orbit,
            "kind": spec.kind, "method": task["method"], "options": dict(task["options"]),
            "setting_value": task.get("setting_value"), "estimate": task.get("estimate")}
    work = task.get("work")
    if task["method"] == "sweep" and task["engine"] != "reference":
        sw = task.get("sweep", {})
        work = {"flow": cell_periods(spec, {"method": "sweep"},
                                     sweep_points=sw.get("points", 12))}
    watch = _projection(work, task["budget"], t0)
    try:
        with clock.deadline(task["budget"], f"{task['engine']} {spec.key} budget"), \
                counted_periods(watch) as tally:
            if task["method"] == "continuation":
                rec = locate_by_continuation(spec, task["engine"], task["options"], task["orbit"],
                                             settings=OrbitSettings(**task.get("orbit_settings", {})),
                                             locate_tol=task.get("locate_tol", 1e-8),
                                             predict=task.get("predict", False))
            else:
                rec = locate_by_sweep(spec, task["engine"], task["options"], task["orbit"],
                                      **task.get("sweep", {}))
    except clock.WallClockExpired:
        rec = {"status": "time budget exceeded", "value": None,
               "message": f"over its budget of {task['budget']:g} s"}
    except OverBudget as exc:
        rec = {"status": "over budget", "value": None, "message": exc.message}
    except Exception as exc:  # an engine failing in the window: the cell's reason
        rec = {"status": "failed", "value": None, "message": f"{type(exc).__name__}: {exc}"}
    rec.setdefault("precision", None)
    rec.setdefault("multipliers", None)
    rec.setdefault("critical_abs", None)
    done = {k: tally[k]["done"] for k in ("flow", "tangent")} if "flow" in tally else None
    return {**base, **rec, "periods": tally["periods"], "work": done,
            "wall_time": time.perf_counter() - t0}


def convergence_order(contact_times, values, rigid: float) -> dict:
    """The order p of |value(T_c) - rigid| ∝ T_c^p over the compliant wall's contact times, with
    its interval (:func:`~mbxval.comparisons.analysis.calibration.order_band`: the fit's 95 %
    interval plus the bend of the local orders); nan where fewer than two values are finite and
    non-zero."""
    pairs = [(t, abs(v - rigid)) for t, v in zip(contact_times, values)
             if t is not None and v is not None and math.isfinite(v) and abs(v - rigid) > 0]
    if len(pairs) < 2:
        return {"order": math.nan, "band": math.nan, "order_ci95": math.nan, "points": len(pairs),
                "monotonic": None}
    pairs.sort()
    b = order_band([p[0] for p in pairs], [p[1] for p in pairs])
    d = [p[1] for p in pairs]
    b["monotonic"] = bool(all(x < y for x, y in zip(d, d[1:])))
    return {k: (v if not isinstance(v, float) or math.isfinite(v) else math.nan)
            for k, v in b.items()}


def describe_spec(spec: TransitionSpec) -> dict:
    return dataclasses.asdict(spec)
