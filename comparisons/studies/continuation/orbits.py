"""Periodic orbits of the impacting pendulum as fixed points of the period map (shooting).

The forced system is non-autonomous with period T = 2π/ω1 (Eq. 8); the
stroboscopic period map P(x) = x(t0 + T) from x(t0) = x, t0 = 0 (the
section phase of Fig. 4), and a period-k orbit is a fixed point of P^k.
Everything here runs on an engine through the engine protocol
(:class:`PeriodMaps`: :func:`mbxval.engines.make_engine` at the map's parameter
values, its run options DOPRI5 at a tight ``rtol`` -- an engine without DOPRI5
takes its own default integrator at that ``rtol`` --, every impact located and
mapped by the engine's own rule): :meth:`Engine.flow` for the state alone, and
:meth:`Engine.tangent` for the monodromy matrix DP^k -- the variational matrix Φ
(Eq. 26-27, Müller's saltation matrices Eq. 32-35 at each impact) where the engine
declares it (the reference), else the perturbation tangent (central differences
of restarts, :class:`~mbxval.engines.PerturbationTangent`, step
``OrbitSettings.tangent_eps``).  Newton shooting solves P^k(x) - x = 0 with it, and
its eigenvalues are the Floquet multipliers.  The 7th exponent of the autonomous
7-D system (Eq. 24, the phase ω1 t) is not among the six of the section map.
The default is the reference engine (every function's ``maps=None``).

Besides the multipliers, an orbit is measured from a sampled run
(:func:`orbit_measures`): impacts per period, the smallest pre-impact gap rate
|dh_i/dt| of its impacts (zero at grazing), and its *gap margin*: the smallest
local minimum, over the orbit, of a gap h_i (Eq. 36) that is not an impact of
that constraint, i.e. how close a point that does not hit comes to the wall
(zero at grazing from the other side).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from mbxval.engines import make_engine, spectrum_method
from mbxval.reference.params import NONDIM_FIELDS, NondimParams, ParameterError
from mbxval.reference.results import SimulationError
from mbxval.reference.scenario import Scenario, scenario_from_params

from .._metering import metered

__all__ = ["OrbitSettings", "PeriodMaps", "MapEval", "Shooting", "OrbitMeasures", "period_map",
           "PERTURBATION_RUNS", "TANGENT_CURVATURE", "NOISE_STEP", "map_noise", "noise_settings", "probed_settings",
           "newton_orbit", "param_derivative", "orbit_measures", "multipliers", "angle_residual",
           "with_value"]


@dataclass(frozen=True)
class OrbitSettings:
    """Numbers of the shooting (non-dimensional units).

    rtol (atol = rtol / 10), event_tol: the run options of every period map (DOPRI5 on
    the reference; :meth:`run_options`); newton_tol: max-norm residual |P^k(x) - x|
    (angles modulo 2π) of a converged orbit; newton_max: iterations at most; fd_step:
    the central-difference step of the parameter derivative ∂P^k/∂p (absolute, in the
    parameter's units); samples_per_period: samples of the run that measures the gap
    margin (the gaps between samples are cubic Hermite interpolants of h_i and dh_i/dt,
    so a minimum is accurate to O(step^4)).

    tangent: how DP^k is computed: 'variational', 'perturbation' or None (the engine's
    best, :func:`mbxval.engines.spectrum_method`: variational where declared);
    tangent_eps, tangent_scheme: the perturbation tangent's step (absolute, on each
    state component) and differences.  Central differences (13 runs per map) are off by
    their truncation ε²/6 |∂³P/∂x³| plus at most δ/ε, δ the period map's own error; on
    the blue orbit |∂³P/∂x³| reaches ~1.4e3 through its impacts and Pinocchio's δ is
    ~2e-13 at rtol 1e-12, so ε = (3δ / |∂³P|)^(1/3) ≈ 1e-5 minimises that bound (~4e-8;
    measured: 2.3e-8 at 1e-5, 2.3e-6 at 1e-4).  Forward differences (7 runs) are off by
    ε/2 |∂²P| + 2δ/ε: no better than ~3e-6 at any ε (measured: 3.5e-6 at ε = 1e-7).  A
    noisier map (an engine's own error control) raises ε and newton_tol to what its
    measured noise allows (:func:`map_noise`, :func:`noise_settings`).
    """

    rtol: float = 1e-12
    newton_tol: float = 1e-10
    newton_max: int = 15
    fd_step: float = 1e-6
    samples_per_period: int = 200
    event_tol: float = 1e-12
    tangent: str | None = None
    tangent_eps: float = 1e-5
    tangent_scheme: str = "central"

    def __post_init__(self):
        for name in ("rtol", "newton_tol", "fd_step", "event_tol", "tangent_eps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")
        for name in ("newton_max", "samples_per_period"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: must be at least 1, got {getattr(self, name)!r}")
        if self.tangent not in (None, "variational", "perturbation"):
            raise ValueError(f"tangent: expected 'variational', 'perturbation' or None, "
                             f"got {self.tangent!r}")
        if self.tangent_scheme not in ("forward", "central"):
            raise ValueError(f"tangent_scheme: expected 'forward' or 'central', "
                             f"got {self.tangent_scheme!r}")

    def run_options(self) -> dict:
        """The scenario run options of every period map: DOPRI5 at ``rtol``, atol = rtol / 10,
        events to ``event_tol`` (an engine without DOPRI5 runs its default integrator at them;
        an engine option given to :class:`PeriodMaps` overrides them)."""
        return {"integrator": "dopri5", "rtol": self.rtol, "atol": 0.1 * self.rtol,
                "event_tol": self.event_tol}


#: the start state of the scenario :class:`PeriodMaps` builds from bare parameters: every rod
#: pointing up, clear of any wall below the pivot (the maps start from their own states)
_UPRIGHT = (math.pi, math.pi, math.pi, 0.0, 0.0, 0.0)
#: engines a :class:`PeriodMaps` keeps (one per parameter value and run options)
_CACHE = 16


class PeriodMaps:
    """The engine a study's period maps run on, at any values of the parameters.

    ``make_engine(engine, scenario', **options)`` (:mod:`mbxval.engines`), where scenario'
    is ``scenario`` with the map's non-dimensional parameters and the run options of the
    :class:`OrbitSettings` (:meth:`OrbitSettings.run_options`); ``options`` override those
    (e.g. ``{"rtol": 1e-10}``, or an engine's own settings).  ``scenario`` None: a scenario
    made from the parameters alone (:func:`~mbxval.reference.scenario.scenario_from_params`),
    for callers that have only parameters.  Engines are kept per parameter values and run
    options (a continuation returns to the same values: the parameter derivative, the orbit's
    measures); an engine whose options are bad raises its
    :class:`~mbxval.engines.plumbing.EngineOptionError` at the first map.
    """

    def __init__(self, scenario: Scenario | None = None, engine: str = "reference",
                 options: dict | None = None):
        self.scenario = scenario
        self.engine = str(engine)
        self.options = dict(options or {})
        self._engines: dict = {}
        self._bases: dict = {}   # run options -> the scenario with them

    def at(self, params: NondimParams, settings: OrbitSettings | None = None):
        """The engine at ``params`` with the run options of ``settings``."""
        settings = settings or OrbitSettings()
        run = settings.run_options()
        key = (params, tuple(sorted(run.items())))
        eng = self._engines.get(key)
        if eng is None:
            base = self._bases.get(key[1])
            if base is None:
                base = self.scenario or scenario_from_params(params, _UPRIGHT, name="orbit")
                base = self._bases[key[1]] = base.with_run(**run)
            changes = {f: getattr(params, f) for f in NONDIM_FIELDS
                       if getattr(params, f) != getattr(base.params, f)}
            sc = base.with_params(**changes) if changes else base
            if len(self._engines) >= _CACHE:
                self._engines.clear()
            eng = self._engines[key] = make_engine(self.engine, sc, **self.options)
        return eng

    def tangent_method(self, params: NondimParams, settings: OrbitSettings | None = None):
        """The tangent map the maps use at ``params``: ``settings.tangent``, else the engine's best
        (:func:`~mbxval.engines.spectrum_method`); None if the engine offers none."""
        settings = settings or OrbitSettings()
        return settings.tangent or spectrum_method(self.at(params, settings).capabilities)

    def describe(self, params: NondimParams, settings: OrbitSettings | None = None) -> dict:
        """What the maps run at ``params``: engine, options, integrator (its error law: line,
        setting and value, and the options scaled with it) and tangent (method, and the
        perturbation's step and differences)."""
        settings = settings or OrbitSettings()
        eng = self.at(params, settings)
        try:
            law = eng.error_law()
            integrator = ", ".join([law.line, f"{law.setting} {law.value:g}"]
                                   + [f"{n} {v:g}" for n, v in law.coupled])
        except Exception as exc:  # an engine without a law: only the description lacks it
            integrator = f"unknown ({exc})"
        method = self.tangent_method(params, settings)
        tangent = {"method": method}
        if method == "perturbation":
            tangent.update(eps=settings.tangent_eps, scheme=settings.tangent_scheme)
        return {"engine": self.engine, "options": dict(self.options), "integrator": integrator,
                "tangent": tangent}


#: the maps of callers that give parameters only: the reference engine
_REFERENCE = PeriodMaps()

#: runs per period of a perturbation tangent map, by its differences: the nominal run and
#: ±ε along six directions (central), or +ε (forward)
PERTURBATION_RUNS = {"central": 13, "forward": 7}


#: |∂³P/∂x³| on the blue orbit through its impacts (measured; :class:`OrbitSettings`): the
#: scale of the central perturbation tangent's truncation error ε²/6 |∂³P|
TANGENT_CURVATURE = 1.4e3
#: the probe step of :func:`map_noise`: its smooth part s²/2 |∂²P| (~1e-14) is below the noise
#: of any integrator the maps run (DOPRI5 at rtol 1e-12: ~1e-14, measured)
NOISE_STEP = 1e-8


def map_noise(params: NondimParams, x, k: int = 1, settings: OrbitSettings | None = None, *,
              maps: PeriodMaps | None = None, step: float = NOISE_STEP) -> float:
    """δ: the noise of the engine's period map P^k at ``x``, the largest second difference
    |P^k(x + s e_j) + P^k(x - s e_j) - 2 P^k(x)| / 2 over the six axes e_j (13 maps, s =
    ``step``).

    An error-controlled integrator's map is smooth only piecewise: a start moved by far less
    than its tolerance changes its accepted steps, and the end state jumps by up to its error.
    A smooth map's second difference is s²/2 |∂²P|, far below any such jump; what is left is
    that noise (``tests/studies/test_map_noise.py`` prints the reference's and Drake's
    runge_kutta5 at accuracies 1e-7 and 1e-9).  It bounds what Newton shooting and the
    perturbation tangent can resolve on that map (:func:`noise_settings`)."""
    settings = settings or OrbitSettings()
    x = np.asarray(x, float)

    def end(y):
        ev = period_map(params, y, k, settings, variational=False, maps=maps)
        if not ev.ok:
            raise SimulationError(f"map_noise: the period map stopped ({ev.message})")
        return np.asarray(ev.x_end, float)

    centre, worst = end(x), 0.0
    for j in range(6):
        e = np.zeros(6)
        e[j] = step
        worst = max(worst, float(np.abs(end(x + e) + end(x - e) - 2.0 * centre).max()) / 2.0)
    return worst


def noise_settings(settings: OrbitSettings, noise: float) -> OrbitSettings:
    """``settings`` on a map of noise δ (:func:`map_noise`): Newton's tolerance and the
    perturbation tangent's step raised to what δ allows, never lowered.

    * newton_tol ≥ 2δ: at the noise floor a Newton iterate's residual is the difference of
      two maps' noise (x_n - x* = -(J - I)⁻¹ η(x_{n-1}), so P(x_n) - x_n = η(x_n) - η(x_{n-1})),
      as the probe's second difference is; twice the probe's largest, so that the first
      iterate at the floor passes, not a lucky one (on Drake's noisy map at its default
      accuracy Newton never reached the default 1e-10, ``DrakeEngine.dynamics_options``).
    * tangent_eps ≥ (3δ / |∂³P|)^(1/3) (:data:`TANGENT_CURVATURE`): the step that minimises
      the central tangent's bound ε²/6 |∂³P| + δ/ε (:class:`OrbitSettings`)."""
    if not (math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise: must be a finite non-negative number, got {noise!r}")
    eps = (3.0 * noise / TANGENT_CURVATURE) ** (1.0 / 3.0)
    return replace(settings, newton_tol=max(settings.newton_tol, 2.0 * noise),
                   tangent_eps=max(settings.tangent_eps, eps))


def probed_settings(settings: OrbitSettings, params: NondimParams, x, k: int = 1, *,
                    maps: PeriodMaps) -> tuple[OrbitSettings, float | None]:
    """``settings`` raised to the noise of ``maps``' period map P^k at ``x`` (:func:`map_noise`,
    :func:`noise_settings`) where the maps' tangent is the perturbation one, with that noise;
    ``(settings, None)`` where it is variational (its monodromy is integrated, not differenced).
    What the shooting of ``mbxval continuation`` and of each continuation cell of ``mbxval
    dynamics`` runs at."""
    if maps.tangent_method(params, settings) != "perturbation":
        return settings, None
    noise = map_noise(params, x, k, settings, maps=maps)
    return noise_settings(settings, noise), noise


def with_value(params: NondimParams, param: str, value: float) -> NondimParams:
    """``params`` with the non-dimensional parameter ``param`` set to ``value``."""
    if param not in NONDIM_FIELDS:
        raise ValueError(f"param {param!r}: not a non-dimensional parameter "
                         f"(one of {', '.join(NONDIM_FIELDS)})")
    return params.replace(**{param: float(value)})


def angle_residual(x_end, x) -> np.ndarray:
    """P(x) - x with the angle components taken modulo 2π into (-π, π]."""
    r = np.asarray(x_end, float) - np.asarray(x, float)
    r[:3] = np.remainder(r[:3] + math.pi, 2.0 * math.pi) - math.pi
    return r


def multipliers(monodromy) -> np.ndarray:
    """Eigenvalues of the monodromy matrix (Floquet multipliers), by decreasing modulus."""
    mu = np.linalg.eigvals(np.asarray(monodromy, float))
    return mu[np.lexsort((-mu.imag, -np.abs(mu)))]


@dataclass(frozen=True, eq=False)
class MapEval:
    """One evaluation of P^k at x: the end state, residual, monodromy (None without the
    tangent map), the number of impacts and of contact phases of the k periods.

    impacts, contacts: the records themselves, from a map without the tangent (None with
    it: an engine's tangent map reports counts only, :class:`~mbxval.engines.TangentStep`;
    a periodic orbit's phases begun and ended in its k periods are as many)."""

    x: np.ndarray
    x_end: np.ndarray
    residual: np.ndarray
    monodromy: np.ndarray | None
    n_impacts: int
    n_contacts: int
    ok: bool
    message: str = ""
    impacts: list | None = None
    contacts: list | None = None


def period_map(params: NondimParams, x, k: int = 1, settings: OrbitSettings | None = None, *,
               variational: bool = True, maps: PeriodMaps | None = None) -> MapEval:
    """P^k(x) over k forcing periods from t0 = 0, with its monodromy matrix when ``variational``
    (the tangent of ``settings``: variational equations, or the perturbation tangent).

    maps: the engine (None: the reference).  A start state in the wall raises the engine's
    :class:`~mbxval.reference.results.SimulationError`; a run that stops, or a perturbation
    tangent whose copies met another impact sequence (``TangentStep.mismatched``), gives
    ``ok`` False.
    """
    settings = settings or OrbitSettings()
    eng = (maps or _REFERENCE).at(params, settings)
    x = np.asarray(x, float)
    t1 = k * eng.scenario.period
    if not variational:
        with metered("flow", k):
            flow = eng.flow(x, 0.0)
            span = flow.advance(t1)
        x_end = np.asarray(flow.x, float)
        return MapEval(x=x, x_end=x_end, residual=angle_residual(x_end, x), monodromy=None,
                       n_impacts=len(span.impacts), n_contacts=len(span.contacts),
                       ok=span.status.ok, message=span.message or "",
                       impacts=list(span.impacts), contacts=list(span.contacts))
    tan = eng.tangent(x, 0.0, method=settings.tangent, eps=settings.tangent_eps,
                      scheme=settings.tangent_scheme)
    perturbed = (maps or _REFERENCE).tangent_method(params, settings) == "perturbation"
    runs = PERTURBATION_RUNS[settings.tangent_scheme] if perturbed else 1
    try:
        with metered("tangent", k, runs):
            step = tan.advance(t1, np.eye(6))
    except SimulationError as exc:  # the run stopped (RunStopped among them)
        x_end = np.asarray(tan.x, float)
        return MapEval(x=x, x_end=x_end, residual=angle_residual(x_end, x),
                       monodromy=np.full((6, 6), np.nan), n_impacts=0, n_contacts=0, ok=False,
                       message=str(exc))
    x_end = np.asarray(tan.x, float)
    # a perturbed copy that met another impact sequence (a grazing within eps of x) leaves a
    # column of difference quotients across the jump: no monodromy, the map fails here
    why = (f"{eng.name}: a perturbed copy (eps {settings.tangent_eps:g}) met another impact "
           "sequence than x's: no tangent map across a grazing" if step.mismatched else "")
    return MapEval(x=x, x_end=x_end, residual=angle_residual(x_end, x),
                   monodromy=np.asarray(step.phi, float), n_impacts=int(step.impacts),
                   n_contacts=int(step.contact_phases), ok=not step.mismatched, message=why)


@dataclass(frozen=True, eq=False)
class Shooting:
    """Newton shooting on P^k(x) = x (:func:`newton_orbit`).

    residuals: max-norm |P^k(x_j) - x_j| at every iterate x_j, the last one at
    ``x``; monodromy: DP^k at ``x``; impacts: of the k periods from ``x``; evaluation: the
    map at ``x`` (its monodromy, impacts and contact phases; None where none ran).
    """

    x: np.ndarray
    monodromy: np.ndarray
    residuals: tuple[float, ...]
    converged: bool
    impacts: int
    message: str = ""
    evaluation: MapEval | None = None

    @property
    def iterations(self) -> int:
        return len(self.residuals) - 1


def newton_orbit(params: NondimParams, x0, k: int = 1,
                 settings: OrbitSettings | None = None, *,
                 maps: PeriodMaps | None = None) -> Shooting:
    """Newton shooting for a period-k orbit from x0: x <- x - (DP^k - I)^-1 (P^k(x) - x).

    Stops at |P^k(x) - x| < ``settings.newton_tol`` (converged), after
    ``newton_max`` steps, or when a step fails (a singular DP^k - I, a run
    that stops, a state in the wall).  maps: the engine (None: the reference).
    """
    settings = settings or OrbitSettings()
    x = np.asarray(x0, float).copy()
    residuals = []
    ev = None
    for _ in range(settings.newton_max + 1):
        try:
            ev = period_map(params, x, k, settings, maps=maps)
        except Exception as exc:  # a Newton step into the wall: no orbit from here
            return Shooting(x=x, monodromy=np.full((6, 6), np.nan), residuals=tuple(residuals),
                            converged=False, impacts=0, message=f"{type(exc).__name__}: {exc}")
        r = float(np.abs(ev.residual).max())
        residuals.append(r)
        if not ev.ok or not math.isfinite(r):
            return Shooting(x=x, monodromy=ev.monodromy, residuals=tuple(residuals),
                            converged=False, impacts=ev.n_impacts, message=ev.message)
        if r < settings.newton_tol:
            return Shooting(x=x, monodromy=ev.monodromy, residuals=tuple(residuals),
                            converged=True, impacts=ev.n_impacts, evaluation=ev)
        if len(residuals) > settings.newton_max:
            break
        try:
            x = x - np.linalg.solve(ev.monodromy - np.eye(6), ev.residual)
        except np.linalg.LinAlgError:
            break
    return Shooting(x=x, monodromy=ev.monodromy, residuals=tuple(residuals), converged=False,
                    impacts=ev.n_impacts, message="Newton did not converge")


def param_derivative(params: NondimParams, param: str, x, k: int = 1,
                     settings: OrbitSettings | None = None, *,
                     base: MapEval | None = None, maps: PeriodMaps | None = None) -> np.ndarray:
    """∂P^k/∂p at fixed x by central differences with step ``settings.fd_step``.

    The map is smooth only while the impacts of the k periods stay the same:
    near a grazing a step can add or remove one.  Then (and where the
    parameter's domain ends within a step, e.g. the restitution e <= 1) the
    difference is one-sided (first order) on the side that keeps the impacts
    of ``base`` (P^k at x itself, evaluated when not given).  maps: the engine (None: the
    reference).
    """
    settings = settings or OrbitSettings()
    h = settings.fd_step
    v = getattr(params, param)
    ends = {}
    for sgn in (1.0, -1.0):
        try:
            ends[sgn] = period_map(with_value(params, param, v + sgn * h), x, k, settings,
                                   variational=False, maps=maps)
        except ParameterError:
            continue
    if not ends:
        raise ValueError(f"param {param!r}: no valid value within {h:g} of {v:g}")
    if base is None and (len(ends) < 2 or len({e.n_impacts for e in ends.values()}) > 1):
        base = period_map(params, x, k, settings, variational=False, maps=maps)
    same = {sgn: e for sgn, e in ends.items()
            if base is None or e.n_impacts == base.n_impacts}
    if len(same) == 2 or (not same and len(ends) == 2):
        return angle_residual(ends[1.0].x_end, ends[-1.0].x_end) / (2.0 * h)
    sgn, ev = next(iter(same.items())) if same else next(iter(ends.items()))
    return sgn * angle_residual(ev.x_end, base.x_end) / h


# -------------------------------------------------------- orbit measures ----

@dataclass(frozen=True)
class OrbitMeasures:
    """What a sampled run of one period-k orbit shows (:func:`orbit_measures`).

    section: x(jT), j = 0..k-1 (the orbit's section points); impacts: over the
    k periods; gap_margin: the smallest non-impact local minimum of the gaps
    (inf if none); gap_margin_constraint: its constraint (1-3) or 0;
    min_impact_speed: the smallest |dh_i/dt| before an impact (None without
    impacts); impact_times, impact_constraints: of the k periods.
    """

    section: tuple
    impacts: int
    gap_margin: float
    gap_margin_constraint: int
    min_impact_speed: float | None
    impact_times: tuple[float, ...] = field(default=())
    impact_constraints: tuple[int, ...] = field(default=())


def _gap_and_rate(params, psi, dpsi) -> tuple[np.ndarray, np.ndarray]:
    """h_i (Eq. 36) and dh_i/dt for one configuration, each (3,)."""
    lam = np.array([1.0, params.lambda2, params.lambda3])
    return (params.eta - np.cumsum(lam * np.cos(psi)),
            np.cumsum(lam * np.sin(psi) * dpsi))


def _hermite_minima(dt, h0, h1, d0, d1) -> np.ndarray:
    """Minima of the cubic Hermite interpolants of h on intervals of lengths dt (arrays (n,)).

    Only intervals whose end slopes go from negative to non-negative hold a
    minimum (the samples are fine enough for at most one extremum inside);
    elsewhere the result is +inf.
    """
    out = np.full(dt.shape, np.inf)
    sel = (d0 < 0.0) & (d1 >= 0.0) & (dt > 0.0)
    if not sel.any():
        return out
    dt, h0, h1, d0, d1 = dt[sel], h0[sel], h1[sel], d0[sel], d1[sel]
    # h(s) = a s^3 + b s^2 + c s + h0 on s in [0, 1]; h'(s) = 3a s^2 + 2b s + c
    c, e = d0 * dt, d1 * dt
    a = 2.0 * (h0 - h1) + c + e
    b = 3.0 * (h1 - h0) - 2.0 * c - e
    disc = np.maximum(b * b - 3.0 * a * c, 0.0)
    # the root (-b + sqrt(b^2 - 3ac)) / 3a of h' where h'' = 6 a s + 2 b > 0, written as
    # c / (-b - sqrt(...)) to avoid cancellation (and valid for a = 0)
    q = -(b + np.sqrt(disc))
    s = np.clip(np.divide(c, q, out=np.zeros_like(q), where=q != 0.0), 0.0, 1.0)
    out[sel] = np.minimum(((a * s + b) * s + c) * s + h0, np.minimum(h0, h1))
    return out


def orbit_measures(params: NondimParams, x, k: int = 1,
                   settings: OrbitSettings | None = None, *,
                   maps: PeriodMaps | None = None) -> OrbitMeasures:
    """Section points, impacts, gap margin and smallest impact rate of the orbit through x.

    The run is sampled at ``samples_per_period`` points per period; nodes are
    the samples and the impacts (pre- and post-impact states at one time).  A
    gap's local minima are the interior minima of its cubic Hermite
    interpolants between nodes and the kinks at impacts of other constraints
    (dh_j/dt from negative to positive); the zeros of the impacting gap at its
    own impacts are not margins.  maps: the engine (None: the reference).
    """
    settings = settings or OrbitSettings()
    eng = (maps or _REFERENCE).at(params, settings)
    T = eng.scenario.period
    n = settings.samples_per_period * k
    grid = np.linspace(0.0, k * T, n + 1)
    with metered("flow", k):
        flow = eng.flow(np.asarray(x, float), 0.0)
        span = flow.advance(k * T, t_out=grid)
    lam = np.array([1.0, params.lambda2, params.lambda3])
    t = np.asarray(span.t, float)
    xs = np.asarray(span.x, float)
    h = params.eta - np.cumsum(lam * np.cos(xs[:, :3]), axis=1)
    hd = np.cumsum(lam * np.sin(xs[:, :3]) * xs[:, 3:], axis=1)
    kind = np.zeros(len(t), int)   # 0 a sample, -i before an impact on i, +i after it
    speeds = []
    extra_t, extra_h, extra_d, extra_k = [], [], [], []
    for imp in span.impacts:
        hi_, dm = _gap_and_rate(params, imp.psi, imp.dpsi_minus)
        _, dp = _gap_and_rate(params, imp.psi, imp.dpsi_plus)
        speeds.append(abs(float(dm[imp.constraint - 1])))
        extra_t += [imp.t, imp.t]
        extra_h += [hi_, hi_]
        extra_d += [dm, dp]
        extra_k += [-imp.constraint, imp.constraint]
    if extra_t:
        t = np.r_[t, extra_t]
        h = np.vstack([h, extra_h])
        hd = np.vstack([hd, extra_d])
        kind = np.r_[kind, extra_k]
    # by time; at one time a sample (the driver gives it the pre-impact state) first, then
    # the pre-impact node, then the post-impact node
    order = np.lexsort((np.where(kind == 0, 0, np.where(kind < 0, 1, 2)), t))
    t, h, hd, kind = t[order], h[order], hd[order], kind[order]
    dt = np.diff(t)
    jump = dt <= 1e-12 * np.maximum(1.0, np.abs(t[:-1]))
    margin, where = math.inf, 0
    for j in range(3):
        m = _hermite_minima(np.where(jump, 0.0, dt), h[:-1, j], h[1:, j], hd[:-1, j], hd[1:, j])
        # kinks: across an impact on another constraint, dh_j/dt from negative to positive
        kink = jump & (kind[:-1] < 0) & (kind[1:] == -kind[:-1]) & (kind[1:] != j + 1) \
            & (hd[:-1, j] < 0.0) & (hd[1:, j] > 0.0)
        m = np.where(kink, h[:-1, j], m)
        i = int(np.argmin(m))
        if m[i] < margin:
            margin, where = float(m[i]), j + 1
    section = tuple(tuple(float(v) for v in xs[j * settings.samples_per_period])
                    for j in range(k))
    return OrbitMeasures(section=section, impacts=len(span.impacts) + len(span.contacts),
                         gap_margin=margin, gap_margin_constraint=where,
                         min_impact_speed=min(speeds) if speeds else None,
                         impact_times=tuple(float(i.t) for i in span.impacts),
                         impact_constraints=tuple(int(i.constraint) for i in span.impacts))
