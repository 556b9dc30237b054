"""The reference engine: the hand-derived model, event-driven, compiled (the yardstick).

It integrates the paper's non-dimensional equations (Eq. 2-8) directly with
the gaps of Eq. 36 and the impact map of Eq. 22-23, through
:class:`mbxval.reference.integrator.Flow` (a C driver around CasADi-generated
code, or its pure-CasADi fallback), and computes Lyapunov spectra with
Müller's transition rule (Eq. 29-35, :mod:`mbxval.reference.lyapunov`).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from mbxval.reference.integrator import Flow, IntegratorOptions

from ._protocol import Capabilities, Engine, RawRun

__all__ = ["ReferenceEngine"]


class ReferenceEngine(Engine):
    """Hand-derived reference model: CasADi-generated C, event-driven impacts, variational spectra.

    Options (override the scenario's ``[run]`` table): integrator ('rk4' |
    'dopri5'), steps_per_period, rtol, atol, event_tol, backend ('compiled' |
    'casadi'), and the rattling-rule settings v_stick, persistent_contact,
    max_events_per_step (see :class:`~mbxval.reference.integrator.IntegratorOptions`).
    """

    name = "reference"
    capabilities = Capabilities(contact=("rigid",), integrators=("rk4", "dopri5"),
                                spectra=("variational", "perturbation"), restart=True,
                                persistent_contact=True, coordinates="minimal",
                                time="nondimensional")

    def __init__(self, scenario, **options):
        super().__init__(scenario, **options)
        self.integrator_options = IntegratorOptions.from_run(scenario.run, **options)

    @classmethod
    def version(cls) -> str:
        return f"mbxval reference (CasADi {ca.__version__})"

    def flow(self, x0=None, t0: float | None = None, *, variational: bool = False) -> Flow:
        """A :class:`Flow` of this scenario (default: its initial state and time)."""
        sc = self.scenario
        return Flow(sc.params, sc.x0 if x0 is None else x0, sc.t0 if t0 is None else t0,
                    options=self.integrator_options, variational=variational)

    def _simulate_impl(self, x0: np.ndarray, t0: float, grid: np.ndarray, t_end: float) -> RawRun:
        flow = self.flow(x0, t0)
        span = flow.advance(t_end, t_out=grid)
        contacts = list(span.contacts)
        open_phase = flow.open_contact()
        if open_phase is not None:
            contacts.append(open_phase)
        return RawRun(t=span.t, x=span.x, t_final=flow.t, x_final=flow.x, impacts=span.impacts,
                      contacts=contacts, stats=flow.stats, status=span.status,
                      message=span.message)

    def lyapunov(self, **kwargs):
        """The variational spectrum (:func:`mbxval.reference.lyapunov.variational_spectrum`).

        Keywords: t_transient, t_end (default: the scenario's ``[lyapunov]``),
        x0, t0, stop_stderr, blocks, progress.
        """
        from mbxval.reference.lyapunov import variational_spectrum
        return variational_spectrum(self.scenario, options=self.integrator_options, **kwargs)
