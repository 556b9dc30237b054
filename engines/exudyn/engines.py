"""Exudyn engines: minimal coordinates, redundant coordinates, compliant (penalty) wall.

All three are built from the scenario's PHYSICAL parameters in Exudyn's own terms (bodies,
joints, inertias, gravity, dampers, loads, contact; see :mod:`.build`), integrate in
physical time τ and hand back non-dimensional absolute angles (t = α1 τ, Eq. 16-17), so a
comparison with the reference also checks the non-dimensionalisation.  No engine evaluates
the reference model: gaps, contact normals, mass matrices and right-hand sides are Exudyn's.

* :class:`ExudynMinimalEngine` ``exudyn-minimal`` -- ``ObjectKinematicTree`` (relative joint
  angles), explicit ``MainSolverExplicit``: RK44 on the paper's fixed step (default) or DOPRI5;
  rigid wall, event-driven (:mod:`.events`), impacts by the generalised Newton rule on the
  active set with Exudyn's mass matrix and marker Jacobians; resting points held by Exudyn's
  wall joints (``ObjectJointSpherical``, y only) on a second copy of the tree integrated by
  the implicit trapezoidal rule (16 substeps per step), the normal force their multiplier.
  With RK44, free flight advances in chunks of lattice steps recorded by Exudyn's sensors
  (:mod:`.chunks`); DOPRI5 runs step by step.
* :class:`ExudynRedundantEngine` ``exudyn-redundant`` -- ``ObjectRigidBody2D`` +
  ``ObjectJointRevolute2D``; explicit solvers refuse the joint constraints, so the implicit
  trapezoidal rule with index-2 constraints (TrapezoidalIndex2, second order); the impact map
  is the KKT system with the constraint Jacobian (``ComputeJacobianAE``), equal to the
  minimal-coordinate map; resting points by the wall joints of a second copy of the system
  (free flight runs on the chain alone, in chunks of lattice steps recorded by Exudyn's
  sensors, :mod:`.chunks`, projected back onto the joints where a chunk ends, :mod:`.redundant`).
* :class:`ExudynPenaltyEngine` ``exudyn-penalty`` -- the tree with a compliant wall (stiffness
  k, restitution-matched loading/unloading law): DOPRI5 for free flight and impacts,
  Exudyn's generalized-α for resting contact (:mod:`.penalty`); converges to the rigid result
  like k^(-1/2) (its error law, :meth:`ExudynPenaltyEngine.error_law`, measured by
  ``mbxval calibrate`` and ``mbxval workprecision``).

Engine costs are measured by ``mbxval bench``; the model probes of ``mbxval crosscheck`` are in
:mod:`.probe`.
"""
from __future__ import annotations

import math

import exudyn as exu
import numpy as np

from mbxval.reference.results import EngineError, SimulationError
from mbxval.reference.scenario import Scenario, ScenarioError

from ..laws import ErrorLaw, step_law, stiffness_law, tolerance_law
from ..plumbing import STIFFNESS_BOUNDS, EngineOptionError, Option, check_rk4_step, parse_options
from ..protocol import Capabilities, Engine, RawRun
from .build import build_redundant, build_tree
from .events import EventOptions, run_event_driven
from .penalty import run_penalty
from .redundant import RedundantStepper
from .steppers import TreeStepper
from .workprecision import MINIMAL, PENALTY, REDUNDANT

__all__ = ["ExudynMinimalEngine", "ExudynRedundantEngine", "ExudynPenaltyEngine"]

DEFAULT_STIFFNESS = 1e6  # non-dimensional, see ExudynPenaltyEngine


#: what the Exudyn engines change in the common options (plumbing.COMMON_OPTIONS): the rattle
#: guard is this loop's own rule (see :mod:`.events`) with its own default
_DEFAULTS = {"max_rattle_impacts": 100}


class _ExudynEngine(Engine):
    """Options and the physical model shared by the Exudyn engines.

    Options are parsed once by :func:`~mbxval.engines.plumbing.parse_options`: the common
    set (integrator, steps_per_period, rtol, atol, event_tol overriding the scenario's
    ``[run]``; v_stick, persistent_contact, max_events_per_step, max_rattle_impacts,
    gap_tol, wall_clock_limit) plus the engine's own ``_own``; ``_unused`` common options
    mean nothing to an engine and are refused when given.  Every bad option raises
    :class:`~mbxval.engines.plumbing.EngineOptionError` naming the engine and the option.
    """

    distributions = ("exudyn",)
    install = "pip install exudyn"
    probe_family = "exudyn"
    library_timing = "profile"
    library_markers = ("exudyn",)

    @classmethod
    def model_probes(cls, physical) -> list:
        from .probe import probes
        return probes(physical)

    _own: dict = {}
    _unused: tuple = ()

    def __init__(self, scenario: Scenario, **options):
        opts = parse_options(self.name, options, scenario.run, self._own,
                             integrators=self.capabilities.integrators, defaults=_DEFAULTS)
        for name in self._unused:
            if options.get(name) is not None:
                raise EngineOptionError(f"{self.name}: option {name}: not used by this engine "
                                        f"(its own options: {', '.join(sorted(self._own)) or 'none'})")
        super().__init__(scenario, **opts)
        self.scenario = scenario = scenario.with_run(
            steps_per_period=opts["steps_per_period"], rtol=opts["rtol"], atol=opts["atol"],
            event_tol=opts["event_tol"])
        try:
            self.physical = scenario.physical
            self.scaling = scenario.scaling
        except ScenarioError as exc:
            raise EngineError(f"{self.name}: {exc}") from None
        self.has_wall = scenario.params.has_wall
        self.integrator = opts["integrator"]
        self.event_tol = opts["event_tol"]
        if self.integrator == "rk4":
            check_rk4_step(self.name, scenario, opts["steps_per_period"])

    @classmethod
    def version(cls) -> str:
        return exu.__version__

    def _event_options(self):
        o = self.options
        return EventOptions(engine=self.name, restitution=self.physical.restitution, has_wall=self.has_wall,
                            event_tol=o["event_tol"], v_stick=o["v_stick"],
                            max_events_per_step=o["max_events_per_step"],
                            max_rattle_impacts=o["max_rattle_impacts"], gap_tol=o["gap_tol"],
                            wall_clock_limit=o["wall_clock_limit"],
                            persistent_contact=o["persistent_contact"])

    def _simulate_impl(self, x0, t0, grid, t_end) -> RawRun:
        raw = run_event_driven(self.stepper, x0, t0, grid, t_end, self._event_options())
        raw.stats["integrator"] = self.integrator
        return raw

    def impact_map(self, x, constraint: int, t: float = 0.0) -> np.ndarray:
        """The engine's impact map on constraint 1, 2 or 3 (Eq. 20-23) at state x (6,) -> (6,)."""
        if constraint not in (1, 2, 3):
            raise EngineError(f"{self.name}: constraint must be 1, 2 or 3, got {constraint!r}")
        self.stepper.set_state(np.asarray(x, float), float(t))
        self.stepper.apply_impact(constraint - 1, self.physical.restitution)
        return self.stepper.state()

    def gaps(self, x, t: float = 0.0):
        """Exudyn's gaps h_i (Eq. 36) and rates at state x: two arrays of shape (3,)."""
        self.stepper.set_state(np.asarray(x, float), float(t))
        return self.stepper.gap_values(), self.stepper.gap_rates()


class ExudynMinimalEngine(_ExudynEngine):
    """Exudyn ObjectKinematicTree (minimal coordinates), explicit RK44/DOPRI5, event-driven rigid wall.

    Options (the common set, :data:`mbxval.engines.plumbing.COMMON_OPTIONS`):
        integrator: 'rk4' (RK44 on the scenario's fixed step 2π/(ω1 N); default, or the
            scenario's ``run.integrator``) or 'dopri5' (DOPRI5, rtol/atol of the scenario,
            maximum step and event-check interval 2π/(ω1 N)).
        steps_per_period, rtol, atol, event_tol: override the scenario's ``[run]``.
        v_stick: an impact slower than this (non-dimensional gap rate) while the free motion
            presses into the wall holds the point on the wall (default 1e-6).
        persistent_contact: hold resting points on the wall (default true: Exudyn's wall
            joints, see below); false: such an impact, or a resting start, stops the run
            (Status.IMPACT_ACCUMULATION).
        contact_substeps: implicit steps per lattice step while points are held (default 16:
            the held phases' trapezoidal rule is second order; at 16 substeps its error on the
            contact times is below 5e-7 on the built-in contact scenarios, at 8 it reaches
            1.5e-6 -- tests/engines/test_exudyn_held.py).
        max_events_per_step: impacts allowed in one step before Status.MAX_EVENTS (1000).
        max_rattle_impacts: a run of this many consecutive impacts of one point stops the run
            (IMPACT_ACCUMULATION); this loop's rule: each less than one step after the last,
            with the free motion pressing the point into the wall (default 100; 0: never,
            leaving only the v_stick rule).
        gap_tol: penetration tolerance on h_i (1e-9, units of l1; see
            :func:`.events.allowed_penetration`).
        wall_clock_limit: seconds after which a run stops with Status.TIME_LIMIT (3600).
        newton_rtol: Newton tolerance of the held phases' implicit steps (1e-12: at 1e-10 the
            multipliers' Newton error moves the release times by ~1e-7).

    Resting contact (CONTACT_RULE.md rules 2-3): free flight is the explicit solver on the
    tree; while points are held the same chain, built a second time with its wall joints
    (:func:`~.build.add_wall_joints`: ``ObjectJointSpherical`` on the point markers, only y
    constrained), is integrated by Exudyn's implicit trapezoidal rule with the held points'
    joints active, and the wall's normal force is the joints' Lagrange multiplier; a point is
    released where it reaches zero (located to event_tol).
    """

    name = "exudyn-minimal"
    color = "tab:blue"
    work_precision = MINIMAL
    capabilities = Capabilities(contact=("rigid",), integrators=("rk4", "dopri5"), spectra=("perturbation",),
                                restart=True, persistent_contact=True, multi_contact=True,
                                coordinates="minimal", time="physical")
    _own = {"contact_substeps": Option("count", 16, "implicit steps per lattice step while points are held",
                                       minimum=1),
            "newton_rtol": Option("tolerance", 1e-12, "Newton tolerance of the held phases' implicit steps")}

    def __init__(self, scenario: Scenario, **options):
        super().__init__(scenario, **options)
        scenario = self.scenario  # with any run-option overrides
        self.model = build_tree(self.physical, record=self.integrator == "rk4")
        self.held_model = build_tree(self.physical, wall_joints=True) if self.has_wall else None
        self.stepper = TreeStepper(self.model, self.scaling, scenario.step, self.integrator,
                                   rtol=scenario.run.rtol, atol=scenario.run.atol, engine=self.name,
                                   held_model=self.held_model, substeps=self.options["contact_substeps"],
                                   newton_rtol=self.options["newton_rtol"])
        self.stepper.drift_tol = 0.1 * self.options["gap_tol"]

    def error_law(self) -> ErrorLaw:
        """RK44 on the lattice step h = 2π/(ω1 N): h⁴; DOPRI5: proportional to rtol (atol scaled
        with it; its steps bounded by the lattice step)."""
        o = self.options
        if self.integrator == "rk4":
            return step_law("rk4", self.scenario.period, o["steps_per_period"], 4.0,
                            "Exudyn's RK44 on the lattice step: global error O(h^4)")
        return tolerance_law("dopri5", o["rtol"], o["atol"])


class ExudynRedundantEngine(_ExudynEngine):
    """Exudyn ObjectRigidBody2D + ObjectJointRevolute2D (redundant coordinates), implicit trapezoidal rule, rigid wall.

    Options:
        integrator: 'trapezoidal' only (Exudyn's TrapezoidalIndex2: Newmark beta = 1/4,
            gamma = 1/2, index-2 constraints; second order, on the scenario's step).  The
            explicit solvers ignore the joints; generalized-alpha is not offered because its
            algorithmic accelerations cannot be rewound for event location.
        newton_rtol: Newton tolerance of the implicit steps (1e-10).
        project: after every step put the centres of mass back on the joints from the
            rotations and their rates (default True; index-2 joints drift on position
            level, see ``RedundantStepper._project``).
        steps_per_period, event_tol, v_stick, persistent_contact, max_events_per_step,
        max_rattle_impacts, gap_tol, wall_clock_limit: as for exudyn-minimal.

    Resting contact: the wall joints (:func:`~.build.add_wall_joints`) are part of the same
    system; a held point's joint is switched active and the same trapezoidal rule, on the same
    step, enforces it; the wall's normal force is its Lagrange multiplier.
    """

    name = "exudyn-redundant"
    color = "tab:cyan"
    default_integrator = "trapezoidal"
    work_precision = REDUNDANT
    capabilities = Capabilities(contact=("rigid",), integrators=("trapezoidal",), spectra=("perturbation",),
                                restart=True, persistent_contact=True, multi_contact=True,
                                coordinates="redundant", time="physical")
    _own = {"newton_rtol": Option("tolerance", 1e-10, "Newton tolerance of the implicit steps"),
            "project": Option("bool", True, "put the centres of mass back on the joints after each step")}

    def __init__(self, scenario: Scenario, **options):
        super().__init__(scenario, **options)
        scenario = self.scenario  # with any run-option overrides
        self.model = build_redundant(self.physical, scenario.x0[:3], wall_joints=False, record=True)
        self.held_model = build_redundant(self.physical, scenario.x0[:3]) if self.has_wall else None
        self.stepper = RedundantStepper(self.model, self.scaling, scenario.step,
                                        newton_rtol=self.options["newton_rtol"],
                                        project=self.options["project"], engine=self.name,
                                        held_model=self.held_model)
        self.stepper.drift_tol = 0.1 * self.options["gap_tol"]

    def error_law(self) -> ErrorLaw:
        """Exudyn's TrapezoidalIndex2 (Newmark β = 1/4, γ = 1/2) on h = 2π/(ω1 N): h²."""
        return step_law("trapezoidal", self.scenario.period, self.options["steps_per_period"], 2.0,
                        "the trapezoidal rule (Newmark 1/4, 1/2) on index-2 joints: global error O(h^2)")


class ExudynPenaltyEngine(_ExudynEngine):
    """Exudyn ObjectKinematicTree with a compliant wall (penalty contact, restitution-matched), DOPRI5 + implicit rest.

    The wall is the tree's symbolic ``forceUserFunction`` (see
    :func:`.build.add_penalty_contacts`): at each of O2, O3, O4 a normal force k δ while
    the point moves into the wall and e² k δ while it moves out, which returns exactly e
    times the normal velocity in the rigid limit, whatever the effective mass and speed.

    Options:
        stiffness: k non-dimensional (default 1e6): force in units of M1 / l1 per unit
            penetration in units of l1, i.e. k_phys = k M1 / l1² [N/m] (M1 of Eq. 13).
        stiffness_physical: k_phys in N/m instead (give one of the two).
        integrator: 'dopri5' (the only one: the contact needs step-size control).
        steps_per_period, rtol, atol, event_tol: override the scenario's ``[run]``.
        gap_tol: an initial gap below -gap_tol is an error (1e-9, units of l1).
        wall_clock_limit: as for exudyn-minimal (checked before every solver call, DOPRI5 and
            implicit alike).
        rest_after: a contact longer than this many nominal contact durations T_c rests and is
            recorded as a contact phase (default 4).
        rest_rho: spectral radius of the resting phases' generalized-α steps (default 0).
        (v_stick, persistent_contact, max_events_per_step and max_rattle_impacts belong to a
        rigid wall and are refused.)

    Contacts are reported as impacts (time of maximum penetration, velocity at first touch
    and at separation; see :mod:`.penalty`), resting ones also as contact phases with their
    normal force.  DOPRI5 integrates free flight and impacts; a point resting on the wall is
    integrated by Exudyn's generalized-α (the stiff contact implicitly, on the lattice step).
    Errors against the rigid limit scale like the contact time, π/2 sqrt(m*/k) (1 + 1/e),
    i.e. k^(-1/2).
    """

    name = "exudyn-penalty"
    color = "tab:purple"
    default_integrator = "dopri5"
    work_precision = PENALTY
    compliance = ("stiffness", (1e4, 1e6, 1e8))
    #: blue's orbit at q1 = 0.78828 is 9.6e-3, 2.8e-3, 8.8e-4 off the rigid one at these (order 1
    #: in the contact time, measured); the report's softer 1e4 (a contact 10 times longer than
    #: at 1e6) is left to the sweep of the report
    dynamics_compliance = ("stiffness", (1e6, 1e7, 1e8))

    @classmethod
    def relative_work(cls, options: dict, scenario) -> float:
        """DOPRI5's tolerance law, times k^(1/4) (steps per contact ∝ its duration π/√k)."""
        w = super().relative_work(options, scenario)
        return w * (options.get("stiffness", 1e6) / 1e6) ** 0.25
    capabilities = Capabilities(contact=("penalty",), integrators=("dopri5",), spectra=("perturbation",),
                                restart=True, persistent_contact=False, multi_contact=True,
                                coordinates="minimal", time="physical")
    _own = {"stiffness": Option("positive", None, "k, non-dimensional (default 1e6)", bounds=STIFFNESS_BOUNDS),
            "stiffness_physical": Option("positive", None, "k in N/m"),
            "rest_after": Option("positive", 4.0, "a contact longer than this many nominal contact "
                                 "durations rests (and is a contact phase)"),
            "rest_rho": Option("nonnegative", 0.0, "spectral radius of the resting phases' "
                               "generalized-alpha steps (< 1: the stiff mode is damped out)")}
    _unused = ("v_stick", "persistent_contact", "max_events_per_step", "max_rattle_impacts")

    def __init__(self, scenario: Scenario, **options):
        super().__init__(scenario, **options)
        self.options["persistent_contact"] = False  # no point is held: it rests on the springs
        scenario = self.scenario  # with any run-option overrides
        sc = self.scaling
        k, k_phys = self.options["stiffness"], self.options["stiffness_physical"]
        if k is not None and k_phys is not None:
            raise EngineOptionError(f"{self.name}: options stiffness and stiffness_physical: give only one")
        if k_phys is not None:
            self.stiffness_physical = k_phys
            self.stiffness = k_phys * sc.l1**2 / sc.M1
        else:
            self.stiffness = DEFAULT_STIFFNESS if k is None else k
            self.stiffness_physical = self.stiffness * sc.M1 / sc.l1**2
        if not self.stiffness <= STIFFNESS_BOUNDS[1]:
            raise EngineOptionError(f"{self.name}: option stiffness_physical: {k_phys:g} N/m is k = "
                                    f"{self.stiffness:g} non-dimensional, above {STIFFNESS_BOUNDS[1]:g}: "
                                    f"{STIFFNESS_BOUNDS[2]}")
        self.options.update(stiffness=self.stiffness, stiffness_physical=self.stiffness_physical)
        self.model = build_tree(self.physical, penalty=(self.stiffness_physical, self.physical.restitution))
        self.stepper = TreeStepper(self.model, sc, scenario.step, "dopri5", rtol=scenario.run.rtol,
                                   atol=scenario.run.atol, engine=self.name)

    def _simulate_impl(self, x0, t0, grid, t_end) -> RawRun:
        if self.has_wall:
            g = self.gaps(x0, t0)[0]
            gap_tol = self.options["gap_tol"]
            if np.any(g < -gap_tol):
                i = int(np.argmin(g))
                raise SimulationError(f"{self.name}: the initial state penetrates the wall: "
                                      f"h{i + 1} = {g[i]:.6g} < -gap_tol = -{gap_tol:g} (Eq. 36)")
        if not self.options["rest_rho"] <= 1.0:
            raise EngineOptionError(f"{self.name}: option rest_rho: must be in [0, 1], got {self.options['rest_rho']}")
        raw = run_penalty(self.stepper, x0, t0, grid, t_end, engine=self.name, has_wall=self.has_wall,
                          stiffness_physical=self.stiffness_physical, restitution=self.physical.restitution,
                          event_tol=self.event_tol, wall_clock_limit=self.options["wall_clock_limit"],
                          rest_after=self.options["rest_after"], rest_rho=self.options["rest_rho"])
        raw.stats.update({"integrator": self.integrator, "stiffness": self.stiffness,
                          "stiffness_physical": self.stiffness_physical})
        return raw

    def impact_map(self, x, constraint, t=0.0):
        raise EngineError(f"{self.name}: a compliant wall has no impact map")

    def error_law(self) -> ErrorLaw:
        """With a wall: k^(-1/2) (the contact time π/2 sqrt(m*/k) (1 + 1/e)); DOPRI5 (at the
        scenario's rtol) resolves the contacts far below it.  Without one: DOPRI5, ∝ rtol."""
        if self.has_wall:
            return stiffness_law("penalty", self.stiffness)
        o = self.options
        return tolerance_law("dopri5", o["rtol"], o["atol"])

    def contact_duration(self, effective_mass: float = 1.0) -> float | None:
        """T_c = π/2 sqrt(m*/k) (1 + 1/e): a quarter period loading at stiffness k, a quarter
        unloading at e² k (non-dimensional; m* the point's effective mass 1/(∇h M⁻¹ ∇hᵀ))."""
        if not self.has_wall:
            return None
        e = max(self.physical.restitution, 1e-3)
        return 0.5 * math.pi * math.sqrt(effective_mass / self.stiffness) * (1.0 + 1.0 / e)
