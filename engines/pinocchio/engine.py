"""Pinocchio engine: the adapter between a scenario and the Pinocchio chain's event loop.

The chain is built from the scenario's PHYSICAL parameters (:class:`~.chain.PinocchioChain`:
three revolute joints, spatial inertias, frames at O2, O3, O4; ABA, frame Jacobians,
contact impulses), integrated in physical time τ by its own event loop (:mod:`.loop`), and
the result converted to non-dimensional time t = α1 τ and absolute angles on output.
Contact (several points at once: held sets, simultaneous impacts) follows the rule of
:mod:`.contact`.
"""
from __future__ import annotations

from ..laws import ErrorLaw, tolerance_law
from ..plumbing import parse_options
from ..protocol import Capabilities, Engine, RawRun
from .chain import T_ABS, T_REL, TRANSVERSE_INERTIA, PinocchioChain, pin, require_pinocchio
from .loop import INTEGRATORS, run_event_driven
from .workprecision import LINES

__all__ = ["PinocchioEngine", "PinocchioChain", "T_REL", "T_ABS", "TRANSVERSE_INERTIA"]


class PinocchioEngine(Engine):
    """Pinocchio (ABA, frame Jacobians, contact impulses) with scipy time stepping and events.

    Options (all optional; the common set of :data:`mbxval.engines.plumbing.COMMON_OPTIONS`):
        integrator: 'dop853' (default), 'rk45' or 'radau' (Radau gets the ABA-derivative Jacobian).
        rtol, atol: integrator tolerances (default: the scenario's run options; atol applies to
            non-dimensional angles and rates).
        event_tol: impact-time precision, non-dimensional (default: the scenario's).
        steps_per_period: N of the step 2π/(ω1 N) that ``max_events_per_step`` counts in
            (default: the scenario's).
        v_stick: the rattling rule's threshold on |dh/dt| at an impact (default 1e-6): a slower
            impact while the free motion presses the point into the wall is plastic (one
            impact record, post normal rate 0) and the point comes to rest.
        persistent_contact: hold resting points as bilateral constraints, the held set by
            the complementarity rule of :mod:`.contact` (default True); False stops with
            IMPACT_ACCUMULATION instead.
        max_events_per_step: impacts allowed within one step 2π/(ω1 N) (default 1000).
        max_rattle_impacts: a run of this many consecutive impacts of one point, each slower
            and sooner than the last, stops the run with IMPACT_ACCUMULATION (default 20000,
            the reference engine's rule; 0: never).
        gap_tol: penetration tolerance on h_i (default 1e-9, units of l1).
        wall_clock_limit: seconds after which a run stops with Status.TIME_LIMIT (3600).
    """

    name = "pinocchio"
    color = "tab:green"
    distributions = ("pin",)
    install = "pip install pin"
    probe_family = "pinocchio"
    default_integrator = "dop853"
    work_precision = LINES
    library_timing = "wrap"
    bench_note = "(scipy's Python Runge-Kutta stepper calls aba: the price of solve_ivp's stepper)"

    @classmethod
    def model_probes(cls, physical) -> list:
        from .probe import probes
        return probes(physical)

    @classmethod
    def library_functions(cls) -> list:
        """Pinocchio's Boost.Python functions (the algorithms the loop calls)."""
        return [(pin, name) for name in dir(pin)
                if type(getattr(pin, name)).__name__ == "function"
                and type(getattr(pin, name)).__module__ == "Boost.Python"]

    capabilities = Capabilities(contact=("rigid",), integrators=tuple(INTEGRATORS),
                                spectra=("perturbation",), restart=True, persistent_contact=True,
                                multi_contact=True, coordinates="minimal", time="physical")

    def __init__(self, scenario, **options):
        opts = parse_options(self.name, options, scenario.run, integrators=tuple(INTEGRATORS))
        super().__init__(scenario, **opts)
        self.chain = PinocchioChain(scenario.physical)
        self.alpha = self.chain.alpha
        #: the step 2π/(ω1 N) in physical time, the window of ``max_events_per_step``
        self.window = scenario.period / opts["steps_per_period"] / self.alpha

    @classmethod
    def version(cls) -> str:
        require_pinocchio()
        return str(pin.__version__)

    def error_law(self) -> ErrorLaw:
        """scipy's error-controlled schemes (DOP853, RK45, Radau): proportional to rtol (atol
        scaled with it); impacts located to event_tol."""
        o = self.options
        return tolerance_law(o["integrator"], o["rtol"], o["atol"])

    # -- coordinate maps (non-dimensional absolute <-> physical relative) -----
    def to_internal(self, x):
        """x = (ψ, dψ/dt) (6,) -> y = (θ, dθ/dτ) (6,)."""
        return self.chain.to_internal(x)

    def to_external(self, y):
        """y = (θ, dθ/dτ) (..., 6) -> x = (ψ, dψ/dt) (..., 6)."""
        return self.chain.to_external(y)

    def _simulate_impl(self, x0, t0, grid, t_end) -> RawRun:
        return run_event_driven(self.chain, self.options, self.window, x0, t0, grid, t_end,
                                engine=self.name)
