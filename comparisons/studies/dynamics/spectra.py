"""Table 1's spectra on one engine, with error bars and the sum rule (paper Table 1, Eq. 28-35).

Table 1 has six columns (Figs. 5b/c, 5d, 6b, 6c, 6d, 7a/b/c) of seven exponents each (the
7-D system of Eq. 24: six non-trivial ones and the trivial 0 of the forcing phase).

Periodic columns (5d, 6b, 6c, 6d; :data:`~mbxval.comparisons.analysis.table1.PERIODIC_COLUMNS`):
the orbit is converged by shooting on the engine from the reference's orbit state
(:func:`~mbxval.comparisons.analysis.table1.periodic_orbit`, the engine's best tangent: variational
with Müller's saltation matrices, Eq. 32-35, where declared, else perturbed restarts) and its
Floquet exponents ln|μ|/T are the column.  Their error bar is the sensitivity to the tangent: the
monodromy matrix evaluated again at the converged state by the same method at a cruder setting
(the variational tangent at a 100x looser tolerance, the perturbation tangent at a 10x larger
step), error = |λ - λ'| per exponent.

Chaotic columns (5b/c hyperchaotic, 7a/b/c quasi-periodic): the engine starts on the
reference's attractor (the reference's state at the scenario's t_transient), runs
``settle`` periods of its own transient and then the QR loop of
:func:`~mbxval.comparisons.analysis.lyapunov.lyapunov_spectrum` over ``periods`` forcing periods
(a perturbation engine on :data:`CHAOTIC_TANGENT`, its periodic columns' central differences);
the error bar is the batch-means standard error of the running average (20 blocks).

Sum rule (Eq. 29-35 with e = 1: det S = e² = 1 at every impact): Σλ equals the time average of
the phase-space contraction rate tr A.  The variational tangent integrates ∫ tr A itself; for
any other engine tr A is evaluated (the reference model's Jacobian, Eq. 27) along the engine's
own trajectory over the same window, sampled at ``samples`` points per period and either
side of each impact (tr A jumps there), and the quadrature's error is estimated from the same
sum at half the samples.

An engine whose impacts are resolved only within a time step (``Capabilities.impacts ==
"stepped"``) has a flow map that is not differentiable across an impact: a perturbation
tangent over an impacting period measures the step's switching, not the dynamics, so its
impacting columns get a reason instead of a number (its impact-free columns are computed).
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from mbxval.engines import get_engine, make_engine, spectrum_method
from mbxval.reference import load_scenario
from mbxval.reference.geometry import LN2

from ...analysis.lyapunov import lyapunov_spectrum
from ...analysis.table1 import PAPER_TABLE1, PERIODIC_COLUMNS, periodic_orbit

__all__ = ["CHAOTIC_COLUMNS", "CHAOTIC_TANGENT", "ColumnTask", "column_record", "tangent_reason", "sum_tolerance",
           "integration_error", "RATE_BOUND"]

#: the chaotic columns of Table 1 and the built-in scenario on each attractor
CHAOTIC_COLUMNS = {"5b/c": "paper-q0750-hyperchaotic", "7a/b/c": "paper-q0786-quasiperiodic"}

#: shooting of :func:`periodic_orbit`: its integration tolerance (DOPRI5 rtol; events to 1e-12)
SHOOT_RTOL = 1e-12
#: the perturbation step of the shooting's tangent (central differences) and of the second one
SHOOT_EPS = 1e-5
#: a perturbation engine's chaotic columns: the same tangent as its periodic ones, central
#: differences at :data:`SHOOT_EPS`, not the forward 1e-7 of ``lyapunov_spectrum``'s default.
#: Each differenced column must resolve the smallest stretch of a period, e^(λ_min T) =
#: 1.1e-4 on 5b/c (the reference's λ = −1.45, T = 2π) and 7.0e-4 for 7a/b/c's −1.16: a map of
#: noise δ puts δ/ε into every column.  Forward at 1e-7 leaves 1e-4 for δ = 1e-11; Siconos
#: event-driven's map noise probed at 1.2e-12-1.8e-12 at the columns' starts
#: (:func:`~..continuation.orbits.map_noise`, an ad hoc run; its blue-orbit cells record
#: 1.2e-12-2.8e-11, ``reports/dynamics``), and its restarts along a run see more: there
#: its spectrum lost 0.15 nats of contraction (the full study before this choice: 7a/b/c's
#: λ6 at 26 σ, Σλ off its own sum rule by 0.15; an ad hoc run of 200 periods, not a test's:
#: λ6 −0.997 forward at 1e-7, −1.157 central at 1e-5, the reference's −1.156; Σλ −3.201,
#: −3.393, −3.394).  ``tests/studies/test_attractors.py`` holds both tangents to the
#: reference on 100 periods: the forward one fails, the central one agrees.
#: Central at 1e-5 leaves δ/ε = 2e-6 for δ = 2e-11 and a truncation of ε²/6 |∂³P| = 2.3e-8
#: (:data:`~..continuation.orbits.TANGENT_CURVATURE`), both far below 1.1e-4; it costs
#: ``PERTURBATION_RUNS["central"]`` runs a period instead of the forward scheme's 7
CHAOTIC_TANGENT = {"eps": SHOOT_EPS, "scheme": "central"}


@dataclasses.dataclass(frozen=True)
class ColumnTask:
    """One column on one engine (picklable: it travels to a worker).

    x0, t0: where it starts (periodic: the reference's orbit state at t = 0; chaotic: the
    reference's state at t_transient); settle, periods: a chaotic column's own transient and
    averaging window (forcing periods); samples: of the contraction quadrature per period;
    transient: a periodic column's periods before the shooting; newton_steps: its most
    shooting steps (each 13 runs of one period).
    """

    column: str
    engine: str
    options: dict
    x0: tuple[float, ...] | None = None
    t0: float = 0.0
    settle: int = 10
    periods: int = 200
    samples: int = 64
    transient: int = 0
    newton_steps: int = 6


def tangent_reason(engine: str, impacting: bool) -> str | None:
    """None if ``engine`` has a tangent usable on a column (with impacts or not), else why not."""
    caps = get_engine(engine).capabilities
    if spectrum_method(caps) is None:
        return (f"engine {engine} declares no tangent map (spectra {list(caps.spectra)}, "
                f"restart {caps.restart})")
    if impacting and caps.impacts == "stepped" and "variational" not in caps.spectra:
        return (f"engine {engine} resolves impacts only within a time step (impacts 'stepped'): "
                "its flow map is not differentiable across an impact, so a perturbation tangent "
                "over impacting periods is meaningless")
    return None


#: a bound on the spectral radius of A = ∂f/∂x (Eq. 27) on the paper's attractors (measured:
#: at most 8.1 over 300 periods of the hyperchaotic attractor of Fig. 5b, median 2.9)
RATE_BOUND = 10.0


def integration_error(engine) -> float | None:
    """Error of ln det Φ per unit time of ``engine``'s integrator, from its declared error law
    (:meth:`Engine.error_law`), or None when the law is of its contact model (a stiffness, a
    contact time), not of its integrator.

    Liouville's formula det Φ = exp ∫ tr A holds for the exact flow; a one-step method of
    order p with step h commits (h L)^(p+1) / (p+1)! per step on y' = A y (L =
    :data:`RATE_BOUND`), so L^(p+1) h^p / (p+1)! per unit time (RK4: L⁵ h⁴ / 120); an
    error-controlled one keeps each of the six columns to rtol over a period: 6 rtol / T.
    """
    law = engine.error_law()
    if law.setting in ("h", "dt"):
        p = float(law.order)
        return RATE_BOUND ** (p + 1) * law.value**p / math.gamma(p + 2)
    if law.setting == "rtol":
        return 6.0 * law.value / engine.scenario.period
    return None


def sum_tolerance(spec, quadrature_error: float, integration: float | None,
                  k: float = 3.0) -> float | None:
    """How far Σλ may lie from the mean contraction rate (nats per unit time).

    Variational: the integration error of ln det Φ per unit time (:func:`integration_error`)
    plus the QR's round-off.  A perturbation tangent's Σλ carries the statistical error of the
    running average: its standard error is at most sqrt(Σ se_i²) if the exponents'
    fluctuations were independent (they are anti-correlated, the sum being the
    best-determined quantity), so k = 3 of it, plus twice the estimated quadrature error of
    the contraction along the trajectory, plus the integration error.  None when the
    integration error is unknown (:func:`integration_error`).
    """
    if integration is None:
        return None
    if spec.method == "variational":
        return float(integration + 64 * np.finfo(float).eps)
    se = np.nan_to_num(np.asarray(spec.stderr, float), nan=0.0)
    return float(k * math.sqrt(float(np.sum(se**2))) + 2.0 * quadrature_error + integration)


def _bits7(lam6) -> list[float]:
    """The 7-D spectrum (the six plus the trivial 0, Eq. 24), descending, in nats."""
    return np.sort(np.append(np.asarray(lam6, float), 0.0))[::-1].tolist()


def _periodic(task: ColumnTask) -> dict:
    name = PERIODIC_COLUMNS[task.column]
    sc = load_scenario(name)
    orbit = periodic_orbit(sc, x0=task.x0, transient_periods=task.transient,
                           newton_steps=task.newton_steps, engine=task.engine,
                           options=task.options, rtol=SHOOT_RTOL,
                           eps=SHOOT_EPS, scheme="central")
    run = sc.with_run(integrator="dopri5", rtol=SHOOT_RTOL, atol=SHOOT_RTOL * 0.1,
                      event_tol=1e-12)
    eng = make_engine(task.engine, run, **(task.options or {}))
    method = orbit["method"]
    if method == "variational":  # the variational tangent again, at a 100x looser tolerance
        loose = sc.with_run(integrator="dopri5", rtol=SHOOT_RTOL * 100, atol=SHOOT_RTOL * 10,
                            event_tol=1e-12)
        tan = make_engine(task.engine, loose, **(task.options or {})).tangent(
            orbit["x"], 0.0, method=method)
        second = "variational, rtol x 100"
    else:  # the perturbation tangent again, at a 10x larger step
        tan = eng.tangent(orbit["x"], 0.0, method=method, eps=10 * SHOOT_EPS, scheme="central")
        second = "perturbation, eps x 10"
    mono = np.asarray(tan.advance(sc.period, np.eye(6)).phi, float)
    lam2 = np.sort(np.log(np.abs(np.linalg.eigvals(mono))) / sc.period)[::-1]
    err = np.abs(np.array(_bits7(orbit["exponents"])) - np.array(_bits7(lam2))).tolist()
    return {"kind": "periodic", "scenario": name, "exponents": _bits7(orbit["exponents"]),
            "error": err, "error_kind": f"|lambda - lambda({second})|",
            "residual": orbit["residual"], "impacts_per_period": orbit["impacts_per_period"],
            "method": orbit["method"], "x": np.asarray(orbit["x"], float).tolist(),
            "sum_check": _periodic_sum(eng, orbit, err)}


def _periodic_sum(eng, orbit, err, samples: int = 1024) -> dict:
    """Sum rule over one period of the converged orbit: Σλ = ln|det M| / T against the mean of
    tr A along it (plus 2 N ln e / T for its N impacts, 0 at e = 1); tolerance: the exponents'
    error bars summed, twice the quadrature error and the integration error."""
    sc = eng.scenario
    rate, quad = _contraction(eng, orbit["x"], 0.0, 1, samples)
    e = sc.params.e
    rate += 2.0 * orbit["impacts_per_period"] * math.log(e) / sc.period if e > 0 else -math.inf
    s = float(np.sum(orbit["exponents"]))
    integ = integration_error(eng)
    tol = None if integ is None else float(np.nansum(err)) + 2.0 * quad + integ
    return {"exponent_sum": s, "contraction_rate": float(rate), "difference": s - float(rate),
            "tolerance": tol, "quadrature_error": quad, "applies": True,
            "holds": None if tol is None else bool(abs(s - rate) <= tol)}


def _contraction(eng, x0, t0: float, periods: int, samples: int) -> tuple[float, float]:
    """Mean of tr A (the reference model's Jacobian, Eq. 27) along the engine's trajectory
    over ``periods`` periods from (x0, t0), and an estimate of the quadrature's error.

    tr A jumps at an impact (ψ̇ does), so each period is run twice from its start
    (:meth:`Engine.run`): once for its impact times, once sampled on ``samples`` points plus
    1e-9 either side of each impact, and the trapezoid rule is applied to the smooth pieces
    between; the error estimate is the difference from the same sum on every other uniform
    point (the trapezoid's error is O(Δt²) on smooth pieces, so this over-estimates it 3x).
    """
    from mbxval.reference.model import model

    sc = eng.scenario
    T, p = sc.period, sc.params.vector()
    div_fn = model().divergence
    x, t = np.asarray(x0, float), float(t0)
    full = half = 0.0
    for _ in range(int(periods)):
        t1 = t + T
        first = eng.run(x, t, np.array([t1]), t1)
        jumps = [i.t for i in first.impacts] + [c.t_start for c in first.contacts]
        uniform = t + T * np.arange(1, samples + 1) / samples
        sides = np.array([v for tj in jumps for v in (tj - 1e-9, tj + 1e-9) if t < v < t1])
        grid = np.unique(np.concatenate([uniform, sides]))
        res = eng.run(x, t, grid, t1)
        if not res.status.ok or float(res.t_final) < t1 - 1e-9 * T:
            raise RuntimeError(f"{eng.name}: the contraction's run from t = {t:.6g} stopped at "
                               f"t = {float(res.t_final):.6g}: {res.message or res.status}")
        out_t = np.asarray(res.t, float).ravel()
        xs = np.vstack([x[None, :], np.asarray(res.x, float)])
        ts = np.concatenate([[t], out_t])
        div = np.asarray(div_fn.map(ts.size)(xs.T, ts[None, :], p)).ravel()
        # the half sum drops every other uniform point (the times the engine returned)
        dropped = uniform[0::2]
        near = np.abs(out_t[:, None] - dropped[None, :]).min(axis=1) < 1e-12 * T
        keep = np.concatenate([[True], ~near])
        full += float(np.trapezoid(div, ts))
        half += float(np.trapezoid(div[keep], ts[keep]))
        x, t = np.asarray(res.x_final, float), float(res.t_final)
    span = periods * T
    return full / span, abs(full - half) / span


def _chaotic(task: ColumnTask) -> dict:
    name = CHAOTIC_COLUMNS[task.column]
    sc = load_scenario(name)
    eng = make_engine(task.engine, sc, **(task.options or {}))
    T = sc.period
    t_avg = task.t0 + task.settle * T
    t_end = t_avg + task.periods * T
    # blocks of at least 10 periods: the local exponents stay correlated over a few periods,
    # and batch means of shorter blocks under-state the error
    spec = lyapunov_spectrum(eng, x0=task.x0, t0=task.t0, t_transient=t_avg, t_end=t_end,
                             blocks=max(2, min(20, task.periods // 10)), **CHAOTIC_TANGENT)
    unchecked = None
    if spec.method == "variational":
        rate, quad = spec.contraction_rate, 0.0
    else:  # the engine's own trajectory over the same window
        try:
            flow = eng.flow(np.asarray(task.x0, float), task.t0)
            flow.advance(t_avg)
            rate, quad = _contraction(eng, flow.x, t_avg, task.periods, task.samples)
        except Exception as exc:  # the spectrum stands without its sum check
            rate, quad = None, None
            unchecked = f"{type(exc).__name__}: {exc}"
    tol = None if unchecked else sum_tolerance(spec, quad, integration_error(eng))
    lam = spec.exponents
    err = np.nan_to_num(np.asarray(spec.stderr, float), nan=math.nan)
    order = np.argsort(-np.append(lam, 0.0), kind="stable")
    return {"kind": "chaotic", "scenario": name,
            "exponents": np.append(lam, 0.0)[order].tolist(),
            "error": np.append(err, 0.0)[order].tolist(), "error_kind": "batch-means standard error",
            "impacts_per_period": spec.impacts / max(spec.periods, 1), "method": spec.method,
            "periods": spec.periods, "blocks": spec.blocks, "kaplan_yorke": spec.kaplan_yorke,
            "mismatched_periods": spec.extra.get("mismatched_periods"),
            "sum_check": {"exponent_sum": spec.exponent_sum, "contraction_rate": rate,
                          "difference": None if rate is None else float(spec.exponent_sum - rate),
                          "tolerance": tol,
                          "quadrature_error": quad,
                          "applies": spec.collapsed == 0 and unchecked is None,
                          "holds": None if tol is None or unchecked else bool(
                              spec.collapsed == 0 and abs(spec.exponent_sum - rate) <= tol),
                          **({"reason": unchecked} if unchecked else {})}}


def column_record(task: ColumnTask) -> dict:
    """The sweep's task function: one column on one engine as a JSON-able record (runs in a
    worker; an engine error becomes the record's ``status`` and ``message``)."""
    start = time.perf_counter()
    try:
        rec = (_periodic if task.column in PERIODIC_COLUMNS else _chaotic)(task)
        rec["status"] = "ok"
    except Exception as exc:  # one column's failure ends nothing else
        rec = {"status": "failed", "message": f"{type(exc).__name__}: {exc}"}
    q1, label, printed = PAPER_TABLE1[task.column]
    rec.update(column=task.column, engine=task.engine, q1=q1, attractor=label,
               paper_bits=list(printed), wall_time=time.perf_counter() - start)
    if rec["status"] == "ok":
        rec["exponents_bits"] = (np.asarray(rec["exponents"]) / LN2).tolist()
    return rec
