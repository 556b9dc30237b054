"""The reference engine: the hand-derived model, event-driven, compiled (the yardstick).

It integrates the paper's non-dimensional equations (Eq. 2-8) directly with
the gaps of Eq. 36 and the impact map of Eq. 22-23, through
:class:`mbxval.engines.reference.flow.Flow` (a C driver around CasADi-generated
code), and offers the variational tangent map with Müller's transition rule
(Eq. 26-27, 29-35) for the Lyapunov spectrum.  Contact follows the project's
contact rule with several points at once (held sets, simultaneous impacts on an
active set, normal forces on every contact phase; see the driver's docs).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from mbxval.engines.reference.compiled import BUILDS, library
from mbxval.engines.reference.flow import INTEGRATORS, Flow, IntegratorOptions
from mbxval.reference.results import SimulationError

from ..laws import ErrorLaw, step_law, tolerance_law
from ..plumbing import Option, check_rk4_step, parse_options
from ..protocol import Capabilities, Engine, RawRun, TangentStep
from .workprecision import LINES

__all__ = ["ReferenceEngine", "OWN_OPTIONS", "ReferenceTangentStep", "CONVERGED", "CONVERGED_CHECK",
           "ARITHMETIC_VARIANTS"]

#: the reference converged: the yardstick every error law is measured against (DOPRI5 at
#: rtol 1e-13), and the run a decade looser that shows it converged (their difference is the
#: yardstick's own error floor)
CONVERGED = {"integrator": "dopri5", "rtol": 1e-13, "atol": 1e-15}
CONVERGED_CHECK = {"integrator": "dopri5", "rtol": 1e-12, "atol": 1e-14}
#: the reference's arithmetic variants: (name, options, initial-state shift in ulps, factor on
#: event_tol).  A run's spread over them is its arithmetic floor: the contracted build fuses
#: every a*b + c it can (another machine's round-off at every operation), the shifted start is
#: round-off in x0, and events located a hundred times more precisely show the run's own
#: event-location error (its events are found only to event_tol); the orbit amplifies each
#: as it would another CPU's, compiler's or libm's round-off, or another engine's event locator
ARITHMETIC_VARIANTS = (("contracted build", {"build": "contracted"}, 0, 1.0),
                       ("x0 shifted by 1 ulp", {}, 1, 1.0),
                       ("events located to event_tol/100", {}, 0, 0.01))

#: the reference engine's options beyond the common ones (DOPRI5 steps, non-dimensional time)
OWN_OPTIONS = {
    "h0": Option("positive", None, "DOPRI5: first trial step (default: a 200th of the forcing "
                 "period)"),
    "hmax": Option("positive", None, "DOPRI5: largest step (default: a 16th of the forcing "
                   "period)"),
    "build": Option("choice", "default", "the compiled code's build: 'default' (-O3 "
                    "-march=native, or $MBXVAL_CFLAGS) or 'portable' (-O2 -ffp-contract=off: "
                    "another machine's round-off, for arithmetic floors)", choices=BUILDS),
}


class ReferenceEngine(Engine):
    """Hand-derived reference model: CasADi-generated C, event-driven impacts, variational spectra.

    Options: the common ones of :data:`mbxval.engines.plumbing.COMMON_OPTIONS`
    (integrator 'rk4' | 'dopri5', steps_per_period, rtol, atol, event_tol from the
    scenario's ``[run]`` table unless given; v_stick, persistent_contact,
    max_events_per_step, max_rattle_impacts, gap_tol, wall_clock_limit) and the
    reference's own h0, hmax (:data:`OWN_OPTIONS`); see
    :class:`~mbxval.engines.reference.flow.IntegratorOptions`.  A bad option raises
    :class:`~mbxval.engines.plumbing.EngineOptionError` naming it.
    """

    name = "reference"
    color = "black"
    distributions = ("casadi",)
    install = "a C compiler (apt-get install gcc, or set CC) and pip install casadi"
    work_precision = LINES
    library_timing = "wrap"
    capabilities = Capabilities(contact=("rigid",), integrators=("rk4", "dopri5"),
                                spectra=("variational", "perturbation"), restart=True,
                                persistent_contact=True, multi_contact=True,
                                coordinates="minimal", time="nondimensional")

    def __init__(self, scenario, **options):
        super().__init__(scenario, **options)
        parsed = parse_options(self.name, options, scenario.run, OWN_OPTIONS,
                               integrators=INTEGRATORS)
        if parsed["integrator"] == "rk4":
            check_rk4_step(self.name, scenario, parsed["steps_per_period"])
        self.integrator_options = IntegratorOptions(**parsed)

    @classmethod
    def version(cls) -> str:
        return f"mbxval reference (CasADi {ca.__version__})"

    def error_law(self) -> ErrorLaw:
        """RK4: h⁴ (h = 2π/(ω1 N)); DOPRI5 with h0 = hmax and tolerances that accept every step:
        a fixed step, h⁵; DOPRI5 error-controlled: proportional to rtol (atol scaled with it)."""
        o, sc = self.integrator_options, self.scenario
        if o.integrator == "rk4":
            return step_law("rk4", sc.period, o.steps_per_period, 4.0,
                            "classical Runge-Kutta: global error O(h^4); events located to event_tol")
        if o.h0 is not None and o.h0 == o.hmax and o.rtol >= 1.0:
            return ErrorLaw(line="dopri5-fixed", setting="h", value=o.h0, order=5.0, option="h0",
                            theory="Dormand-Prince 5(4) on a fixed step (every step accepted): O(h^5)",
                            coupled=(("hmax", o.hmax),))
        return tolerance_law("dopri5", o.rtol, o.atol)

    def flow(self, x0=None, t0: float | None = None, *, variational: bool = False) -> Flow:
        """A :class:`Flow` of this scenario (default: its initial state and time); it keeps its
        integrator state and contact mode between spans."""
        sc = self.scenario
        return Flow(sc.params, sc.x0 if x0 is None else x0, sc.t0 if t0 is None else t0,
                    options=self.integrator_options, variational=variational)

    def _simulate_impl(self, x0: np.ndarray, t0: float, grid: np.ndarray, t_end: float) -> RawRun:
        flow = self.flow(x0, t0)
        span = flow.advance(t_end, t_out=grid)
        contacts = list(span.contacts) + flow.open_contacts()
        return RawRun(t=span.t, x=span.x, t_final=flow.t, x_final=flow.x, impacts=span.impacts,
                      contacts=contacts, stats=flow.stats, status=span.status,
                      message=span.message)

    def _variational_tangent(self, x0, t0):
        return _VariationalTangent(self.flow(x0, t0), self.integrator_options)

    def library_functions(self) -> list:
        """The compiled driver's entry point, of the build this engine runs."""
        return [(library(self.integrator_options.build), "mbx_integrate")]


@dataclass
class ReferenceTangentStep(TangentStep):
    """A :class:`TangentStep` that also says how many constraints were held at once.

    max_held: the most constraints held at once in the interval whose entry collapsed
    two directions of Φ each (an impact that brought them to rest, ``contact.c``;
    :attr:`~mbxval.engines.reference.flow.Flow.span_collapsed_points`), so a spectrum
    with contact phases has 2 max_held exponents of -inf.
    """

    max_held: int = 0


class _VariationalTangent:
    """The variational tangent map (Eq. 26-27, Φ ← S Φ at impacts, Eq. 32-35) of one flow.

    The state part runs alone until the first interval with a basis (a transient);
    from then on Φ is propagated from the basis over each interval, together with
    the integral of the divergence tr A.
    """

    method = "variational"

    def __init__(self, flow: Flow, options: IntegratorOptions):
        self._flow, self._options = flow, options

    @property
    def t(self) -> float:
        return self._flow.t

    @property
    def x(self) -> np.ndarray:
        return self._flow.x

    def advance(self, t1: float, basis=None):
        f = self._flow
        if basis is not None:
            if not f.variational:
                f.enable_variational()
            f.reset_tangent(basis)
        imp0, cp0 = f.impacts_total, f.stats["contact_phases"]
        span = f.advance(t1)
        if not span.status.ok:
            raise SimulationError(span.message)
        if basis is None:
            return None
        return ReferenceTangentStep(phi=f.phi, impacts=f.impacts_total - imp0,
                                    contact_phases=f.stats["contact_phases"] - cp0,
                                    divergence=f.divergence_integral,
                                    max_held=f.span_collapsed_points)

    def describe(self) -> dict:
        o = self._options
        return {"integrator": o.integrator, "steps_per_period": o.steps_per_period}
