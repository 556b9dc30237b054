"""PyBullet engines: the URDF chain (:mod:`.build`) stepped by PyBullet, its own contact solver.

Both adapters build the chain once, from the scenario's PHYSICAL parameters, in a PyBullet
``DIRECT`` client of their own; PyBullet steps in physical time τ with relative joint
angles, and the adapter hands back non-dimensional absolute angles (t = α1 τ, Eq. 16-17).
Restarts set the joint states and the forcing's clock, so :meth:`~mbxval.engines.protocol.Engine.advance`
and the perturbation spectrum work.  The loop is :mod:`.loop`; the model is checked against
the reference by :mod:`.probe` (``mbxval crosscheck``).

* :class:`PyBulletEngine` ``pybullet`` -- PyBullet's contact and solver defaults: contact
  ERP (it acts as 0.08 on a multibody: measured, ``contactERP=0.08`` reproduces it),
  restitution velocity threshold 0.2 m/s, predictive contacts (the solver acts on points
  within the contact breaking threshold before they touch), contact slop 1e-5 m; what a
  robotics user gets from ``loadURDF`` and a plane.
* :class:`PyBulletCorrectedEngine` ``pybullet-corrected`` -- the settings that make PyBullet's
  step a first-order scheme for Newton's impact law: contact ERP 0 (no push-out velocity),
  restitution threshold 0, predictive contacts off (``contactProcessingThreshold`` 0:
  the solver acts on touching points only), contact slop 0 (with PyBullet's 1e-5 m a
  penetration shallower than the slop is treated as a predictive contact: its rebound
  loses (slop - depth)/Δτ, e_eff 0.67 instead of 0.9 on a slow impact of the collapse).

PyBullet's velocity target for a contact at distance d (the step's start, plus the slop) and
approach speed v is e v - d/Δτ for d > 0 and e v + ERP |d|/Δτ for d <= 0 (see :mod:`.loop`).
Measured (``mbxval workprecision``, ``mbxval calibrate``; non-dimensional errors against the
converged reference, Δt the non-dimensional step; the findings and their stand-alone
reproducer are in ``reports/engine-findings.md, PyBullet``):

* smooth flight (no wall, both engines alike): semi-implicit Euler, first order, state
  error 0.99 Δt after 5 time units of the smooth scenario;
* ``pybullet``: a predictive contact first processed at 0 < d < e v Δτ rebounds at
  e - d/(v Δτ); at the steps these scenarios need (v Δτ far below the breaking threshold) the
  predictive rule repeats step after step and the wall is plastic (blue orbit, e = 1: the tip
  sticks to the wall at its second impact and the orbit is lost; unequal-rods-collapse: the
  tip rests from its first impact), whatever Δt -- the artifact of bullet3 issue 3094.
  Without predictive contacts the error reduction pushes each penetration (0 to v Δτ deep)
  out: e_eff = e + 0.08 s, s ∈ [0, 1) the step's phase (1.02-1.08 on the blue orbit), again
  whatever Δt;
* ``pybullet-corrected``: e_eff = e (1 + Δt a/ḣ⁻) (a the gap's acceleration), impact times
  and states first order in Δt.
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference.geometry import ABSOLUTE, RELATIVE
from mbxval.reference.results import EngineError
from mbxval.reference.scenario import Scenario, ScenarioError

from ..laws import ErrorLaw
from ..plumbing import Option, parse_options
from ..protocol import Capabilities, Engine, RawRun
from .build import IMPORT_ERROR, ContactSettings, PyBulletChain, pybullet
from .loop import StepRun
from .workprecision import CORRECTED, DEFAULTS

__all__ = ["PyBulletEngine", "PyBulletCorrectedEngine", "INTEGRATORS", "CONTACT_MODEL"]

#: PyBullet's one scheme (Bullet's btMultiBody: velocities, then positions with the new velocities)
INTEGRATORS = ("semi-implicit-euler",)
#: PyBullet's contact model: a velocity-level complementarity problem per step (projected
#: Gauss-Seidel) with a Newton restitution target and Baumgarte error reduction
CONTACT_MODEL = "velocity-lcp"

_OPTIONS = {
    "time_step": Option("positive", None, "PyBullet's fixed time step (non-dimensional; default "
                        "2π/(ω1 steps_per_period)); PyBullet's is time_step / α1 [s]"),
    "contact_erp": Option("nonnegative", None, "contactERP: a penetration d is pushed out at erp d / Δτ "
                          "(PyBullet's default acts as 0.08 on a multibody)"),
    "restitution_threshold": Option("nonnegative", None, "restitutionVelocityThreshold, non-dimensional "
                                    "(units of l1 α1): slower approaches get no restitution "
                                    "(PyBullet's default 0.2 m/s)"),
    "predictive_contacts": Option("bool", None, "False: contactProcessingThreshold 0, the solver acts "
                                  "on touching points only (PyBullet's default: predictive contacts)"),
    "contact_slop": Option("nonnegative", None, "contactSlop, units of l1: a penetration shallower than the "
                           "slop counts as not touching yet, its rebound target loses (slop - depth) / Δτ "
                           "(PyBullet's default 1e-5 m)"),
    "solver_iterations": Option("count", None, "numSolverIterations (PyBullet's default 50)", minimum=1),
    "solver_residual": Option("nonnegative", None, "solverResidualThreshold (PyBullet's default 1e-7)"),
}


def _require_pybullet(name):
    if pybullet is None:
        raise EngineError(f"engine {name}: the `pybullet` package is not available ({IMPORT_ERROR}; "
                          "pip install pybullet)")


class PyBulletEngine(Engine):
    """PyBullet (URDF chain, stepSimulation, its velocity-level contact solver) at its defaults.

    Options (non-dimensional unless stated; besides the common ones of
    :mod:`mbxval.engines.plumbing` -- ``steps_per_period``, ``gap_tol``,
    ``max_events_per_step``, ``max_rattle_impacts``, ``wall_clock_limit`` are used;
    ``rtol``/``atol``, ``event_tol``, ``v_stick``, ``persistent_contact`` do not apply to a
    fixed-step time-stepping engine):
        time_step: PyBullet's fixed step Δt (default 2π/(ω1 steps_per_period)).
        contact_erp, restitution_threshold, predictive_contacts, contact_slop, solver_iterations, solver_residual: PyBullet's contact and solver settings
            (unset: this engine's defaults -- PyBullet's own for ``pybullet``, the corrected
            ones for ``pybullet-corrected``).
    """

    name = "pybullet"
    color = "darkgoldenrod"
    distributions = ("pybullet",)
    install = "pip install pybullet"
    probe_family = "pybullet"
    default_integrator = "semi-implicit-euler"
    work_precision = DEFAULTS
    library_timing = "profile"
    library_markers = ("pybullet",)

    @classmethod
    def relative_work(cls, options: dict, scenario) -> float:
        """Fixed steps Δt (default 2π/(ω1 steps_per_period)): work ∝ 1/Δt."""
        n = options.get("steps_per_period", scenario.run.steps_per_period)
        dt = options.get("time_step") or scenario.period / n
        return (scenario.period / scenario.run.steps_per_period) / dt

    @classmethod
    def model_probes(cls, physical) -> list:
        from .probe import probes
        return probes(physical)

    findings = {"declared law": "at its defaults PyBullet's predictive contacts act before a point touches "
                "the wall and shrink its rebound to nothing, so impacts do not converge in dt (finding P1, "
                "reports/engine-findings.md); pybullet-corrected switches them off"}
    capabilities = Capabilities(contact=("soft", CONTACT_MODEL), integrators=INTEGRATORS,
                                spectra=("perturbation",), restart=True, persistent_contact=False,
                                multi_contact=True, coordinates="minimal", time="physical", impacts="stepped")
    #: this engine's settings where an option is unset (None: PyBullet's default)
    settings_defaults: dict = {}

    def __init__(self, scenario: Scenario, **options):
        _require_pybullet(self.name)
        o = parse_options(self.name, options, scenario.run, _OPTIONS, integrators=INTEGRATORS)
        for key, value in self.settings_defaults.items():
            if o[key] is None:
                o[key] = value
        super().__init__(scenario, **o)
        try:
            self.physical = scenario.physical
            self.scaling = scenario.scaling
        except ScenarioError as exc:
            raise EngineError(f"{self.name}: {exc}") from None
        sc = self.scaling
        self.alpha = sc.alpha1
        dt = o["time_step"]
        if dt is None:
            dt = 2.0 * math.pi / (scenario.params.omega1 * o["steps_per_period"])
        self.time_step = float(dt)
        speed = sc.l1 * self.alpha  # m/s per unit of l1 α1
        self.settings = ContactSettings(
            contact_erp=o["contact_erp"],
            restitution_threshold=None if o["restitution_threshold"] is None else o["restitution_threshold"] * speed,
            predictive=o["predictive_contacts"],
            contact_slop=None if o["contact_slop"] is None else o["contact_slop"] * sc.l1,
            solver_iterations=o["solver_iterations"], solver_residual=o["solver_residual"])
        self.chain = PyBulletChain(self.physical, time_step=self.time_step / self.alpha, settings=self.settings)

    @classmethod
    def version(cls) -> str:
        _require_pybullet(cls.name)
        from importlib.metadata import version
        return version("pybullet")

    def close(self):
        """Disconnect the engine's PyBullet client (also done when the engine is collected)."""
        self.chain.close()

    # -- coordinate maps (non-dimensional absolute <-> physical relative) -----
    def to_internal(self, x) -> np.ndarray:
        """x = (ψ, dψ/dt) (6,) -> y = (θ, dθ/dτ) (6,)."""
        x = np.asarray(x, float)
        return np.concatenate((RELATIVE @ x[:3], self.alpha * (RELATIVE @ x[3:])))

    def to_external(self, y) -> np.ndarray:
        """y = (θ, dθ/dτ) (6,) -> x = (ψ, dψ/dt) (6,)."""
        y = np.asarray(y, float)
        return np.concatenate((ABSOLUTE @ y[:3], (ABSOLUTE @ y[3:]) / self.alpha))

    def restitution_of(self, i, psi, dpsi_minus, dpsi_plus) -> float:
        """-ḣ⁺/ḣ⁻ of point i (0, 1, 2) with PyBullet's Jacobian at ψ (nan for a grazing approach)."""
        row = self.chain.point_jacobians(RELATIVE @ np.asarray(psi, float))[i, 1, :] @ RELATIVE
        hm, hp = float(row @ dpsi_minus), float(row @ dpsi_plus)
        return -hp / hm if hm < 0.0 else math.nan

    def settings_dict(self) -> dict:
        """The PyBullet settings of this engine (None: PyBullet's default), as the stats report them."""
        o = self.options
        return {"integrator": INTEGRATORS[0], "time_step": self.time_step,
                **{k: o[k] for k in ("contact_erp", "restitution_threshold", "predictive_contacts",
                                     "contact_slop", "solver_iterations", "solver_residual")}}

    def error_law(self) -> ErrorLaw:
        """PyBullet's semi-implicit Euler with its velocity-level contact: first order in Δt (at the
        corrected settings; the defaults do not converge, reports/engine-findings.md, PyBullet)."""
        return ErrorLaw(line="semi-implicit-euler", setting="dt", value=self.time_step, order=1.0,
                        option="time_step", theory="semi-implicit Euler, impacts resolved within a step: "
                        "global error O(dt)")

    def contact_duration(self, effective_mass: float = 1.0) -> float | None:
        """Δt: an impact's velocity jump is resolved within one step (it shows across two samples)."""
        return self.time_step if self.scenario.params.has_wall else None

    def _simulate_impl(self, x0, t0, grid, t_end) -> RawRun:
        raw = StepRun(self, x0, t0, grid, t_end).execute()
        raw.stats.update(self.settings_dict())
        return raw


class PyBulletCorrectedEngine(PyBulletEngine):
    """PyBullet with the settings that make its impacts Newton's rule: no error reduction, no
    restitution threshold, no predictive contacts, no contact slop (options as for ``pybullet``)."""

    name = "pybullet-corrected"
    color = "goldenrod"
    work_precision = CORRECTED
    findings: dict = {}
    settings_defaults = {"contact_erp": 0.0, "restitution_threshold": 0.0, "predictive_contacts": False,
                         "contact_slop": 0.0}
