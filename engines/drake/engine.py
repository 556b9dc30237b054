"""Drake engines: the chain as a ``MultibodyPlant`` with compliant point contact, continuous or discrete.

Both adapters build the diagram of :mod:`.build` once, from the scenario's PHYSICAL
parameters, integrate in physical time τ with Drake's relative joint angles and hand back
non-dimensional absolute angles (t = α1 τ, Eq. 16-17): a comparison with the reference
also checks the non-dimensionalisation.  Restarts set the context's state and time (and
the forcing's start τ0), so :meth:`~mbxval.engines.protocol.Engine.advance` and the
perturbation spectrum work.

* :class:`DrakeEngine` ``drake`` -- continuous plant (time_step = 0), Hunt–Crossley point
  contact, Drake's error-controlled integrators (``Simulator`` + ``IntegratorBase``:
  runge_kutta3 (default), runge_kutta5, bogacki_shampine3, radau3, implicit_euler) at
  ``accuracy``, contact onsets and separations located by witness functions.
* :class:`DrakeDiscreteEngine` ``drake-discrete`` -- discrete plant (time_step > 0) with
  Drake's default discrete contact solver and approximation (SAP, ``lagged``), stepped by
  its periodic update (``EvalUniquePeriodicDiscreteUpdate``) at τ0 + n Δτ.

The wall's stiffness and dissipation are in non-dimensional units (k_phys = k M1 / l1² [N/m],
d_phys = d / (α1 l1) [s/m]); by default the dissipation is matched to e at every impact
(see :mod:`.contact`).  The model (mass matrix, bias and gravity terms, kinematics) is
checked against the reference by :mod:`.probe` (``mbxval crosscheck``).

Measured against the rigid reference (``mbxval workprecision`` and ``mbxval calibrate``; k
non-dimensional, errors in non-dimensional states and times):

* ``drake``, first impact (after free flight): time error 0.036 x accuracy (3.6e-8 at 1e-6),
  independent of k; effective restitution e - e_eff ≈ 1.45 k^(-1/2) (unequal-rods, e = 0.8)
  and 1 - e_eff ≈ 5.9 k^(-1/2) (impacting-periodic, e = 1); state error after the first
  contact ≈ 1.8-1.9 k^(-1/2); over a check's span (40 units, 13 impacts) state ≈ 10-12
  k^(-1/2), impact times ≈ 0.2-3.9 k^(-1/2).  The cost per time unit hardly depends on k
  (steps per contact are set by the accuracy), except in resting contact (explicit
  schemes: steps ∝ the contact's period).
* ``drake-discrete``: first order (smooth error ≈ 3 Δt over 10 units, impact times -0.4 Δt);
  its contacts lose energy numerically, 1 - e_eff / e_eff(continuous) ≈ 3 Δt sqrt(k) while
  small, and near-rigid (Δt sqrt(k) > ~0.3) impacts come out nearly plastic and chatter.
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference.geometry import ABSOLUTE, RELATIVE
from mbxval.reference.results import EngineError
from mbxval.reference.scenario import Scenario, ScenarioError

from ..laws import ErrorLaw, stiffness_law, tolerance_law
from ..plumbing import STIFFNESS_BOUNDS, Option, parse_options
from ..protocol import Capabilities, Engine, RawRun
from .build import DRAKE_IMPORT_ERROR, build_chain, quiet_drake
from .loops import ContinuousRun, DiscreteRun, Watch
from .workprecision import CONTINUOUS, DISCRETE

try:
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
except ImportError:  # pragma: no cover - exercised only without drake
    pass

__all__ = ["DrakeEngine", "DrakeDiscreteEngine", "INTEGRATORS", "DEFAULT_STIFFNESS",
           "DISCRETE_APPROXIMATIONS"]

#: Drake's error-controlled integration schemes offered (``ResetIntegratorFromFlags`` names)
INTEGRATORS = ("runge_kutta3", "runge_kutta5", "bogacki_shampine3", "radau3", "implicit_euler")
#: Drake's convex discrete contact approximations ('lagged' is Drake's default)
DISCRETE_APPROXIMATIONS = ("lagged", "similar", "sap")
#: non-dimensional wall stiffness (force in M1/l1 per penetration in l1)
DEFAULT_STIFFNESS = 1e6

_CONTACT_OPTIONS = {
    "stiffness": Option("positive", DEFAULT_STIFFNESS, "point-contact stiffness k, non-dimensional: "
                        "k_phys = k M1 / l1² [N/m]", bounds=STIFFNESS_BOUNDS),
    "dissipation": Option("nonnegative", None, "Hunt–Crossley dissipation d of every contact, "
                          "non-dimensional (d_phys = d / (α1 l1) [s/m]); unset: matched to e at "
                          "each impact's onset speed, d = α(e) / v0 (see engines/drake/contact.py)"),
    "v_floor": Option("positive", None, "the smallest onset speed the matched dissipation uses "
                      "(non-dimensional; default k^(-1/2), the speed scale of the contact's own "
                      "oscillation under a unit load)"),
}


def _require_drake(name):
    if DRAKE_IMPORT_ERROR:
        raise EngineError(f"engine {name}: the `drake` package (pydrake) is not available "
                          f"({DRAKE_IMPORT_ERROR})")


class _DrakeEngine(Engine):
    """Options, scaling, coordinate maps and the diagram shared by the Drake engines."""

    _own: dict = {}
    _integrators: tuple = ()
    distributions = ("drake",)
    install = "pip install drake"
    probe_family = "drake"
    library_timing = "profile"
    library_markers = ("pydrake", "drake")

    @classmethod
    def model_probes(cls, physical) -> list:
        from .probe import probes
        return probes(physical)


    def __init__(self, scenario: Scenario, **options):
        _require_drake(self.name)
        opts = parse_options(self.name, options, scenario.run, {**_CONTACT_OPTIONS, **self._own},
                             integrators=self._integrators)
        super().__init__(scenario, **opts)
        try:
            self.physical = scenario.physical
            self.scaling = scenario.scaling
        except ScenarioError as exc:
            raise EngineError(f"{self.name}: {exc}") from None
        sc = self.scaling
        self.alpha = sc.alpha1
        k = opts["stiffness"]
        self.stiffness_physical = k * sc.M1 / sc.l1**2
        d = opts["dissipation"]
        self.dissipation_physical = None if d is None else d / (self.alpha * sc.l1)
        v_floor = opts["v_floor"] if opts["v_floor"] is not None else k ** -0.5
        self.v_floor_physical = v_floor * self.alpha * sc.l1
        self.integrator = opts["integrator"]

    @classmethod
    def version(cls) -> str:
        _require_drake(cls.name)
        from importlib.metadata import version
        return version("drake")

    # -- coordinate maps (non-dimensional absolute <-> physical relative) -----
    def to_internal(self, x) -> np.ndarray:
        """x = (ψ, dψ/dt) (6,) -> y = (θ, dθ/dτ) (6,)."""
        x = np.asarray(x, float)
        return np.concatenate((RELATIVE @ x[:3], self.alpha * (RELATIVE @ x[3:])))

    def to_external(self, y) -> np.ndarray:
        """y = (θ, dθ/dτ) (6,) -> x = (ψ, dψ/dt) (6,)."""
        y = np.asarray(y, float)
        return np.concatenate((ABSOLUTE @ y[:3], (ABSOLUTE @ y[3:]) / self.alpha))

    def contact_duration(self, effective_mass: float = 1.0) -> float | None:
        """π sqrt(m*/k): the undamped half-period of the point contact (non-dimensional)."""
        if not self.scenario.params.has_wall:
            return None
        return math.pi * math.sqrt(effective_mass / self.options["stiffness"])

    def _stats(self, raw: RawRun) -> RawRun:
        raw.stats.update({"integrator": self.integrator, "stiffness": self.options["stiffness"],
                          "stiffness_physical": self.stiffness_physical,
                          "dissipation": ("matched" if self.dissipation_physical is None
                                          else self.options["dissipation"])})
        return raw


class DrakeEngine(_DrakeEngine):
    """Drake MultibodyPlant, continuous time, Hunt–Crossley point contact, error-controlled integrators.

    Options (non-dimensional unless stated; besides the common ones of
    :mod:`mbxval.engines.plumbing` -- ``event_tol``, ``wall_clock_limit``,
    ``max_events_per_step``, ``max_rattle_impacts`` are used; ``rtol``/``atol``,
    ``v_stick``, ``persistent_contact`` do not apply):
        integrator: runge_kutta3 (default), runge_kutta5, bogacki_shampine3, radau3,
            implicit_euler (Drake's ``IntegratorBase`` schemes, all error-controlled).
        accuracy: the integrator's target accuracy (Drake: the infinity norm of its
            local error estimate per step, in rad and rad/s), default 1e-6.  Measured on the
            smooth scenario (10 time units): runge_kutta3's global error is 0.13-0.18 x
            accuracy (slope 0.97 from 1e-4 to 1e-10); bogacki_shampine3 4-5 x; runge_kutta5
            12-93 x; radau3 0.4-13 x; implicit_euler ~2e-1 accuracy^(1/2) (first order).
        max_step: the largest step (default 0.1).
        event_tol: witness isolation: the context's accuracy is set to 100 event_tol / α1,
            so Drake isolates onsets and separations to event_tol.
        stiffness, dissipation, v_floor: the contact (see :mod:`.contact`).
    """

    name = "drake"
    color = "tab:orange"
    default_integrator = "runge_kutta3"
    work_precision = CONTINUOUS
    compliance = ("stiffness", (1e4, 1e6, 1e8))
    #: the 6d fold is off the rigid one by -5.8e-4, -3.4e-4, -3.4e-5 at k = 1e4, 1e6, 1e8 (local
    #: orders 0.23 and 1.00 in the contact time, ``mbxval dynamics`` at the report's stiffnesses,
    #: before this declaration): 1e4 is short of the
    #: asymptotic range (and blue's Neimark-Sacker point is not in its predicted window there);
    #: the study's stiffnesses are Exudyn's penalty wall's, so the two compliant walls also
    #: compare at equal k
    dynamics_compliance = ("stiffness", (1e6, 1e7, 1e8))
    #: the study's rtol does not reach Drake's error control: its maps run runge_kutta5 at
    #: accuracy 1e-12.  An error-controlled map is noisy (its accepted steps change with the
    #: start), measured by :func:`~mbxval.comparisons.studies.continuation.orbits.map_noise` on
    #: blue's period map at q1 = 0.78828: at the default (runge_kutta3, accuracy 1e-6) Newton
    #: shooting never converged to 1e-10 (the study before it measured the noise); runge_kutta5
    #: falls with the accuracy at an order near 1 (``tests/studies/test_map_noise.py`` prints it
    #: at 1e-7 and 1e-9) to 3.9e-11-1.2e-10 at 1e-12, 206-299 s a cell of 210-330 periods
    #: (``reports/dynamics/drake``).  There the central tangent's step rises to 4.4e-5-6.3e-5 and
    #: its error to ~3e-6 (``noise_settings``): blue's Neimark-Sacker point located to ~1e-7
    #: (|μ| moves 29 per unit q1 there)
    dynamics_options = {"integrator": "runge_kutta5", "accuracy": 1e-12}

    @classmethod
    def relative_work(cls, options: dict, scenario) -> float:
        """Error-controlled third-order steps: work ∝ accuracy^(-1/3), and ∝ k^(1/4) (steps per
        contact ∝ its duration π/√k)."""
        w = (1e-6 / options.get("accuracy", 1e-6)) ** (1 / 3)
        return w * (options.get("stiffness", 1e6) / 1e6) ** 0.25
    capabilities = Capabilities(contact=("soft", "hunt-crossley"), integrators=INTEGRATORS,
                                spectra=("perturbation",),
                                restart=True, persistent_contact=False, multi_contact=True,
                                coordinates="minimal", time="physical")
    _integrators = INTEGRATORS
    _own = {
        "accuracy": Option("tolerance", 1e-6, "target accuracy of Drake's error control"),
        "max_step": Option("positive", 0.1, "largest integration step (non-dimensional)"),
    }

    def __init__(self, scenario: Scenario, **options):
        super().__init__(scenario, **options)
        o = self.options
        ph = self.physical
        self.chain = build_chain(
            ph, time_step=0.0, stiffness=self.stiffness_physical,
            dissipation=self.dissipation_physical or 0.0,
            watcher_factory=lambda plant: _watch_factory(plant, ph))
        with quiet_drake():
            self.simulator = Simulator(self.chain.diagram)
        integ = ResetIntegratorFromFlags(self.simulator, o["integrator"], o["max_step"] / self.alpha)
        integ.set_target_accuracy(o["accuracy"])
        self.simulator.get_mutable_context().SetAccuracy(100.0 * o["event_tol"] / self.alpha)

    def error_law(self) -> ErrorLaw:
        """With a wall: k^(-1/2) (the Hunt–Crossley contact lasts π sqrt(m*/k)), at an accuracy
        that resolves it; without one: Drake's error control, ∝ accuracy."""
        o = self.options
        if self.scenario.params.has_wall:
            return stiffness_law("hunt-crossley", o["stiffness"])
        return tolerance_law(o["integrator"], o["accuracy"], None, option="accuracy", setting="accuracy")

    def _simulate_impl(self, x0, t0, grid, t_end) -> RawRun:
        raw = ContinuousRun(self, x0, t0, grid, t_end).execute()
        raw.stats["accuracy"] = self.options["accuracy"]
        return self._stats(raw)


def _watch_factory(plant, physical):
    # the rods are the plant's bodies rod1..3 (added in that order by build.add_chain)
    bodies = [plant.GetBodyByName(f"rod{i + 1}") for i in range(3)]
    offsets = [np.array([0.0, -physical.length[i], 0.0]) for i in range(3)]
    return Watch(plant, bodies, offsets, physical.wall_depth)


#: ω Δt of the discrete plant's softest rung in ``mbxval dynamics`` (unit effective mass): the
#: largest at which finding D1's law of the step's restitution, e_eff = exp(−π ω Δt/2), holds
#: to 3 % of the loss (its first-order part (π/2) ω Δt to 8 %; ``reports/engine-findings.md``),
#: the cheapest ladder whose rungs lie in that law's range
#: (:meth:`DrakeDiscreteEngine.dynamics_rung`)
LADDER_OMEGA_DT = 0.1


class DrakeDiscreteEngine(_DrakeEngine):
    """Drake MultibodyPlant, discrete time (time_step > 0), Drake's default discrete contact solver.

    Options (non-dimensional unless stated; common ones as for ``drake``):
        time_step: the plant's step Δt (default 2π/(ω1 N), N = ``steps_per_period``);
            Drake's step is Δt / α1 [s].
        discrete_approximation: lagged (Drake's default), similar or sap.
        stiffness, dissipation, v_floor: the contact (see :mod:`.contact`; 'sap' models
            dissipation by a relaxation time instead and ignores d).
    """

    name = "drake-discrete"
    color = "tab:brown"
    default_integrator = "discrete"
    work_precision = DISCRETE
    compliance = ("stiffness", (1e4, 1e6))
    #: the continuous plant's stiffnesses (``DrakeEngine.dynamics_compliance``), each at a step
    #: refined with it (:meth:`dynamics_rung`), so the two plants compare at equal k
    dynamics_compliance = ("stiffness", (1e6, 1e7, 1e8))

    @classmethod
    def dynamics_rung(cls, value: float) -> dict:
        """Stiffness k and the step Δt = LADDER_OMEGA_DT sqrt(k0) / k (k0 the softest rung's).

        A transition of the discrete plant is off the rigid one by two parts: its contact's,
        ∝ the contact time τ = π/ω (ω = sqrt(k), unit effective mass; the continuous plant's
        order 1, ``reports/dynamics/drake``), and its step's, which takes 1 − e_eff =
        (π/2) ω Δt of the restitution at every impact (finding D1, measured at e = 1,
        ``reports/engine-findings.md``).  At a fixed step the second grows with k; both fall
        at order 1 in τ only when ω Δt does: ω Δt = LADDER_OMEGA_DT τ/τ0, Δt ∝ τ² ∝ 1/k.  Its
        work per period therefore grows as k (``relative_work``: 1/Δt)."""
        k0 = min(cls.dynamics_compliance[1])
        return {"stiffness": float(value), "time_step": LADDER_OMEGA_DT * math.sqrt(k0) / float(value)}

    @classmethod
    def relative_work(cls, options: dict, scenario) -> float:
        """Fixed steps Δt (default 2π/(ω1 steps_per_period)): work ∝ 1/Δt."""
        n = options.get("steps_per_period", scenario.run.steps_per_period)
        dt = options.get("time_step") or scenario.period / n
        return (scenario.period / scenario.run.steps_per_period) / dt
    findings = {"declared law": "Drake's discrete contact loses restitution numerically (1 - e_eff/e ~ "
                "3 dt sqrt(k) while small; nearly plastic, chattering impacts near a rigid wall): the "
                "state after an impact does not converge at first order in dt at affordable steps "
                "(reports/engine-findings.md)"}
    capabilities = Capabilities(contact=("soft", "hunt-crossley"), integrators=("discrete",),
                                spectra=("perturbation",),
                                restart=True, persistent_contact=False, multi_contact=True,
                                coordinates="minimal", time="physical", impacts="stepped")
    _integrators = ("discrete",)
    _own = {
        "time_step": Option("positive", None, "the plant's time step (non-dimensional; default "
                            "2π/(ω1 steps_per_period))"),
        "discrete_approximation": Option("choice", "lagged", "Drake's discrete contact approximation",
                                         choices=DISCRETE_APPROXIMATIONS),
    }

    def __init__(self, scenario: Scenario, **options):
        super().__init__(scenario, **options)
        o = self.options
        dt = o["time_step"]
        if dt is None:
            dt = 2.0 * math.pi / (scenario.params.omega1 * o["steps_per_period"])
        self.time_step = float(dt)
        self.chain = build_chain(self.physical, time_step=self.time_step / self.alpha,
                                 stiffness=self.stiffness_physical,
                                 dissipation=self.dissipation_physical or 0.0,
                                 discrete_approximation=o["discrete_approximation"])
        with quiet_drake():
            self.context = self.chain.diagram.CreateDefaultContext()

    def error_law(self) -> ErrorLaw:
        """The plant's time step Δt: Drake's discrete update is first order in it."""
        return ErrorLaw(line="discrete", setting="dt", value=self.time_step, order=1.0,
                        option="time_step", theory="Drake's discrete (semi-implicit) update: global "
                        "error O(dt)")

    def _simulate_impl(self, x0, t0, grid, t_end) -> RawRun:
        raw = DiscreteRun(self, x0, t0, grid, t_end).execute()
        raw.stats["discrete_approximation"] = self.options["discrete_approximation"]
        return self._stats(raw)
