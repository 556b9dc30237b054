"""One solution in detail: its Poincaré map and phase trajectory (Figs. 5b-d, 6b-d, 7), and Fig. 8.

:func:`poincare` samples the stroboscopic section x(t0 + kT) of the
scenario's solution and a window of its trajectory; :func:`exponent_vs_step`
is Fig. 8, the largest exponent of one solution for several RK4 steps and the
adaptive integrator.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from mbxval.reference.scenario import Scenario

from ...analysis.lyapunov import lyapunov_spectrum
from .._records import StepRun, StepStudy, as_list, as_lists, states
from ..sections.classify import Classification, classify_section
from ..sections.sections import exponents, make_study_engine, sample_section

__all__ = ["PoincareResult", "poincare", "exponent_vs_step"]


@dataclass(frozen=True)
class PoincareResult:
    """A Poincaré map and a phase trajectory of one solution (:func:`~mbxval.comparisons.studies.sweeps.poincare.poincare`).

    section: x(t0 + kT) for t in ``t_window``; trajectory_t (m,), trajectory_x
    (m, 6): samples on ``trajectory_window``.
    """

    scenario: str
    engine: str
    q1: float
    period: float
    t_window: tuple[float, float]
    section: tuple
    section_times: tuple[float, ...]
    impacts_per_period: float
    exponents: tuple[float, ...] | None
    classification: Classification
    trajectory_t: tuple[float, ...]
    trajectory_x: tuple
    trajectory_window: tuple[float, float]

    def to_dict(self) -> dict:
        cls = {k: v for k, v in self.classification.to_dict().items() if k != "cycle"}
        return {"scenario": self.scenario, "engine": self.engine, "q1": self.q1,
                "period": self.period, "t_window": list(self.t_window),
                "section": as_lists(self.section), "section_times": list(self.section_times),
                "impacts_per_period": self.impacts_per_period,
                "exponents": as_list(self.exponents), "classification": cls,
                "trajectory": {"t": list(self.trajectory_t), "x": as_lists(self.trajectory_x),
                               "window": list(self.trajectory_window)}}


def poincare(scenario: Scenario, *, engine: str = "reference", options: dict | None = None,
             t_transient: float = 2000.0, t_end: float = 10000.0,
             trajectory: tuple[float, float] | None = None, dt_trajectory: float | None = None,
             exponent_periods: int = 0) -> PoincareResult:
    """A Poincaré map (Figs. 5c, 7b, 7c) and a phase trajectory (Figs. 5b, 5d, 6b-d, 7a).

    Integrates the scenario from its x0 at t0; the section points are x(t0 + kT)
    for t in [t_transient, t_end]; the trajectory is sampled every
    ``dt_trajectory`` (default T/200) on the window ``trajectory`` (default the
    last 50 time units, like the paper's t in (5000, 5050));
    ``exponent_periods > 0`` adds the two largest exponents over that many
    periods after the window.
    """
    eng = make_study_engine(engine, scenario, options)
    T = scenario.period
    t0 = scenario.t0
    if t_end <= t_transient or t_transient < t0:
        raise ValueError(f"t_transient, t_end: need t0 <= t_transient < t_end, got "
                         f"{t0}, {t_transient}, {t_end}")
    n_tr = int(math.ceil((t_transient - t0) / T - 1e-9))
    n = int(math.floor((t_end - t0) / T + 1e-9)) - n_tr
    if n < 1:
        raise ValueError("t_end: the window holds no full forcing period")
    run = sample_section(eng, scenario.x0, t0=t0, transient_periods=n_tr, periods=n)
    if not run.ok:
        raise ValueError(f"poincare: the run failed: {run.message}")
    w0, w1 = trajectory if trajectory is not None else (max(t_end - 50.0, t_transient), t_end)
    if not (t0 <= w0 < w1):
        raise ValueError(f"trajectory: need t0 <= start < end, got {w0}:{w1}")
    dt = dt_trajectory or T / 200.0
    # restart at the section point just before the window (exactly reproducible)
    k0 = int(math.floor((w0 - t0) / T + 1e-9))
    pre = (eng.simulate(x0=scenario.x0, t0=t0, t_end=t0 + k0 * T, dt_out=0.0)
           if k0 > 0 else None)
    xs = pre.x_final if pre is not None else scenario.x0
    traj = eng.simulate(x0=xs, t0=t0 + k0 * T, t_end=w1, dt_out=dt)
    keep = traj.t >= w0 - 1e-12
    exps = None
    if exponent_periods:
        exps = exponents(eng, run.x_final, t0=run.t_final, t_end=run.t_final + exponent_periods * T)
    return PoincareResult(
        scenario=scenario.name, engine=engine, q1=scenario.params.q1, period=T,
        t_window=(t0 + n_tr * T, t0 + (n_tr + n) * T), section=states(run.section),
        section_times=tuple((t0 + T * np.arange(n_tr, n_tr + len(run.section))).tolist()),
        impacts_per_period=run.impacts_per_period, exponents=exps,
        classification=classify_section(run.section, exps),
        trajectory_t=tuple(traj.t[keep].tolist()), trajectory_x=states(traj.x[keep]),
        trajectory_window=(w0, w1))


def exponent_vs_step(scenario: Scenario, *, engine: str = "reference",
                     steps_per_period=(1000, 400, 200), adaptive: bool = True,
                     t_transient: float | None = None, t_end: float | None = None) -> StepStudy:
    """Fig. 8: the largest exponent of one solution for RK4 steps 2π/N, and adaptive.

    For each N the scenario's run options are set to ``integrator='rk4',
    steps_per_period=N`` (and once ``integrator='dopri5'``); the variational
    spectrum is computed from the scenario's x0 over [t_transient, t_end]
    (default the scenario's ``[lyapunov]`` times).  Each run keeps the running
    estimate of λ1.
    """
    ly = scenario.lyapunov
    t_transient = ly.t_transient if t_transient is None else float(t_transient)
    t_end = ly.t_end if t_end is None else float(t_end)
    cases = [("rk4", int(n)) for n in steps_per_period] + ([("dopri5", None)] if adaptive else [])
    runs = []
    for integ, n in cases:
        sc = scenario.with_run(integrator=integ, **({"steps_per_period": n} if n else {}))
        eng = make_study_engine(engine, sc, {})
        if "variational" not in eng.capabilities.spectra:
            raise ValueError(f"engine {engine}: Fig. 8 needs a variational spectrum")
        start = time.perf_counter()
        spec = lyapunov_spectrum(eng, method="variational", x0=np.asarray(sc.x0, float), t0=sc.t0,
                                 t_transient=t_transient, t_end=t_end)
        vals = tuple(float(v) for v in spec.exponents)  # descending
        hist_t = hist_l1 = None
        if len(spec.history_t):
            h = np.asarray(spec.history, float)
            hist_t = tuple(np.asarray(spec.history_t, float).tolist())
            hist_l1 = tuple((h.max(axis=1) if h.ndim == 2 else h).tolist())
        runs.append(StepRun(label=f"h = 2π/{n}" if n else "adaptive (dopri5)", integrator=integ,
                            step=sc.period / n if n else None, steps_per_period=n,
                            lambda1=vals[0], exponents=vals, history_t=hist_t,
                            history_lambda1=hist_l1, wall_time=time.perf_counter() - start))
    return StepStudy(scenario=scenario.name, engine=engine, q1=scenario.params.q1,
                     t_transient=t_transient, t_end=t_end, runs=tuple(runs))
