"""Exudyn engines: minimal coordinates, redundant coordinates, compliant (penalty) wall.

All three are built from the scenario's PHYSICAL parameters in Exudyn's own terms (bodies,
joints, inertias, gravity, dampers, loads, contact; see :mod:`.build`), integrate in
physical time τ and hand back non-dimensional absolute angles (t = α1 τ, Eq. 16-17), so a
comparison with the reference also checks the non-dimensionalisation.  No engine evaluates
the reference model: gaps, contact normals, mass matrices and right-hand sides are Exudyn's.

* :class:`ExudynMinimalEngine` ``exudyn-minimal`` -- ``ObjectKinematicTree`` (relative joint
  angles), explicit ``MainSolverExplicit``: RK44 on the paper's fixed step (default) or DOPRI5;
  rigid wall, event-driven (:mod:`.events`), impacts by the generalised Newton rule with
  Exudyn's mass matrix and marker Jacobians.
* :class:`ExudynRedundantEngine` ``exudyn-redundant`` -- ``ObjectRigidBody2D`` +
  ``ObjectJointRevolute2D``; explicit solvers refuse the joint constraints, so the implicit
  trapezoidal rule with index-2 constraints (TrapezoidalIndex2, second order); the impact map
  is the KKT system with the constraint Jacobian (``ComputeJacobianAE``), equal to the
  minimal-coordinate map.
* :class:`ExudynPenaltyEngine` ``exudyn-penalty`` -- the tree with a compliant wall (stiffness
  k, restitution-matched loading/unloading law), DOPRI5; converges to the rigid result like
  k^(-1/2) (:func:`penalty_convergence`).

Module functions for the driver: :func:`crosscheck_checks` (Exudyn's mass matrix, right-hand
side and contact kinematics against the reference model, for ``mbxval crosscheck``),
:func:`penalty_convergence` (engine costs are measured by ``mbxval bench``).
"""
from __future__ import annotations

import math

import numpy as np

import exudyn as exu

from mbxval.reference.results import EngineError, SimulationError
from mbxval.reference.scenario import Scenario, ScenarioError

from ..protocol import Capabilities, Engine, RawRun
from .build import RELATIVE_INV, build_redundant, build_tree
from .events import EventOptions, run_event_driven
from .penalty import run_penalty
from .steppers import RedundantStepper, TreeStepper

__all__ = ["ExudynMinimalEngine", "ExudynRedundantEngine", "ExudynPenaltyEngine",
           "crosscheck_checks", "penalty_convergence", "fit_order"]

DEFAULT_STIFFNESS = 1e6  # non-dimensional, see ExudynPenaltyEngine


def _number(engine: str, name: str, value, *, positive=True, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise EngineError(f"{engine}: option {name}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0.0):
        raise EngineError(f"{engine}: option {name}: must be a positive finite number, got {value!r}")
    if integer:
        if v != int(v):
            raise EngineError(f"{engine}: option {name}: must be an integer, got {value!r}")
        return int(v)
    return v


class _ExudynEngine(Engine):
    """Option checking and the physical model shared by the Exudyn engines.

    Every Exudyn engine also takes the scenario's run options ``steps_per_period``,
    ``rtol``, ``atol`` and ``event_tol`` as engine options (overriding ``[run]``).
    """

    _allowed: dict = {}
    #: run options of the scenario that every Exudyn engine also takes as options
    _run_options = ("steps_per_period", "rtol", "atol", "event_tol")

    def __init__(self, scenario: Scenario, **options):
        super().__init__(scenario, **options)
        unknown = sorted(set(options) - set(self._allowed) - set(self._run_options))
        if unknown:
            allowed = sorted(set(self._allowed) | set(self._run_options))
            raise EngineError(f"{self.name}: option {unknown[0]}: unknown (allowed: {', '.join(allowed)})")
        run = {k: options[k] for k in self._run_options if options.get(k) is not None}
        if run:
            for k, v in run.items():
                integer = k == "steps_per_period"
                run[k] = _number(self.name, k, v, integer=integer)
                if integer and run[k] < 4:
                    raise EngineError(f"{self.name}: option steps_per_period: must be >= 4, got {v!r}")
            scenario = scenario.with_run(**run)
            self.scenario = scenario
        try:
            self.physical = scenario.physical
            self.scaling = scenario.scaling
        except ScenarioError as exc:
            raise EngineError(f"{self.name}: {exc}") from None
        self.has_wall = scenario.params.has_wall
        run = scenario.run
        self.event_tol = run.event_tol
        self.v_stick = _number(self.name, "v_stick", options.get("v_stick", 1e-6))
        self.max_events = _number(self.name, "max_events_per_step",
                                  options.get("max_events_per_step", 1000), integer=True)
        rattle = options.get("rattle_impacts", 100)
        self.rattle_impacts = 0 if rattle == 0 else _number(self.name, "rattle_impacts", rattle, integer=True)

    @classmethod
    def version(cls) -> str:
        return exu.__version__

    def _integrator(self, default, allowed):
        value = self.options.get("integrator", default)
        if value not in allowed:
            raise EngineError(f"{self.name}: option integrator: expected one of {allowed}, got {value!r}")
        return value

    def _event_options(self):
        return EventOptions(engine=self.name, restitution=self.physical.restitution, has_wall=self.has_wall,
                            event_tol=self.event_tol, v_stick=self.v_stick,
                            max_events_per_step=self.max_events, rattle_impacts=self.rattle_impacts)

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

    Options:
        integrator: 'rk4' (RK44 on the scenario's fixed step 2π/(ω1 N); default, or the
            scenario's ``run.integrator``) or 'dopri5' (DOPRI5, rtol/atol of the scenario,
            maximum step and event-check interval 2π/(ω1 N)).
        v_stick: impacts slower than this (non-dimensional gap rate) while the free motion
            presses into the wall stop the run (Status.IMPACT_ACCUMULATION), default 1e-6.
        max_events_per_step: impacts allowed in one step before Status.MAX_EVENTS (1000).
        rattle_impacts: stop (IMPACT_ACCUMULATION) after this many consecutive impacts of one
            point less than one step apart while the free motion presses it into the wall
            (100; 0 switches this guard off and leaves only the v_stick rule).
    """

    name = "exudyn-minimal"
    capabilities = Capabilities(contact=("rigid",), integrators=("rk4", "dopri5"), spectra=("perturbation",),
                                restart=True, persistent_contact=False, coordinates="minimal",
                                time="physical")
    _allowed = {"integrator": None, "v_stick": None, "max_events_per_step": None, "rattle_impacts": None}

    def __init__(self, scenario: Scenario, **options):
        super().__init__(scenario, **options)
        scenario = self.scenario  # with any run-option overrides
        self.integrator = self._integrator(scenario.run.integrator, ("rk4", "dopri5"))
        self.model = build_tree(self.physical)
        self.stepper = TreeStepper(self.model, self.scaling, scenario.step, self.integrator,
                                   rtol=scenario.run.rtol, atol=scenario.run.atol, engine=self.name)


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
        v_stick, max_events_per_step, rattle_impacts: as for exudyn-minimal.
    """

    name = "exudyn-redundant"
    capabilities = Capabilities(contact=("rigid",), integrators=("trapezoidal",), spectra=("perturbation",),
                                restart=True, persistent_contact=False, coordinates="redundant",
                                time="physical")
    _allowed = {"integrator": None, "v_stick": None, "max_events_per_step": None, "rattle_impacts": None,
                "newton_rtol": None, "project": None}

    def __init__(self, scenario: Scenario, **options):
        super().__init__(scenario, **options)
        scenario = self.scenario  # with any run-option overrides
        self.integrator = self._integrator("trapezoidal", ("trapezoidal",))
        tol = _number(self.name, "newton_rtol", options.get("newton_rtol", 1e-10))
        project = options.get("project", True)
        if not isinstance(project, bool):
            raise EngineError(f"{self.name}: option project: expected true or false, got {project!r}")
        self.model = build_redundant(self.physical, scenario.x0[:3])
        self.stepper = RedundantStepper(self.model, self.scaling, scenario.step, newton_rtol=tol,
                                        project=project, engine=self.name)


class ExudynPenaltyEngine(_ExudynEngine):
    """Exudyn ObjectKinematicTree with a compliant wall (penalty contact, restitution-matched), DOPRI5.

    The wall is the tree's symbolic ``forceUserFunction`` (see
    :func:`.build.add_penalty_contacts`): at each of O2, O3, O4 a normal force k δ while
    the point moves into the wall and e² k δ while it moves out, which returns exactly e
    times the normal velocity in the rigid limit, whatever the effective mass and speed.

    Options:
        stiffness: k non-dimensional (default 1e6): force in units of M1 / l1 per unit
            penetration in units of l1, i.e. k_phys = k M1 / l1² [N/m] (M1 of Eq. 13).
        stiffness_physical: k_phys in N/m instead (give one of the two).
        integrator: 'dopri5' (the only one: the contact needs step-size control).

    Contacts are reported as impacts (time of maximum penetration, velocity at first touch
    and at separation; see :mod:`.penalty`).  Errors against the rigid limit scale like
    the contact time, π/2 sqrt(m*/k) (1 + 1/e), i.e. k^(-1/2).
    """

    name = "exudyn-penalty"
    capabilities = Capabilities(contact=("penalty",), integrators=("dopri5",), spectra=("perturbation",),
                                restart=True, persistent_contact=False, coordinates="minimal",
                                time="physical")
    _allowed = {"integrator": None, "stiffness": None, "stiffness_physical": None}

    def __init__(self, scenario: Scenario, **options):
        super().__init__(scenario, **options)
        scenario = self.scenario  # with any run-option overrides
        self.integrator = self._integrator("dopri5", ("dopri5",))
        sc = self.scaling
        if "stiffness" in options and "stiffness_physical" in options:
            raise EngineError(f"{self.name}: options stiffness and stiffness_physical: give only one")
        if "stiffness_physical" in options:
            self.stiffness_physical = _number(self.name, "stiffness_physical", options["stiffness_physical"])
            self.stiffness = self.stiffness_physical * sc.l1**2 / sc.M1
        else:
            self.stiffness = _number(self.name, "stiffness", options.get("stiffness", DEFAULT_STIFFNESS))
            self.stiffness_physical = self.stiffness * sc.M1 / sc.l1**2
        self.model = build_tree(self.physical, penalty=(self.stiffness_physical, self.physical.restitution))
        self.stepper = TreeStepper(self.model, sc, scenario.step, "dopri5", rtol=scenario.run.rtol,
                                   atol=scenario.run.atol, engine=self.name)

    def _simulate_impl(self, x0, t0, grid, t_end) -> RawRun:
        if self.has_wall:
            g = self.gaps(x0, t0)[0]
            if np.any(g < -1e-10):
                i = int(np.argmin(g))
                raise SimulationError(f"{self.name}: the initial state penetrates the wall: "
                                      f"h{i + 1} = {g[i]:.6g} < 0 (Eq. 36)")
        raw = run_penalty(self.stepper, x0, t0, grid, t_end, engine=self.name, has_wall=self.has_wall,
                          stiffness_physical=self.stiffness_physical, event_tol=self.event_tol)
        raw.stats.update({"integrator": self.integrator, "stiffness": self.stiffness,
                          "stiffness_physical": self.stiffness_physical})
        return raw

    def impact_map(self, x, constraint, t=0.0):
        raise EngineError(f"{self.name}: a compliant wall has no impact map")


# ---------------------------------------------------------------------------- crosscheck --

def _crosscheck_entry(name, errs, refs, tol, states, rods):
    errs, refs = np.asarray(errs, float), np.asarray(refs, float)
    rel = errs / np.maximum(refs, 1e-300)
    return {"name": name, "max_abs_error": float(errs.max()), "max_rel_error": float(rel.max()),
            "tolerance": float(tol), "passed": bool(rel.max() <= tol), "states": int(states), "rods": rods}


def crosscheck_checks(rng: np.random.Generator, n_states: int = 100) -> list[dict]:
    """Exudyn against the reference model at random states, identical and unequal rods.

    Mass matrix and right-hand side of the ObjectKinematicTree (``ComputeMassMatrix``,
    ``ComputeODE2RHS``; in θ and physical units) are mapped to absolute angles (M_ψ =
    T⁻ᵀ M_θ T⁻¹, f_ψ = T⁻ᵀ f_θ with ψ = T θ) and scaled to the non-dimensional Eq. 2
    (M_ψ / B1 against Eq. 4; f_ψ / M1 against F - B ψ̇² - C ψ̇ - D, Eq. 5-8, at τ = t/α1 and
    dψ/dτ = α1 ψ̇); the contact points and their Jacobians (markers) against Eq. 36 and its
    gradient; the redundant model's constrained accelerations (KKT of ``ComputeMassMatrix``,
    ``ComputeODE2RHS``, ``ComputeJacobianAE``) against ψ̈ of Eq. 2; the minimal-coordinate
    impact map against Eq. 22-23; and the redundant impact map against the minimal one.  Relative errors are norm-wise per state (worst state reported).
    """
    from mbxval.reference.model import model
    from mbxval.reference.params import paper_parameters, realize, scaling, to_nondim
    from mbxval.reference.scenario import load_scenario

    sets = {"identical": realize(paper_parameters()), "unequal": load_scenario("unequal-rods").physical}
    md = model()
    out = []
    for rods, ph in sets.items():
        sc = scaling(ph)
        nd = to_nondim(ph)
        p = nd.vector()
        tree = build_tree(ph)
        ts = TreeStepper(tree, sc, 0.01, "rk4", engine="exudyn-minimal")
        red = build_redundant(ph)
        rs = RedundantStepper(red, sc, 0.01, engine="exudyn-redundant")
        acc = {k: ([], []) for k in ("M", "f", "P", "J", "A", "N", "I")}
        for _ in range(n_states):
            x = np.r_[rng.uniform(-np.pi, np.pi, 3), rng.normal(0.0, 2.0, 3)]
            t = float(rng.uniform(0.0, 20.0))
            ts.set_state(x, t)
            Mth, fth = ts._mass_and_rhs()
            Mpsi = RELATIVE_INV.T @ Mth @ RELATIVE_INV / sc.B1
            fpsi = RELATIVE_INV.T @ fth / sc.M1
            Mr, Br, Cr, Dr, Fr = (np.array(a) for a in md.terms(x, t, p))
            rhs = (Fr - Br @ x[3:, None] ** 2 - Cr @ x[3:, None] - Dr).ravel()
            pts, jac = (np.array(a) for a in md.points(x, p))
            P = np.array([ts.mbs.GetMarkerOutput(m, exu.OutputVariableType.Position)[:2]
                          for m in tree.points]).ravel() / sc.l1
            J = np.vstack([np.array(ts.mbs.ComputeItem(m, exu.ComputeItemType.PositionJacobian))[:2, :3]
                           for m in tree.points]) @ RELATIVE_INV / sc.l1
            rs.set_state(x, t)
            qdd = rs.accelerations()[0]
            psi_dd = qdd[red.ltg[:, 2]] / sc.alpha1**2
            ref_dd = np.array(md.rhs(x, t, p)).ravel()[3:]
            k = int(rng.integers(1, 4))
            ts.set_state(x, t)
            ts.apply_impact(k - 1, ph.restitution)
            xm = ts.state()
            rs.set_state(x, t)
            rs.apply_impact(k - 1, ph.restitution)
            xr = rs.state()
            x_ref = np.array(md.impact[k - 1](x, p)[0]).ravel()
            for key, a, b in (("M", Mpsi, np.array(Mr)), ("f", fpsi, rhs), ("P", P, pts.ravel()),
                              ("J", J, jac), ("A", psi_dd, ref_dd), ("N", xm[3:], x_ref[3:]),
                              ("I", xr[3:], xm[3:])):
                acc[key][0].append(np.linalg.norm(np.asarray(a) - np.asarray(b)))
                acc[key][1].append(np.linalg.norm(b))
        names = {
            "M": ("exudyn: KinematicTree mass matrix vs Eq. 4 (ComputeMassMatrix, θ->ψ, /B1)", 1e-12),
            "f": ("exudyn: KinematicTree ODE2 RHS vs Eq. 2 F - Bψ̇² - Cψ̇ - D (ComputeODE2RHS, /M1)", 1e-12),
            "P": ("exudyn: contact points O2, O3, O4 vs Eq. 36 (marker positions, /l1)", 1e-12),
            "J": ("exudyn: contact Jacobians vs grad h (Eq. 34; marker PositionJacobian)", 1e-12),
            "A": ("exudyn: redundant-coordinate accelerations vs Eq. 2 (RigidBody2D+Revolute2D KKT)", 1e-11),
            "N": ("exudyn: minimal-coordinate impact map (Exudyn mass matrix, marker Jacobian) vs Eq. 22-23", 1e-12),
            "I": ("exudyn: redundant-coordinate impact map (KKT) vs minimal-coordinate map (Eq. 20-23)", 1e-11),
        }
        for key, (e, r) in acc.items():
            out.append(_crosscheck_entry(names[key][0], e, r, names[key][1], n_states, rods))
    return out


# ------------------------------------------------------------------- penalty convergence --

def _rigid_engine(scenario):
    """The reference engine when it is available, else exudyn-minimal."""
    try:
        from mbxval.engines import make_engine
        return make_engine("reference", scenario)
    except Exception:  # noqa: BLE001 - not installed, not built, no compiler: use ours
        return ExudynMinimalEngine(scenario)


def penalty_convergence(scenario: Scenario, stiffnesses, *, rigid: Engine | None = None,
                        t_after: float | None = None) -> list[dict]:
    """First-impact time error and post-impact state error of exudyn-penalty vs the rigid limit.

    The rigid run (``rigid``, default: the reference engine if importable, else
    exudyn-minimal) gives the first impact time t1 (constraint i).  Each penalty run (one per
    non-dimensional stiffness k) gives its first contact on the same constraint; its "impact
    time" is the time of maximum penetration.  The states are compared at t_c = t1 +
    ``t_after`` (default: half way to the rigid run's second impact, at most 1), after every
    penalty contact has ended.  Both errors are O(contact time) = O(k^(-1/2)).

    Returns one dict per stiffness: stiffness (non-dimensional), stiffness_physical [N/m],
    constraint, t_rigid, impact_time, impact_time_error, t_compare, state_error (max-norm of
    x at t_c), max_penetration (in l1).  :func:`fit_order` of either error against the
    stiffness gives the observed order (measured -0.500 on the paper's rods, k = 1e4..1e7).
    """
    ks = [float(k) for k in stiffnesses]
    if len(ks) < 1 or any(not math.isfinite(k) or k <= 0 for k in ks):
        raise EngineError(f"penalty_convergence: stiffnesses must be positive numbers, got {stiffnesses!r}")
    if not scenario.params.has_wall:
        raise EngineError(f"penalty_convergence: scenario {scenario.name!r} has no wall")
    rigid = rigid or _rigid_engine(scenario)
    res = rigid.simulate(dt_out=0.0)
    if not res.impacts:
        raise EngineError(f"penalty_convergence: no impact in scenario {scenario.name!r} up to "
                          f"t = {scenario.run.t_end}; give a longer run.t_end")
    first = res.impacts[0]
    t1, con = first.t, first.constraint
    if t_after is None:
        nxt = res.impacts[1].t if len(res.impacts) > 1 else t1 + 2.0
        t_after = min(0.5 * (nxt - t1), 1.0)
    t_c = t1 + t_after
    x_rigid = rigid.simulate(t_end=t_c, dt_out=0.0).x_final
    out = []
    for k in ks:
        pen = ExudynPenaltyEngine(scenario, stiffness=k)
        r = pen.simulate(t_end=t_c, dt_out=0.0)
        mine = [i for i in r.impacts if i.constraint == con]
        if not mine or r.stats.get("open_contacts", 0):
            raise EngineError(f"penalty_convergence: k = {k:g}: the first contact on constraint {con} "
                              f"has not ended by t = {t_c:.6g}; use larger stiffnesses or t_after")
        out.append({"stiffness": k, "stiffness_physical": pen.stiffness_physical, "constraint": con,
                    "t_rigid": t1, "impact_time": mine[0].t, "impact_time_error": abs(mine[0].t - t1),
                    "t_compare": t_c, "state_error": float(np.max(np.abs(r.x_final - x_rigid))),
                    "max_penetration": r.stats.get("max_penetration", float("nan"))})
    return out


def fit_order(xs, ys) -> float:
    """Least-squares slope of log(ys) against log(xs) (the observed convergence order)."""
    lx, ly = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    return float(np.polyfit(lx, ly, 1)[0])
