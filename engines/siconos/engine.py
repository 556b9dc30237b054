"""Siconos engines: the adapters between a scenario and Siconos' two schemes, run in the worker.

The chain is Siconos' ``LagrangianDS`` in relative joint angles q = θ, physical time τ and SI
units, its operators derived by :mod:`.equations` from the scenario's PHYSICAL parameters and
compiled as C plugins (:mod:`.plugins`); one ``LagrangianScleronomousR`` per wall point
(h_i of Eq. 36 times l1) with ``NewtonImpactNSL(e)`` (Eq. 22-23).  Siconos lives in a worker
process (:mod:`.connection`); states are converted to the project's non-dimensional absolute
angles on output (ψ = T_ABS θ, t = α1 τ, dψ/dt = T_ABS θ' / α1) and forces to M1/l1.

* :class:`SiconosEventDrivenEngine` (``siconos-event-driven``) -- ``EventDriven`` +
  ``LsodarOSI`` (LSODAR with root finding on the gaps; impact LCP and smooth-acceleration
  LCP).  Its error is LSODAR's: proportional to ``rtol`` (and ``atol``), not to a step.  The
  run is cut into segments of uniform output ticks (a Siconos simulation stops at its last
  tick <= T, so each segment holds a whole number of ticks; a grid that is not uniform, e.g.
  t_end appended to a uniform grid, is several segments, each a fresh simulation from the last
  state).  At every impact the adapter refreshes the inverse mass matrix at the impact
  configuration before Siconos processes the event (``refresh_mass``, default True): Siconos
  4.4 otherwise uses the LU factors of M from the integrator's last evaluation point
  (``reports/engine-findings.md``).  It cannot go through an accumulation of impacts; that
  run ends with IMPACT_ACCUMULATION (or ENGINE_FAILURE), Siconos' message attached.
* :class:`SiconosMoreauJeanEngine` (``siconos-moreau-jean``) -- ``TimeStepping`` +
  ``MoreauJeanOSI(θ = 1/2)``, one LCP per step at the velocity level with Newton's law;
  step h = 2π/(ω1 N) (``steps_per_period`` N), shortened to span / ceil(span / h) so the run
  ends on t_end.  First order in h (impacts and contacts are resolved to a step).  Output
  samples are linear interpolants between steps (within the scheme's own error).  Impacts
  and contact phases are read from the multipliers (:class:`worker_runs._Contacts`): a step
  where point k carries an impulse is an impact when the point approached faster than
  v_rest = max(v_stick, h) (non-dimensional: the speed one step of a unit gap acceleration
  gives), else a resting step; a run of resting steps is a :class:`ContactPhase` with the
  wall's force λ = impulse / h.
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference.geometry import ABSOLUTE, RELATIVE
from mbxval.reference.params import scaling
from mbxval.reference.results import ContactPhase, Impact, SimulationError, Status

from ..laws import ErrorLaw, step_law, tolerance_law
from ..plumbing import EngineOptionError, Option, Stop, WallClock, parse_options
from ..protocol import Capabilities, Engine, RawRun
from .connection import shared_worker, siconos_version
from .forcing import forcing_z
from .plugins import plugin_library
from .workprecision import EVENT_DRIVEN, MOREAU_JEAN

__all__ = ["SiconosEventDrivenEngine", "SiconosMoreauJeanEngine", "T_REL", "T_ABS", "segments"]

#: θ = T_REL ψ (relative joint angles from absolute angles), ψ = T_ABS θ: the problem's maps
T_REL, T_ABS = RELATIVE, ABSOLUTE


def segments(taus: np.ndarray, rel: float = 1e-9) -> list:
    """Split increasing times ``taus`` (first: the start) into runs of uniform spacing:
    [[tau_a, tau_b, n], ...], each with n >= 1 equal intervals."""
    out = []
    i = 0
    while i < len(taus) - 1:
        d = taus[i + 1] - taus[i]
        j = i + 1
        while j + 1 < len(taus) and abs((taus[j + 1] - taus[j]) - d) <= rel * max(d, 1e-300):
            j += 1
        out.append([float(taus[i]), float(taus[j]), j - i])
        i = j
    return out


class _SiconosEngine(Engine):
    """What both Siconos engines share: options, the worker, coordinate maps, result building."""

    scheme = ""
    own_options: dict = {}
    integrators: tuple = ()
    install = ("apt-get install python3-siconos (Debian's package, for the system /usr/bin/python3, "
               "where the engine's worker runs)")
    probe_family = "siconos"
    in_process = False

    @classmethod
    def model_probes(cls, physical) -> list:
        from .probe import probes
        return probes(physical)


    def __init__(self, scenario, **options):
        opts = parse_options(self.name, options, scenario.run, self.own_options,
                             integrators=self.integrators)
        super().__init__(scenario, **opts)
        ph = scenario.physical
        sc = scaling(ph)
        self.alpha, self.l1, self.M1 = sc.alpha1, sc.l1, sc.M1
        self.has_wall = math.isfinite(ph.wall_depth)
        #: the step 2π/(ω1 N), non-dimensional (the window of ``max_events_per_step``)
        self.step_nd = scenario.period / opts["steps_per_period"]
        self.library = plugin_library(ph)
        self.worker = shared_worker(self.name)

    @classmethod
    def version(cls) -> str:
        return siconos_version()

    def close(self) -> None:
        """End the worker now (it also ends when the engine is garbage collected)."""
        self.worker.close()

    # -- coordinate maps ---------------------------------------------------------------------
    def to_internal(self, x):
        """x = (ψ, dψ/dt) (6,) -> (θ, dθ/dτ) as two lists."""
        x = np.asarray(x, float)
        return (T_REL @ x[:3]).tolist(), (self.alpha * (T_REL @ x[3:])).tolist()

    def to_external(self, q, v) -> np.ndarray:
        return np.concatenate((T_ABS @ np.asarray(q, float), T_ABS @ np.asarray(v, float) / self.alpha))

    # -- one run ------------------------------------------------------------------------------
    def _request(self, x0, t0, t_end) -> dict:
        o, ph = self.options, self.scenario.physical
        q, v = self.to_internal(x0)
        return {"op": "run", "scheme": self.scheme, "library": self.library, "wall": self.has_wall,
                "forcing": forcing_z(ph),
                "restitution": float(ph.restitution), "q": q, "v": v, "tau0": t0 / self.alpha,
                "tau1": t_end / self.alpha, "alpha": self.alpha, "window": self.step_nd / self.alpha,
                "max_events_per_step": o["max_events_per_step"],
                "max_rattle_impacts": o["max_rattle_impacts"],
                "gap_tol": o["gap_tol"] * self.l1}

    def _call(self, request: dict, t_end: float) -> dict:
        clock = WallClock(self.name, self.options["wall_clock_limit"])

        def progress(t):
            try:
                clock.check(t, t_end)
            except Stop as stop:
                return stop.message
            return None

        if self.worker.proc is None:
            self.worker.start()
        offset = self.worker.log_offset()
        out = self.worker.call(request, progress)
        if out["status"] in ("ENGINE_FAILURE", "IMPACT_ACCUMULATION") and "Siconos raised" in out["message"]:
            said = self.worker.log_since(offset)
            if said:
                out["message"] += f"; Siconos printed: {said}"
        return out

    def _simulate_impl(self, x0, t0, grid, t_end) -> RawRun:
        if t_end <= t0:  # nothing to integrate
            grid = np.asarray(grid, float)
            return RawRun(t=grid.copy(), x=np.tile(np.asarray(x0, float), (len(grid), 1)),
                          t_final=t_end, x_final=np.asarray(x0, float).copy())
        out = self._call(self._run_request(x0, t0, grid, t_end), t_end)
        if out["status"] == "PENETRATION":
            raise SimulationError(f"{self.name}: {out['message']}")
        return self._raw(out, t0, grid, t_end)

    def _raw(self, out: dict, t0, grid, t_end) -> RawRun:
        a, force = self.alpha, self.M1 / self.l1
        status = Status[out["status"]]
        t_s = np.array([s[0] * a for s in out["samples"]]) if out["samples"] else np.zeros(0)
        x_s = np.array([self.to_external(s[1:4], s[4:7]) for s in out["samples"]]).reshape(-1, 6)
        t, x = self._on_grid(t_s, x_s, grid)
        impacts = [Impact(t=i["tau"] * a, constraint=int(i["k"]), psi=T_ABS @ np.asarray(i["q"]),
                          dpsi_minus=T_ABS @ np.asarray(i["v_minus"]) / a,
                          dpsi_plus=T_ABS @ np.asarray(i["v_plus"]) / a) for i in out["impacts"]]
        contacts = [ContactPhase(t_start=p["tau_start"] * a, t_end=p["tau_end"] * a, constraint=int(p["k"]),
                                 force_t=tuple(float(s) * a for s in p["force_tau"]),
                                 force=tuple(float(f) / force for f in p["force"]))
                    for p in out["phases"]]
        t_final = t_end if status.ok else out["tau_final"] * a
        message = f"{self.name}: {out['message']}" if out["message"] else ""
        return RawRun(t=t, x=x, t_final=t_final, x_final=self.to_external(out["q"], out["v"]),
                      impacts=impacts, contacts=contacts, stats=dict(out["stats"]), status=status,
                      message=message)

    @staticmethod
    def _on_grid(t_s, x_s, grid):
        """The samples at the grid times, in grid order (the worker samples every grid time it
        reached, and possibly a few more)."""
        grid = np.asarray(grid, float)
        if len(t_s) == 0 or len(grid) == 0:
            return grid[:0], np.zeros((0, 6))
        idx = np.searchsorted(t_s, grid - 1e-9 * np.maximum(1.0, np.abs(grid)))
        keep = (idx < len(t_s))
        keep[keep] &= np.abs(t_s[idx[keep]] - grid[keep]) <= 1e-8 * np.maximum(1.0, np.abs(grid[keep]))
        n = int(np.argmin(keep)) if not keep.all() else len(grid)
        return grid[:n].copy(), x_s[idx[:n]]


class SiconosEventDrivenEngine(_SiconosEngine):
    """Siconos EventDriven + LsodarOSI (LSODAR with root finding; impact and acceleration LCPs).

    Options (all optional; the common set of :data:`mbxval.engines.plumbing.COMMON_OPTIONS`):
        rtol, atol: LSODAR's tolerances (default: the scenario's; atol on θ and dθ/dτ).
        refresh_mass: refresh the inverse mass matrix at each impact configuration before
            Siconos processes the impact (default True; False shows Siconos' defect).
        max_lsodar_steps: LSODAR's step limit per call (default 1000000).
        gap_tol: a point within gap_tol (units of l1) of the wall at an impact event is one
            of the impacting points; an initial gap below -gap_tol is an error.
        steps_per_period, max_events_per_step, max_rattle_impacts, wall_clock_limit: the
            guards (impacts within one step 2π/(ω1 N); consecutive ever sooner and slower
            impacts of one point; seconds of wall time).
        v_stick, persistent_contact, event_tol, integrator: accepted for the common set; the
            event-driven scheme has no rattling rule of its own (Siconos decides) and locates
            events with LSODAR's root finder.
    """

    name = "siconos-event-driven"
    color = "tab:olive"
    default_integrator = "lsodar"
    work_precision = EVENT_DRIVEN
    scheme = "event-driven"
    integrators = ("lsodar",)
    own_options = {
        "refresh_mass": Option("bool", True, "refresh Siconos' inverse mass at each impact"),
        "max_lsodar_steps": Option("count", 1000000, "LSODAR's step limit per call", minimum=1),
        "tolerance_ed": Option("bool", True, "set Siconos' event tolerance (TOL_ED, the gap below "
                               "which it calls a state a penetration) to gap_tol instead of its "
                               "default 2.2e-12 m"),
    }
    capabilities = Capabilities(contact=("rigid",), integrators=("lsodar",), spectra=("perturbation",),
                                restart=True, persistent_contact=False, multi_contact=True,
                                coordinates="minimal", time="physical")

    def error_law(self) -> ErrorLaw:
        """LSODAR's error control with events located by its root finder: ∝ rtol (atol scaled)."""
        return tolerance_law("lsodar", self.options["rtol"], self.options["atol"])

    def _run_request(self, x0, t0, grid, t_end) -> dict:
        o = self.options
        req = self._request(x0, t0, t_end)
        taus = np.asarray(grid, float) / self.alpha
        tau0, tau1 = t0 / self.alpha, t_end / self.alpha
        eps = 1e-12 * max(1.0, abs(tau1))
        ticks = np.unique(np.concatenate(([tau0], taus[(taus > tau0 + eps) & (taus < tau1 - eps)], [tau1])))
        req.update(segments=segments(ticks) if tau1 > tau0 else [], rtol=o["rtol"], atol=o["atol"],
                   max_steps=o["max_lsodar_steps"], refresh_mass=o["refresh_mass"],
                   include_start=bool(len(taus) and taus[0] <= tau0 + eps),
                   tolerance_ed=o["gap_tol"] * self.l1 if o["tolerance_ed"] else None)
        return req


class SiconosMoreauJeanEngine(_SiconosEngine):
    """Siconos TimeStepping + MoreauJeanOSI (θ = 1/2): one velocity-level LCP per step.

    Options (all optional; the common set of :data:`mbxval.engines.plumbing.COMMON_OPTIONS`):
        steps_per_period: N of the step h = 2π/(ω1 N) (default: the scenario's).
        theta: the θ-method's parameter (default 0.5).
        newton_tol, newton_max_iter: Siconos' Newton loop on the nonlinear step (1e-12, 50).
        v_stick: floor of v_rest, the approach speed that separates an impact from a resting
            step (v_rest = max(v_stick, h), non-dimensional).
        gap_tol: an initial gap below -gap_tol (units of l1) is an error.
        max_events_per_step, max_rattle_impacts, wall_clock_limit: the guards.
        rtol, atol, event_tol, persistent_contact, integrator: accepted for the common set
            (a fixed-step scheme; resting contact is always held by the LCP).
    """

    name = "siconos-moreau-jean"
    color = "tab:pink"
    default_integrator = "moreau-jean"
    work_precision = MOREAU_JEAN

    @classmethod
    def relative_work(cls, options: dict, scenario) -> float:
        """Fixed steps: work ∝ steps per period."""
        n = options.get("steps_per_period", scenario.run.steps_per_period)
        return n / scenario.run.steps_per_period
    scheme = "moreau-jean"
    integrators = ("moreau-jean",)
    own_options = {
        "theta": Option("positive", 0.5, "θ of the θ-method (0 < θ <= 1)"),
        "newton_tol": Option("positive", 1e-12, "tolerance of Siconos' Newton loop"),
        "newton_max_iter": Option("count", 50, "iterations of Siconos' Newton loop", minimum=1),
    }
    capabilities = Capabilities(contact=("rigid",), integrators=("moreau-jean",), spectra=("perturbation",),
                                restart=True, persistent_contact=True, multi_contact=True,
                                coordinates="minimal", time="physical", impacts="stepped")

    def __init__(self, scenario, **options):
        super().__init__(scenario, **options)
        if self.options["theta"] > 1.0:
            raise EngineOptionError(f"{self.name}: option theta: must lie in (0, 1], got {self.options['theta']!r}")

    def contact_duration(self, effective_mass: float = 1.0) -> float | None:
        """h: an impact is resolved within one step (the velocity jump shows across a step), and
        impacts slower than v_rest = max(v_stick, h) are resting steps."""
        return self.step_nd if self.scenario.params.has_wall else None

    def error_law(self) -> ErrorLaw:
        """Moreau–Jean time-stepping, impacts resolved at the step: first order in h = 2π/(ω1 N)."""
        return step_law("moreau-jean", self.scenario.period, self.options["steps_per_period"], 1.0,
                        "Moreau-Jean's theta-method with velocity-level impacts: global error O(h)")

    def _run_request(self, x0, t0, grid, t_end) -> dict:
        o = self.options
        req = self._request(x0, t0, t_end)
        span = t_end - t0
        # at least two steps: Siconos' TimeStepping aborts the process on a discretisation of
        # one step (finding S4, reports/engine-findings.md), so a span shorter than a step is
        # taken in two half-length ones
        n = max(2, math.ceil(span / self.step_nd - 1e-9)) if span > 0 else 0
        h_nd = span / n if n else self.step_nd
        v_rest = max(o["v_stick"], h_nd)  # non-dimensional, a unit gap acceleration over one step
        req.update(steps=n, theta=o["theta"], newton_tol=o["newton_tol"],
                   newton_max_iter=o["newton_max_iter"],
                   sample_tau=(np.asarray(grid, float) / self.alpha).tolist(),
                   v_rest=v_rest * self.alpha * self.l1,
                   lambda_floor=1e-13 * (self.M1 / self.l1) * (h_nd / self.alpha),
                   min_phase_steps=2)
        return req
