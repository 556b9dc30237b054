"""Attractor identification: synthetic cycles, real orbits of the reference engine, transitions.

The expected values come from exact constructions (synthetic cycles, a
geometric approach to a cycle, a slow spiral, the logistic map) or from the
mechanics, never from the code under test.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mbxval.comparisons import studies
from mbxval.reference import load_scenario
from mbxval.reference.geometry import state_distance

GREEN_075 = "paper-q0750-green"


def _cycle(points, n, noise=None):
    """n section states cycling through ``points`` (p, 6), plus optional perturbation."""
    pts = np.asarray(points, float)
    x = np.array([pts[k % len(pts)] for k in range(n)])
    return x if noise is None else x + noise


@pytest.mark.tight
def test_detect_period_synthetic_cycles():
    """The period detection's cycles are within its own residual of the true limit (its
    documented bound: for an exact cycle 0, copies repeat exactly)."""
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (3, 6))
    # an exact 3-cycle
    p, how, res, cyc = studies.detect_period(_cycle(pts, 40))
    assert (p, how) == (3, "converged") and res == 0.0
    # a 3-cycle approached geometrically (ratio 0.9 per period): extrapolated to the limit
    n = 200
    v = rng.normal(size=6)
    pert = np.outer(0.9 ** np.arange(n), v) * 0.3
    p, how, res, cyc = studies.detect_period(_cycle(pts, n, pert)[:100])
    assert p == 3 and how == "extrapolated"
    assert np.abs(cyc - pts[[(100 - 3 + k) % 3 for k in range(3)]]).max() <= res
    # a fixed point approached on a slow spiral turning 2π/5 per period: period 1, not 5
    k = np.arange(n)[:, None]
    spiral = 0.2 * 0.995 ** k * (np.cos(2 * math.pi * k / 5) * v + np.sin(2 * math.pi * k / 5)
                                 * np.roll(v, 1))
    p, how, res, cyc = studies.detect_period(pts[0] + spiral)
    assert p == 1 and np.abs(cyc[0] - pts[0]).max() <= res
    # a chaotic sequence (logistic map in every component) has no period
    z = np.empty((300, 6))
    z[0] = rng.uniform(0.1, 0.9, 6)
    for i in range(1, 300):
        z[i] = 3.99 * z[i - 1] * (1 - z[i - 1])
    assert studies.detect_period(z)[0] is None
    assert studies.settled_nonperiodic(z)


@pytest.mark.tight
def test_classify_real_periodic_and_hyperchaotic():
    sc = load_scenario(GREEN_075)
    eng = studies.make_study_engine("reference", sc)
    green = studies.sample_section(eng, sc.x0, transient_periods=0, periods=30)
    cls = studies.classify_section(green.section)
    assert cls.kind == "periodic" and cls.period == 1 and green.impacts == 0
    # x0 lies on the orbit: the detected cycle is within its residual of the engine's discrete
    # cycle, which is within |P_h - P| / (1 - ρ) of the exact one (ρ the largest multiplier
    # modulus; |P_h - P| the RK4 period map's error at x0 from its ladder h, h/2: 16/15 of the
    # difference, order >= 3.8), x0 stored to 12 decimals (5e-13)
    from mbxval.comparisons.analysis.table1 import floquet_exponents
    lam, *_ = floquet_exponents(sc.params, sc.x0)
    rho = float(np.exp(np.max(lam) * sc.period))
    maps = [studies.make_study_engine("reference", sc.with_run(steps_per_period=n)).advance(
        np.asarray(sc.x0, float), sc.t0, sc.t0 + sc.period) for n in (sc.run.steps_per_period, 2 * sc.run.steps_per_period)]
    offset = state_distance(maps[0], maps[1]) / (1 - 2.0**-3.8) / (1 - rho)
    assert state_distance(cls.cycle[0], sc.x0) <= cls.residual + offset + 5e-13
    chaos = studies.sample_section(eng, [0, 1.92, 1.93, 0, 0, 0], transient_periods=100,
                                   periods=120)
    assert studies.detect_period(chaos.section)[0] is None
    assert studies.settled_nonperiodic(chaos.section)
    assert chaos.impacts_per_period > 3.0  # the hyperchaotic solution hits the wall often
    # with exponents the kind is named from them
    assert studies.classify_section(chaos.section, [0.05, 0.02]).kind == "hyperchaotic"
    assert studies.classify_section(chaos.section, [0.05, -0.02]).kind == "chaotic"
    assert studies.classify_section(chaos.section, [0.001, -0.02]).kind == "quasi-periodic"


def test_find_windows_and_transition_kinds():
    def pt(v, kind, period=None, ipp=1.0):
        return studies.BifurcationPoint.from_dict(
            {"branch": "b", "value": v, "index": int(round(v * 10)), "status": "ok",
             "kind": kind, "period": period, "impacts_per_period": ipp,
             "section": [[v, 0, 0, 0, 0, 0]]})
    pts = [pt(0.0, "chaotic"), pt(0.1, "periodic", 1), pt(0.2, "periodic", 2),
           pt(0.3, "chaotic"), pt(0.4, "periodic", 2, 0.0)]
    kinds = [t.kind for t in studies.find_transitions(pts)]
    assert kinds == ["chaotic-to-periodic", "period-doubling", "periodic-to-chaotic",
                     "chaotic-to-periodic"]
    (w,) = studies.find_windows(pts)
    assert w.to_dict()["range"] == [0.1, 0.2] and w.to_dict()["period"] == [1, 2]
    # finite-time exponents flicker across the thresholds: a one-point change is no transition,
    # a change that persists is
    flicker = [pt(v / 10, k) for v, k in enumerate(
        ["chaotic", "hyperchaotic", "chaotic", "chaotic", "hyperchaotic", "hyperchaotic",
         "hyperchaotic", "hyperchaotic"])]
    (t,) = studies.find_transitions(flicker)
    assert t.kind == "chaotic-to-hyperchaotic" and t.to_dict()["between"] == [0.3, 0.4]
