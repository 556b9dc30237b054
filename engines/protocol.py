"""The engine protocol: build from a scenario; simulate, advance, flow and tangent maps.

An engine is a solver for a :class:`~mbxval.reference.scenario.Scenario`.  The
base class keeps the bookkeeping (output grid, wall time, provenance, error
wrapping), so an engine writes :meth:`Engine._simulate_impl` and nothing else
unless it has more to offer.  Everything a caller needs is a method of every
engine, with a default built on restarts, so no caller tests attributes or
engine names:

* :meth:`Engine.simulate` -- one run to a frozen :class:`Result`;
* :meth:`Engine.advance` -- the state at t1 of the trajectory through (x, t0)
  (the restart primitive);
* :meth:`Engine.flow` -- a trajectory advanced span by span (:class:`Flow`);
  default :class:`RestartFlow`, a fresh run per span from the last state (a
  resting contact is re-detected at each span start); the reference engine
  keeps its integrator and contact mode between spans;
* :meth:`Engine.tangent` -- a trajectory with its tangent map over each
  interval (:class:`TangentFlow`), the interface the Lyapunov spectrum is
  written against (:func:`mbxval.comparisons.analysis.lyapunov.lyapunov_spectrum`):
  ``method="variational"`` where an engine declares it (the reference:
  Eq. 26-27 with Müller's saltation matrices, Eq. 32-35), else
  ``"perturbation"`` (:class:`PerturbationTangent`, finite differences of
  restarts, every restartable engine); :func:`spectrum_method` is the one
  rule that picks between them.

States handed to and returned by an engine are always non-dimensional
(x = (ψ, dψ/dt), shape (6,), time t = α1 τ), whatever the engine integrates
internally.
"""
from __future__ import annotations

import abc
import math
import time
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from mbxval.reference import clock
from mbxval.reference.results import EngineError, Result, RunStopped, SimulationError, Span, Status
from mbxval.reference.scenario import Scenario

from .laws import ErrorLaw
from .plumbing import reporting

__all__ = ["Capabilities", "Engine", "RawRun", "output_grid", "Flow", "RestartFlow",
           "TangentFlow", "TangentStep", "PerturbationTangent", "spectrum_method", "ModelProbe",
           "PROBE_QUANTITIES"]


@dataclass(frozen=True)
class Capabilities:
    """What an engine supports.

    contact: wall models, from {'rigid', 'penalty', 'soft'} ('rigid': event-driven
        generalised Newton rule, Eq. 22-23; 'penalty': a compliant wall with a
        restitution-matched force law; 'soft': the engine's own contact, with its model
        named too: 'spring-damper' (MuJoCo's solref), 'hunt-crossley' (Drake),
        'velocity-lcp' (PyBullet: a velocity-level complementarity problem per time step,
        with a restitution target and error reduction));
    integrators: names accepted by the ``integrator`` option; spectra:
        {'variational', 'perturbation'}; restart: can :meth:`Engine.advance` from an
        arbitrary state (what the perturbation spectrum needs); persistent_contact:
        holds a resting point on the wall as a constraint instead of rattling;
        multi_contact: holds or hits several points at once; coordinates: 'minimal'
        or 'redundant'; time: the clock the engine integrates in; impacts: 'located' (an
        event-driven engine finds each impact's instant to its event_tol) or 'stepped' (a
        time-stepping engine resolves an impact only within its step).
    """

    contact: tuple[str, ...] = ("rigid",)
    integrators: tuple[str, ...] = ()
    spectra: tuple[str, ...] = ("perturbation",)
    restart: bool = True
    persistent_contact: bool = False
    multi_contact: bool = False
    coordinates: str = "minimal"
    time: str = "physical"
    impacts: str = "located"

    def to_dict(self) -> dict:
        return {"contact": list(self.contact), "integrators": list(self.integrators),
                "spectra": list(self.spectra), "restart": self.restart,
                "persistent_contact": self.persistent_contact,
                "multi_contact": self.multi_contact,
                "coordinates": self.coordinates, "time": self.time, "impacts": self.impacts}


def spectrum_method(caps: Capabilities) -> str | None:
    """The spectrum method an engine's capabilities allow: 'variational' first, else 'perturbation'."""
    if "variational" in caps.spectra:
        return "variational"
    if "perturbation" in caps.spectra and caps.restart:
        return "perturbation"
    return None


@dataclass
class RawRun:
    """What :meth:`Engine._simulate_impl` returns (non-dimensional)."""

    t: np.ndarray
    x: np.ndarray
    t_final: float
    x_final: np.ndarray
    impacts: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    stats: dict = field(default_factory=dict)
    status: Status = Status.SUCCESS
    message: str = ""


def output_grid(t0: float, t_end: float, dt_out: float) -> np.ndarray:
    """t0, t0 + dt_out, ..., up to t_end inclusive (t_end always last); shape (n,)."""
    if dt_out <= 0:
        return np.array([t0, t_end])
    n = int(math.floor((t_end - t0) / dt_out + 1e-9))
    grid = t0 + dt_out * np.arange(n + 1)
    if t_end - grid[-1] > 1e-9 * max(1.0, abs(t_end)):
        grid = np.append(grid, t_end)
    else:  # the last point is t_end up to rounding: make it exactly t_end
        grid[-1] = t_end
    return grid


class Flow(Protocol):
    """A trajectory advanced span by span: ``t``, ``x`` (6,) and ``advance(t1, t_out) -> Span``."""

    t: float
    x: np.ndarray

    def advance(self, t1: float, t_out=None) -> Span: ...


@dataclass
class TangentStep:
    """One interval of a :class:`TangentFlow`.

    phi: (6, 6) the interval's tangent map applied to the basis given; impacts and
    contact_phases: events in the interval; divergence: ∫ tr(∂f/∂x) dt over it (nan if
    the method does not know it); mismatched: a perturbed copy met another impact
    sequence (perturbation only).
    """

    phi: np.ndarray
    impacts: int = 0
    contact_phases: int = 0
    divergence: float = math.nan
    mismatched: bool = False


class TangentFlow(Protocol):
    """A trajectory with its tangent map: ``advance(t1, basis)`` -> :class:`TangentStep`.

    ``basis=None`` advances the state only (a transient).  ``method`` names it;
    ``describe()`` gives the settings a spectrum reports.
    """

    method: str
    t: float
    x: np.ndarray

    def advance(self, t1: float, basis=None) -> TangentStep | None: ...

    def describe(self) -> dict: ...


#: what a :class:`ModelProbe` may report, each in the reference's terms: non-dimensional
#: (lengths in l1, time t = α1 τ, torques in M1), absolute angles ψ, at a state x (6,), time t
PROBE_QUANTITIES = {
    "mass_matrix": "M(ψ) of Eq. 4, shape (3, 3)",
    "velocity_terms": "B(ψ) ψ̇² of Eq. 5 (Coriolis and centrifugal), shape (3,)",
    "gravity": "D(ψ) of Eq. 7 (erratum E2), shape (3,)",
    "bias_forces": "B ψ̇² + D: velocity terms plus gravity, shape (3,)",
    "generalized_forces": "F - B ψ̇² - C ψ̇ - D, all forces but inertia (Eq. 2-8), shape (3,)",
    "accelerations": "ψ̈ of Eq. 2 (dampers and forcing included), shape (3,)",
    "acceleration_jacobian": "∂ψ̈/∂(ψ, ψ̇), the lower half of Eq. 27, shape (3, 6)",
    "points": "(x, y) of O2, O3, O4 (y up, O1 at the origin), shape (3, 2)",
    "point_jacobians": "∂(x, y)/∂ψ of O2, O3, O4, shape (3, 2, 3)",
    "gaps": "h_i of Eq. 36, shape (3,)",
    "gap_gradients": "∇h_i (rows), Eq. 34, shape (3, 3)",
    "gap_rates": "dh_i/dt, shape (3,)",
    "impact": "ψ̇⁺ after the generalised Newton impact (Eq. 20-23) on ``constraint``, shape (3,)",
}


class ModelProbe(Protocol):
    """An engine's model evaluated at a state, for ``mbxval crosscheck``.

    Built by an engine family's ``probes(physical)`` (see :data:`mbxval.engines.PROBES`)
    from physical parameters with the engine's own modelling API; ``evaluate`` does
    the engine's computation and maps the result to the reference's terms
    (:data:`PROBE_QUANTITIES`) -- and never evaluates the reference model.
    """

    label: str
    quantities: tuple[str, ...]
    #: optional: how the engine computes each quantity, for the check's name
    #: (e.g. {"mass_matrix": "CRBA"}); read with getattr(probe, "methods", {})
    methods: dict

    def evaluate(self, quantity: str, x: np.ndarray, t: float, constraint: int = 1) -> np.ndarray: ...


class Engine(abc.ABC):
    """Base class of every engine.

    Subclasses set ``name`` and ``capabilities``, build their model in
    ``__init__(scenario, **options)`` (calling ``super().__init__``) and write
    :meth:`_simulate_impl`; an engine with a persistent integrator overrides
    :meth:`flow`, one with variational equations :meth:`_variational_tangent`.
    """

    name: ClassVar[str] = "engine"
    capabilities: ClassVar[Capabilities] = Capabilities()
    #: the engine's known findings: conformance check -> what is known and where it is shown
    #: (``reports/engine-findings.md``); such a check failing is KNOWN, passing a failure
    findings: ClassVar[dict] = {}

    # -- what the rest of mbxval knows of the engine: declared here, read through the registry --
    #: the name in figures and tables (default: ``name``) and its colour (a matplotlib colour)
    label: ClassVar[str] = ""
    color: ClassVar[str] = "gray"
    #: the Python distributions of the engine's library (their versions go into every run's
    #: provenance) and how to install the library where it is missing (shown by ``mbxval engines``
    #: and the report)
    distributions: ClassVar[tuple[str, ...]] = ()
    install: ClassVar[str] = ""
    #: the engine family whose model probes ``mbxval crosscheck`` compares with the reference
    #: model (see :meth:`model_probes`; engines of one family share their probes), or None
    probe_family: ClassVar[str | None] = None
    #: the integrator a run uses when the ``integrator`` option is not given ("": the scenario's)
    default_integrator: ClassVar[str] = ""
    #: the engine's lines of the work-precision study: keyword arguments of
    #: :class:`mbxval.comparisons.studies.Line` (``label``, ``param``, ``values``, ...; the engine
    #: is this one)
    work_precision: ClassVar[tuple[dict, ...]] = ()
    #: a compliant wall's setting refined in the report's "compliant walls against stiffness"
    #: section: (option, values from soft to stiff), or None
    compliance: ClassVar[tuple | None] = None
    #: the settings of a compliant wall at which ``mbxval dynamics`` locates Section 5's
    #: transitions, (option, three values from soft to stiff), for the fitted order of their
    #: convergence to the rigid values; None: those of :attr:`compliance`.  A transition needs
    #: the orbit itself to be near the rigid one (a wall soft enough to change the impact
    #: sequence has other orbits), so these may be stiffer than the report's sweep.
    dynamics_compliance: ClassVar[tuple | None] = None
    #: options every period map of ``mbxval dynamics`` runs this engine at, for an engine whose
    #: accuracy is not set by the scenario's rtol (the study's maps run DOPRI5, or the engine's
    #: own integrator, at rtol 1e-12): its own setting of a map precise enough for shooting
    dynamics_options: ClassVar[dict] = {}

    @classmethod
    def capabilities_at(cls, options: dict) -> Capabilities:
        """What the engine can do at ``options`` (parsed values), for an option that changes it
        (MuJoCo's ``align_onsets`` locates its contact onsets): the class's
        :attr:`capabilities` unless the engine says otherwise; an instance built with such
        options carries them as its ``capabilities``."""
        return cls.capabilities

    @classmethod
    def dynamics_rung(cls, value: float) -> dict:
        """The options of ``mbxval dynamics``'s compliant wall at ``value`` of its setting
        (:attr:`dynamics_compliance`, else :attr:`compliance`): that one option, unless the
        engine must refine another with it for its values to converge to the rigid ones (Drake's
        discrete plant refines its step with the stiffness)."""
        comp = cls.dynamics_compliance or cls.compliance
        if comp is None:
            raise ValueError(f"{cls.name}: dynamics_rung: the engine declares no compliant wall")
        return {comp[0]: float(value)}
    #: how ``mbxval bench`` measures the share of time inside the library: "profile" (cProfile
    #: entries whose names contain one of :attr:`library_markers`), "wrap" (timing wrappers
    #: around :meth:`library_functions`) or "" (not measured); in_process: False for an engine
    #: whose library runs in a worker process (its cost is then wall time, not this process's CPU)
    library_timing: ClassVar[str] = ""
    library_markers: ClassVar[tuple[str, ...]] = ()
    in_process: ClassVar[bool] = True
    #: a note ``mbxval bench`` prints beside the engine's cost
    bench_note: ClassVar[str] = ""

    def __init__(self, scenario: Scenario, **options):
        self.scenario = scenario
        self.options = dict(options)

    # -- declared by each engine -------------------------------------------
    @classmethod
    @abc.abstractmethod
    def version(cls) -> str:
        """Version string of the engine's underlying library."""

    @abc.abstractmethod
    def _simulate_impl(self, x0: np.ndarray, t0: float, grid: np.ndarray, t_end: float) -> RawRun:
        """Integrate from (x0, t0) to t_end, sampling on ``grid`` (shape (n,), within [t0, t_end])."""

    def _variational_tangent(self, x0: np.ndarray, t0: float) -> TangentFlow:
        raise EngineError(f"engine {self.name} has no variational equations; "
                          "use method='perturbation'")

    def error_law(self) -> ErrorLaw:
        """The law this engine's error follows at its options on its scenario (:mod:`.laws`):
        the setting it is dominated by, its value, its order and how to run at another value.
        Every engine declares one; its tolerances derive from it
        (:mod:`mbxval.comparisons.analysis.derivation`)."""
        raise EngineError(f"engine {self.name}: declares no error law, so its tolerances cannot be "
                          "derived (see mbxval.engines.laws)")

    def contact_duration(self, effective_mass: float = 1.0) -> float | None:
        """How long one contact of a compliant wall lasts at these options for a point of
        ``effective_mass`` 1/(∇h M⁻¹ ∇hᵀ) (non-dimensional; the comparisons leave the samples
        within it out and merge slower impacts into rests); None for a rigid wall (and for a
        scenario without a wall)."""
        return None

    # -- shared bookkeeping --------------------------------------------------
    def simulate(self, *, t_end: float | None = None, dt_out: float | None = None,
                 x0=None, t0: float | None = None, progress=None) -> Result:
        """Run the scenario (or from ``x0`` at ``t0``) and return a frozen :class:`Result`."""
        sc = self.scenario
        t0 = sc.t0 if t0 is None else float(t0)
        t_end = sc.run.t_end if t_end is None else float(t_end)
        dt_out = sc.run.dt_out if dt_out is None else float(dt_out)
        return self.run(x0, t0, output_grid(t0, t_end, dt_out), t_end, progress=progress)

    def run(self, x0, t0: float, grid, t_end: float, *, progress=None) -> Result:
        """The run from (x0, t0) to t_end sampled on ``grid``: validation and error wrapping, once.

        progress: a callable receiving the time reached, from the engine's loop (through
        :func:`mbxval.engines.plumbing.reporting`), or None.
        """
        sc = self.scenario
        x0 = np.array(sc.x0 if x0 is None else x0, dtype=float)
        if x0.shape != (6,) or not np.all(np.isfinite(x0)):
            raise SimulationError(f"{self.name}: initial state must be 6 finite numbers, got {x0}")
        if not (math.isfinite(t0) and math.isfinite(t_end)) or t_end < t0:
            raise SimulationError(f"{self.name}: need finite t0 <= t_end, got {t0}, {t_end}")
        grid = np.asarray(grid, dtype=float).ravel()
        clock.check(f"before {self.name} ran")
        start = time.perf_counter()
        try:
            with reporting(progress):
                raw = self._simulate_impl(x0, float(t0), grid, float(t_end))
        except (SimulationError, EngineError, ValueError):
            raise
        except Exception as exc:  # an engine failing mid-run
            raise EngineError(f"engine {self.name} failed on scenario {sc.name!r}: "
                              f"{type(exc).__name__}: {exc}") from exc
        if raw.status is Status.TIME_LIMIT and clock.expired():  # the command's time is up
            raise clock.WallClockExpired(raw.message, clock.current(), float(raw.t_final))
        wall = time.perf_counter() - start
        stats = dict(raw.stats)
        stats.setdefault("impacts", len(raw.impacts))
        stats["wall_time"] = wall
        return Result(
            engine=self.name, t=np.asarray(raw.t, float), x=np.asarray(raw.x, float).reshape(-1, 6),
            impacts=tuple(raw.impacts), contacts=tuple(raw.contacts), t_final=float(raw.t_final),
            x_final=np.asarray(raw.x_final, float), status=raw.status, message=raw.message,
            stats=stats, provenance={"engine": self.name, "version": self.version(),
                                     "options": {k: v for k, v in self.options.items()
                                                 if isinstance(v, (int, float, str, bool))}},
        )

    def advance(self, x: np.ndarray, t0: float, t1: float) -> np.ndarray:
        """The state at t1 of the trajectory through (x, t0); shape (6,).

        The restart primitive of the perturbation spectrum: each call starts
        afresh from ``x`` and goes through its own impacts.  Raises
        :class:`RunStopped` (with the run's status) if the run stops early.
        """
        res = self.run(x, float(t0), np.array([float(t1)]), float(t1))
        if not res.status.ok:
            raise RunStopped(f"{self.name}: {res.message or res.status.message}", res.status)
        return np.asarray(res.x_final, float)

    def flow(self, x0=None, t0: float | None = None) -> Flow:
        """The trajectory through (x0, t0) (default: the scenario's start), advanced span by span."""
        sc = self.scenario
        return RestartFlow(self, sc.x0 if x0 is None else x0, sc.t0 if t0 is None else t0)

    def tangent(self, x0=None, t0: float | None = None, *, method: str | None = None,
                eps: float = 1e-7, scheme: str = "forward") -> TangentFlow:
        """The trajectory through (x0, t0) with its tangent map (see the module docstring).

        method: 'variational', 'perturbation' or None (:func:`spectrum_method`);
        eps, scheme: of the perturbation method ('forward': 7 runs per interval,
        'central': 13).
        """
        sc = self.scenario
        x0 = np.array(sc.x0 if x0 is None else x0, dtype=float)
        t0 = sc.t0 if t0 is None else float(t0)
        method = method or spectrum_method(self.capabilities)
        if method is None:
            raise EngineError(f"engine {self.name}: declares no spectrum method")
        if method not in ("variational", "perturbation"):
            raise ValueError(f"method: expected 'variational' or 'perturbation', got {method!r}")
        if method not in self.capabilities.spectra:
            raise ValueError(f"method {method}: engine {self.name} offers "
                             f"{', '.join(self.capabilities.spectra) or 'no spectrum'}")
        if method == "variational":
            return self._variational_tangent(x0, t0)
        if not self.capabilities.restart:
            raise EngineError(f"engine {self.name}: cannot restart from a state, so it has no "
                              "perturbation spectrum")
        return PerturbationTangent(self, x0, t0, eps=eps, scheme=scheme)

    @classmethod
    def model_probes(cls, physical) -> list:
        """The engine family's model probes (:class:`ModelProbe`) for ``physical`` parameters:
        the engine's own mass matrix, forces, gaps and impact map at given states, compared by
        ``mbxval crosscheck`` with the reference model; [] for an engine without probes."""
        return []

    @classmethod
    def library_functions(cls) -> list:
        """(object, attribute) pairs of the library's entry points, for ``library_timing = "wrap"``."""
        return []

    @classmethod
    def relative_work(cls, options: dict, scenario: Scenario) -> float:
        """Work per time unit of a run at ``options`` relative to one at the scenario's defaults
        (a step-count model for the up-front time estimate of the work-precision study):
        fixed steps ∝ steps per period (or 1/h0), error-controlled steps ∝ rtol^(-1/5).  An
        engine whose cost follows another law overrides it."""
        run = scenario.run
        if "h0" in options:
            return (scenario.period / run.steps_per_period) / options["h0"]
        if options.get("integrator", cls.default_integrator or run.integrator) in ("rk4", "trapezoidal"):
            return options.get("steps_per_period", run.steps_per_period) / run.steps_per_period
        return (run.rtol / options.get("rtol", run.rtol)) ** 0.2

    @classmethod
    def display_name(cls) -> str:
        return cls.label or cls.name

    @classmethod
    def describe(cls) -> dict:
        try:
            version = cls.version()
        except Exception as exc:  # library missing
            version = f"unavailable ({exc})"
        return {"name": cls.name, "version": version, "capabilities": cls.capabilities.to_dict(),
                "doc": (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""}


class RestartFlow:
    """A :class:`Flow` made of runs: each span is a fresh :meth:`Engine.run` from the last state.

    A point resting on the wall at a span boundary is re-detected by the next
    run (it starts at the wall with zero normal rate), so spans of an engine with
    persistent contact join up; the counters of each span are its own.
    """

    def __init__(self, engine: Engine, x0, t0: float):
        self.engine = engine
        self.x = np.array(x0, dtype=float)
        self.t = float(t0)

    def advance(self, t1: float, t_out=None) -> Span:
        t1 = float(t1)
        grid = np.asarray([t1] if t_out is None else t_out, dtype=float).ravel()
        res = self.engine.run(self.x, self.t, grid, t1)
        self.x, self.t = np.asarray(res.x_final, float), float(res.t_final)
        return Span(t=res.t, x=res.x, impacts=list(res.impacts), contacts=list(res.contacts),
                    status=res.status, message=res.message)


class PerturbationTangent:
    """The tangent map of an interval from restarts of perturbed states (Jacobian-free).

    Φ q_j ≈ (φ(x + ε q_j) - φ(x)) / ε (forward) or (φ(x + ε q_j) - φ(x - ε q_j)) / 2ε
    (central), φ the engine's own flow map over the interval (:meth:`Engine.advance`),
    so each copy meets its own impacts at its own times and no saltation algebra is
    used.  A column above 1e4 marks an interval in which a copy met another impact
    sequence than the nominal orbit (``mismatched``).
    """

    method = "perturbation"

    def __init__(self, engine: Engine, x0, t0: float, *, eps: float = 1e-7,
                 scheme: str = "forward"):
        if scheme not in ("forward", "central"):
            raise ValueError(f"scheme: expected 'forward' or 'central', got {scheme!r}")
        if not (eps > 0 and math.isfinite(eps)):
            raise ValueError(f"eps: must be a positive number, got {eps}")
        self.engine, self.eps, self.scheme = engine, float(eps), scheme
        self.x = np.array(x0, dtype=float)
        self.t = float(t0)

    def advance(self, t1: float, basis=None) -> TangentStep | None:
        eng, t0, t1 = self.engine, self.t, float(t1)
        res = eng.run(self.x, t0, np.array([t1]), t1)
        if not res.status.ok:
            raise RunStopped(f"{eng.name}: {res.message or res.status.message}", res.status)
        nominal = np.asarray(res.x_final, float)
        step = None
        if basis is not None:
            q = np.asarray(basis, float)
            cols = np.empty((6, 6))
            for j in range(6):
                plus = eng.advance(self.x + self.eps * q[:, j], t0, t1)
                if self.scheme == "central":
                    minus = eng.advance(self.x - self.eps * q[:, j], t0, t1)
                    cols[:, j] = (plus - minus) / (2 * self.eps)
                else:
                    cols[:, j] = (plus - nominal) / self.eps
            step = TangentStep(phi=cols, impacts=len(res.impacts), contact_phases=len(res.contacts),
                               mismatched=bool(np.abs(cols).max() > 1e4))
        self.x, self.t = nominal, t1
        return step

    def describe(self) -> dict:
        return {"engine": self.engine.name, "eps": self.eps, "scheme": self.scheme}
