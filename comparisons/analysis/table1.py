"""Table 1 of the paper and the Floquet check of its impact-free columns.

Table 1 lists seven exponents per attractor (Figs. 5-7).  Its unit is not
stated; Eq. 28 defines exponents with ``ln``, but the algorithm it cites
(Wolf et al. 1985) reports bits per unit time.  The columns of the two
impact-free periodic solutions (Fig. 5d at q1 = 0.75 and Fig. 6c at
q1 = 0.7885) settle it without any fitting: a periodic orbit's exponents are
exactly ln|μ_k| / T for the eigenvalues μ_k of its monodromy matrix, and
:func:`floquet_exponents` computes them with CasADi's CVODES sensitivities (an
integrator independent of mbxval's compiled engine).  In bits they agree with
the printed columns to the printed digits (λ4..λ7 of 5d, all of 6c); in nats
they do not (errata E9, E10).

Orbits with impacts get the same treatment from :func:`periodic_orbit`: the
monodromy matrix is the product of the tangent flow and Müller's saltation
matrices (Eq. 32-35) along one period, taken from an engine's tangent map
(:meth:`Engine.tangent`: the reference engine's variational integration by
default; an engine without variational equations gives its perturbation tangent),
and Newton shooting on the Poincaré map converges the orbit first.  Column 6b (the weakly stable blue orbit, four impacts per
period) then agrees with all printed digits, a check of the impact map and
of the saltation algebra together.
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference.geometry import LN2

__all__ = ["PAPER_TABLE1", "floquet_exponents", "periodic_orbit", "periodic_columns"]



#: column -> (q1, attractor, printed λ1..λ7 in the paper's unit)
PAPER_TABLE1 = {
    "5b/c": (0.75, "hyperchaotic (blue)", (0.06, 0.01, 0.0, -0.67, -0.94, -1.48, -2.10)),
    "5d": (0.75, "periodic without impacts (green)", (0.0, -0.010, -0.010, -0.25, -0.25, -1.69, -2.40)),
    "6b": (0.7885, "periodic with impacts (blue)", (0.0, -0.0017, -0.0017, -0.0660, -1.2626, -1.7733, -1.7733)),
    "6c": (0.7885, "periodic without impacts (green)", (0.0, -0.11, -0.11, -0.26, -0.26, -1.71, -2.29)),
    "6d": (0.7885, "periodic with impacts (red)", (0.0, -0.14, -0.28, -0.28, -0.28, -1.39, -2.56)),
    "7a/b/c": (0.786, "quasi-periodic", (0.0, 0.0, -0.0469, -0.0470, -1.2963, -1.6679, -1.8376)),
}


def floquet_exponents(params, x0, *, periods: int = 1, transient_periods: int = 0,
                      tol: float = 1e-12):
    """Exponents of an impact-free periodic orbit from its monodromy matrix.

    Args:
        params: :class:`~mbxval.reference.params.NondimParams`.
        x0: a state on (or attracted to) the orbit at t = 0, shape (6,).
        periods: the orbit's period in forcing periods.
        transient_periods: forcing periods to integrate first.
    Returns:
        (exponents, x_on_orbit, periodicity_error, min_gap): the six non-trivial
        exponents in nats per unit time, descending (the trivial one of the 7-D
        system, Eq. 24, is 0), the converged state, |x(T) - x(0)|, and the
        smallest gap h_i along the orbit (negative means the orbit would hit
        the wall, so this impact-free analysis would not apply).
    """
    import casadi as ca

    from mbxval.reference.model import model

    m = model()
    p = params.vector()
    T = 2.0 * math.pi / params.omega1
    x = ca.SX.sym("x", 6)
    t = ca.SX.sym("t")
    dae = {"x": x, "t": t, "ode": m.rhs(x, t, p)}
    opts = {"abstol": tol, "reltol": tol}
    F = ca.integrator("F", "cvodes", dae, 0.0, T, opts)
    xk = np.asarray(x0, float)
    for _ in range(transient_periods):
        xk = np.array(F(x0=xk)["xf"]).ravel()
    Fp = ca.integrator("Fp", "cvodes", dae, 0.0, periods * T, opts)
    J = Fp.factory("J", ["x0"], ["xf", "jac:xf:x0"])
    xf, mono = J(xk)
    xf, mono = np.array(xf).ravel(), np.array(mono)
    grid = np.linspace(0.0, periods * T, 400 * periods + 1)[1:].tolist()
    traj = np.array(ca.integrator("S", "cvodes", dae, 0.0, grid, opts)(x0=xk)["xf"])
    gaps = np.array([np.array(m.gaps(traj[:, k], p)[0]).ravel() for k in range(traj.shape[1])])
    mu = np.linalg.eigvals(mono)
    lam = np.sort(np.log(np.abs(mu)) / (periods * T))[::-1]
    return lam, xk, float(np.abs(xf - xk).max()), float(gaps.min())


def periodic_orbit(scenario, x0=None, *, periods: int = 1, transient_periods: int = 300,
                   newton_steps: int = 12, tol: float = 1e-11, rtol: float = 1e-12,
                   engine: str = "reference", options: dict | None = None,
                   method: str | None = None, eps: float = 1e-5, scheme: str = "central"):
    """Converge a periodic orbit with impacts by shooting; its exact exponents.

    Args:
        scenario: :class:`~mbxval.reference.scenario.Scenario` (its params; t0 = 0).
        x0: start state (default ``scenario.x0``), shape (6,).
        periods: the orbit's period in forcing periods.
        engine, options: the engine that runs it (:func:`mbxval.engines.make_engine` on the
            scenario with run options DOPRI5 at ``rtol``, atol = rtol / 10, events to 1e-12:
            an engine without DOPRI5 runs its default integrator at them; ``options``
            override them).
        method: its tangent map (None: the engine's best, variational where declared);
            eps, scheme: the perturbation tangent's step and differences.
    Returns:
        dict with ``exponents`` (6 non-trivial, nats per unit time, descending),
        ``x`` (the orbit's state at t = 0 mod period), ``residual``,
        ``impacts_per_period``, ``monodromy`` (6, 6) and ``method``.
    """
    from mbxval.engines import make_engine

    omega1 = scenario.params.omega1
    T = periods * 2.0 * math.pi / omega1
    sc = scenario.with_run(integrator="dopri5", rtol=rtol, atol=rtol * 0.1, event_tol=1e-12)
    eng = make_engine(engine, sc, **(options or {}))
    flow = eng.flow(scenario.x0 if x0 is None else x0, 0.0)
    flow.advance(transient_periods * 2.0 * math.pi / omega1)
    x = np.asarray(flow.x, float).copy()
    for _ in range(newton_steps):
        tan = eng.tangent(x, 0.0, method=method, eps=eps, scheme=scheme)
        step = tan.advance(T, np.eye(6))
        r = np.asarray(tan.x, float) - x
        r[:3] = (r[:3] + math.pi) % (2.0 * math.pi) - math.pi  # angles count modulo 2π
        mono = np.asarray(step.phi, float).copy()
        if np.abs(r).max() < tol:
            break
        x = x - np.linalg.solve(mono - np.eye(6), r)
    lam = np.sort(np.log(np.abs(np.linalg.eigvals(mono))) / T)[::-1]
    return {"exponents": lam, "x": x, "residual": float(np.abs(r).max()),
            "impacts_per_period": step.impacts / periods, "monodromy": mono,
            "method": tan.method}


#: the periodic columns of Table 1 and the built-in scenario on each orbit
PERIODIC_COLUMNS = {"5d": "paper-q0750-green", "6b": "paper-q07885-blue",
                    "6c": "paper-q07885-green", "6d": "paper-q07885-table1-6d"}


def periodic_columns(engine: str = "reference", options: dict | None = None) -> list[dict]:
    """Exact (Floquet) exponents of Table 1's periodic columns, in bits, next to the printed ones.

    Impact-free orbits by CVODES sensitivities (:func:`floquet_exponents`), impacting ones by
    shooting with saltation matrices (:func:`periodic_orbit`, on ``engine`` with ``options``).
    A few seconds in all on the reference.
    """
    from mbxval.reference import load_scenario

    rows = []
    for column, name in PERIODIC_COLUMNS.items():
        sc = load_scenario(name)
        q1, label, printed = PAPER_TABLE1[column]
        fl = floquet_exponents(sc.params, sc.x0)
        if fl[3] > 0.0:  # never reaches the wall
            lam, residual, impacts = fl[0], fl[2], 0.0
        else:
            orbit = periodic_orbit(sc, transient_periods=0 if name.endswith("6d") else 300,
                                   engine=engine, options=options)
            lam, residual, impacts = orbit["exponents"], orbit["residual"], orbit["impacts_per_period"]
        bits = np.r_[0.0, lam] / LN2
        rows.append({"column": column, "scenario": name, "q1": q1, "attractor": label,
                     "impacts_per_period": impacts, "residual": residual,
                     "bits": bits.tolist(), "printed": list(printed),
                     "max_difference": float(np.max(np.abs(bits - np.array(printed))))})
    return rows
