"""Benchmark the reference engine (a benchmark, not a test: it prints numbers and ratios).

Sections (each a function in :data:`SECTIONS`, run in order, adding keys to
one result dict):

* ns per RK4 step of the state and of state + 6x6 variational matrix, measured
  by a loop inside the compiled library (no events, no Python);
* integrating t = 1e5 of the hyperchaotic case (q1 = 0.75) with impacts;
* smooth flight with a plain ``scipy.integrate.solve_ivp`` (DOP853 on the
  CasADi-evaluated right-hand side) against the compiled DOPRI5 and RK4 at the
  same tolerances, per unit time; the accuracies of all three are measured
  against a converged run over a short window, so the ratio is read at stated
  accuracy;
* the variational Lyapunov spectrum over t = 1e5.

Times are CPU seconds of this process (``time.process_time``), which is
robust against other load on the machine; wall seconds are reported next to
them.
"""
from __future__ import annotations

import ctypes
import math
import sys
import time

import numpy as np

__all__ = ["SECTIONS", "run_sections", "hyperchaotic_scenario", "HYPERCHAOTIC_X0"]

#: a state on the hyperchaotic attractor of Fig. 5 b/c (q1 = 0.75): from psi = (0, 0.5, 1.7)
#: at rest the run impacts the wall a few times per forcing period and has two positive
#: exponents (about 0.04 and 0.006 nats, i.e. the paper's 0.06 and 0.01 in bits)
HYPERCHAOTIC_X0 = (0.0, 0.5, 1.7, 0.0, 0.0, 0.0)

def hyperchaotic_scenario(t_end: float = 1e5):
    """The paper's Section 5 system at q1 = 0.75 from :data:`HYPERCHAOTIC_X0` (non-dimensional)."""
    from mbxval.reference import load_scenario, paper_parameters
    return load_scenario({
        "name": "hyperchaotic-q0.75",
        "description": "Section 5 identical rods, q1 = 0.75 (Fig. 5 b/c), hyperchaotic attractor",
        "nondimensional": paper_parameters(0.75).as_dict(),
        "initial": {"psi": list(HYPERCHAOTIC_X0[:3]), "dpsi": list(HYPERCHAOTIC_X0[3:])},
        "run": {"t_end": float(t_end), "dt_out": 0.0, "integrator": "rk4", "steps_per_period": 1000},
        "lyapunov": {"t_transient": 1000.0, "t_end": 1000.0 + float(t_end)},
    })


class _Clock:
    def __enter__(self):
        self.cpu, self.wall = time.process_time(), time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.cpu = time.process_time() - self.cpu
        self.wall = time.perf_counter() - self.wall


def _say(ctx, text):
    if not ctx["quiet"]:
        print(f"bench: {text}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------- sections --

def bench_rk4_step(ctx) -> dict:
    """ns per RK4 step (state; state + variational) inside a C loop."""
    from mbxval.engines.reference.compiled import library
    lib = library()
    p = ctx["scenario"].params.vector()
    dp = ctypes.POINTER(ctypes.c_double)
    out = {}
    n = ctx["n_steps"]
    for var, key in ((0, "rk4_ns_per_step"), (1, "rk4_variational_ns_per_step")):
        z = np.zeros(43)
        z[:6] = HYPERCHAOTIC_X0
        lib.mbx_bench_rk4(p.ctypes.data_as(dp), z.ctypes.data_as(dp), 0.0, 2 * math.pi / 1000, 1000, var)
        best = math.inf
        for _ in range(3):
            with _Clock() as c:
                lib.mbx_bench_rk4(p.ctypes.data_as(dp), z.ctypes.data_as(dp), 0.0, 2 * math.pi / 1000,
                                  n, var)
            best = min(best, c.cpu)
        out[key] = best / n * 1e9
    _say(ctx, f"RK4 step {out['rk4_ns_per_step']:.0f} ns, with variational "
              f"{out['rk4_variational_ns_per_step']:.0f} ns")
    return out


def bench_run(ctx) -> dict:
    """Integrate t_run of the hyperchaotic case with impacts (RK4, N = 1000; DOPRI5 at 1e-10)."""
    from mbxval.engines.reference.flow import Flow, IntegratorOptions
    sc, t_run = ctx["scenario"], ctx["t_run"]
    out = {}
    for integ, key in (("rk4", "rk4"), ("dopri5", "dopri5")):
        opts = IntegratorOptions(integrator=integ, rtol=ctx["rtol"], atol=ctx["atol"])
        flow = Flow(sc.params, sc.x0, 0.0, options=opts)
        with _Clock() as c:
            span = flow.advance(t_run)
        if not span.status.ok:
            raise RuntimeError(f"bench: the hyperchaotic run stopped: {span.message}")
        out[f"run_{key}_seconds"] = c.cpu
        out[f"run_{key}_wall_seconds"] = c.wall
        out[f"run_{key}_impacts"] = flow.impacts_total
        out[f"run_{key}_cpu_per_time_unit"] = c.cpu / t_run
        _say(ctx, f"t = {t_run:g} with {integ}: {c.cpu:.2f} s CPU ({c.wall:.2f} s wall), "
                  f"{flow.impacts_total} impacts")
    out["t_run"] = t_run
    out["run_1e5_seconds"] = out["run_rk4_seconds"] * 1e5 / t_run
    ctx["reference_cpu_per_time_unit"] = out["run_rk4_cpu_per_time_unit"]
    return out


def bench_solve_ivp(ctx) -> dict:
    """scipy's ``solve_ivp`` (DOP853) against the compiled DOPRI5 and RK4, per unit time of smooth
    flight at equal tolerances, with the accuracies each reaches there.

    The baseline is a plain ``solve_ivp`` on the model's right-hand side (the CasADi function the
    reference compiles, called from Python): the price of a Python integrator loop, measured on
    the ``smooth`` scenario (no wall, so no event handling is timed on either side).
    """
    from scipy.integrate import solve_ivp

    from mbxval.engines.reference import CONVERGED
    from mbxval.engines.reference.compiled import functions
    from mbxval.engines.reference.flow import Flow, IntegratorOptions
    from mbxval.reference import load_scenario
    sc = load_scenario("smooth")
    rtol, atol = ctx["rtol"], ctx["atol"]
    t_ivp, t_acc = ctx["t_ivp"], ctx["t_accuracy"]
    rhs, p = functions()["mbx_rhs"], np.asarray(sc.params.vector(), float)
    q1, om = float(sc.params.q1), float(sc.params.omega1)

    def f(t, x):
        return np.asarray(rhs(x, q1 * math.cos(om * t), p), float).ravel()

    with _Clock() as c:
        run = solve_ivp(f, (0.0, t_ivp), sc.x0, method="DOP853", rtol=rtol, atol=atol)
    if not run.success:
        raise RuntimeError(f"bench: the solve_ivp run stopped: {run.message}")
    ivp_per_unit = c.cpu / t_ivp
    _say(ctx, f"solve_ivp DOP853 over t = {t_ivp:g} of smooth flight: {c.cpu:.2f} s CPU")
    per_unit = {}
    for integ in ("rk4", "dopri5"):
        fl = Flow(sc.params, sc.x0, 0.0, options=IntegratorOptions(integrator=integ, rtol=rtol, atol=atol))
        with _Clock() as c:
            fl.advance(t_ivp)
        per_unit[integ] = c.cpu / t_ivp
    # accuracy over the window against a converged run
    grid = np.linspace(0.0, t_acc, 301)
    ref = Flow(sc.params, sc.x0, 0.0, options=IntegratorOptions(**CONVERGED)).advance(t_acc, t_out=grid).x
    ivp = solve_ivp(f, (0.0, t_acc), sc.x0, method="DOP853", rtol=rtol, atol=atol, t_eval=grid)
    errors = {"solve_ivp": float(np.abs(ivp.y.T - ref).max())}
    for integ in ("rk4", "dopri5"):
        fl = Flow(sc.params, sc.x0, 0.0, options=IntegratorOptions(integrator=integ, rtol=rtol, atol=atol))
        errors[integ] = float(np.abs(fl.advance(t_acc, t_out=grid).x - ref).max())
    out = {
        "solve_ivp_cpu_per_time_unit": ivp_per_unit, "solve_ivp_t_span": t_ivp,
        "solve_ivp_scenario": "smooth", "solve_ivp_tolerances": [rtol, atol],
        "max_state_error": errors, "accuracy_window": t_acc,
        # same method family and tolerance: DOPRI5 (compiled) vs DOP853 (solve_ivp)
        "speedup_vs_solve_ivp": ivp_per_unit / per_unit["dopri5"],
        "speedup_rk4_vs_solve_ivp": ivp_per_unit / per_unit["rk4"],
    }
    _say(ctx, f"speed-up over solve_ivp: DOPRI5 {out['speedup_vs_solve_ivp']:.0f}x, RK4 "
              f"{out['speedup_rk4_vs_solve_ivp']:.0f}x; errors {errors}")
    return out


def bench_lyapunov(ctx) -> dict:
    """The variational spectrum of the hyperchaotic case over t_lyapunov (after a transient of 1000)."""
    from mbxval.engines import make_engine

    from ..analysis.lyapunov import lyapunov_spectrum
    sc, t_ly = ctx["scenario"], ctx["t_lyapunov"]
    eng = make_engine("reference", sc)
    with _Clock() as c:
        spec = lyapunov_spectrum(eng, method="variational", t_transient=1000.0,
                                 t_end=1000.0 + t_ly, progress=not ctx["quiet"])
    _say(ctx, f"spectrum over t = {t_ly:g}: {c.cpu:.1f} s CPU ({c.wall:.1f} s wall): "
              f"{np.round(spec.exponents, 4).tolist()} nats")
    return {"lyapunov_seconds": c.cpu, "lyapunov_wall_seconds": c.wall, "lyapunov_t": t_ly,
            "lyapunov_1e5_seconds": c.cpu * 1e5 / t_ly,
            "lyapunov_exponents": spec.exponents.tolist(), "lyapunov_stderr": spec.stderr.tolist()}


def bench_engines(ctx) -> dict:
    """Every engine's cost relative to the reference and its library share (:mod:`.engines`)."""
    from .engines import bench_engines as run
    return run({**ctx, "say": lambda text: _say(ctx, text)})


def bench_studies(ctx) -> dict:
    """The paper's studies: see :mod:`mbxval.comparisons.bench.studies`."""
    if ctx.get("studies", "quick") == "skip":
        return {}
    from . import studies as bs
    _say(ctx, f"studies ({ctx.get('studies', 'quick')}) ...")
    return {"studies": bs.run(quick=ctx.get("studies", "quick") != "full")}


SECTIONS = [bench_rk4_step, bench_run, bench_solve_ivp, bench_lyapunov, bench_engines, bench_studies]




def run_sections(*, quick: bool = False, t_run: float | None = None, t_lyapunov: float | None = None,
                 skip_lyapunov: bool = False, studies: str = "quick", engines=None,
                 quiet: bool = False) -> dict:
    """Run :data:`SECTIONS` and return their results in one JSON-able dict."""
    ctx = {"quiet": quiet,
           "t_run": t_run or (1e4 if quick else 1e5),
           "t_lyapunov": t_lyapunov or (1e4 if quick else 1e5),
           "t_ivp": 20.0 if quick else 100.0, "t_accuracy": 20.0,
           "n_steps": 200_000 if quick else 1_000_000,
           "rtol": 1e-10, "atol": 1e-12, "studies": studies, "engines": engines}
    ctx["scenario"] = hyperchaotic_scenario(ctx["t_run"])
    results: dict = {"time_unit": "non-dimensional (t = alpha1 * tau)",
                     "clock": "CPU seconds of this process (wall seconds alongside)"}
    ctx["results"] = results
    for section in SECTIONS:
        if skip_lyapunov and section is bench_lyapunov:
            continue
        results.update(section(ctx))
    return results
