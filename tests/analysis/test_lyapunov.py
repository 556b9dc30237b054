"""Variational Lyapunov spectra (Section 4): Müller's rule, sum rule, periodic orbits, statistics.

Tolerances, by kind (tests/conftest.py): round-off of maps at one state (k · EPS · scale, times
the matrix's condition where it is inverted or its determinant taken); finite differences
against the variational matrix from their own error laws (the truncation by Richardson over ε,
2ε, the noise of the differenced flows over ε, that noise their arithmetic floor or error
estimate); the sum rule Σλ = mean contraction from the integrator's law (the rule's residual
is the variational RK4's defect in ln det Φ, O(h⁴): its ladder N -> 2N); statistics by the
scatter of their estimates.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY
from mbxval.comparisons.analysis.lyapunov import (
    SpectrumAccumulator,
    batch_stderr,
    kaplan_yorke,
    lyapunov_spectrum,
    qr_positive,
)
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.engines import make_engine
from mbxval.engines.reference.compiled import functions
from mbxval.engines.reference.flow import Flow, IntegratorOptions
from mbxval.reference import paper_parameters
from mbxval.reference.geometry import LN2
from mbxval.reference.scenario import scenario_from_params

X_CHAOS = [0.0, 0.5, 1.7, 0.0, 0.0, 0.0]
EPS = float(np.finfo(float).eps)
#: RK4's ladder N -> 2N contracts by at least 2^-3.8 (tests/reference: test_rk4_converges_with_order_4)
RK4_RHO = 2.0**-3.8


def scenario(params, x0, **lyap):
    return scenario_from_params(params, x0, lyapunov=lyap, name="t")


def variational_spectrum(sc, steps_per_period=None, **kw):
    opts = {} if steps_per_period is None else {"steps_per_period": steps_per_period}
    return lyapunov_spectrum(make_engine("reference", sc, **opts), method="variational", **kw)


def sum_rule_bound(sc, spec, **kw) -> float:
    """What the sum rule Σλ = contraction rate may miss by: the variational RK4's defect in
    ln det Φ per unit time, O(h⁴), from the same spectrum at twice the steps per period
    (|r(N) - r(2N)| / (1 - 2^-3.8), r the rule's residual), plus the sums' round-off."""
    fine = variational_spectrum(sc, steps_per_period=2 * sc.run.steps_per_period, **kw)
    r1 = spec.exponent_sum - spec.contraction_rate
    r2 = fine.exponent_sum - fine.contraction_rate
    return abs(r1 - r2) / (1 - RK4_RHO) + 64 * EPS * np.abs(spec.exponents[np.isfinite(spec.exponents)]).sum()


# ------------------------------------------------------------- saltation --

def _impacting_states(params, n, rng):
    """States with the tip on the wall (h3 = 0) moving into it."""
    out = []
    while len(out) < n:
        psi = rng.uniform(-1.0, 1.0, 3)
        c = math.cos(psi[0]) + params.lambda2 * math.cos(psi[1])
        rest = (params.eta - c) / params.lambda3
        if abs(rest) > 1:
            continue
        psi[2] = math.copysign(math.acos(rest), psi[2])
        x = np.r_[psi, rng.normal(size=3)]
        hd = np.asarray(functions()["mbx_gaps"](x, params.vector())[1]).ravel()[2]
        if hd < -0.05:
            out.append(x)
    return out


@pytest.mark.tight
@pytest.mark.parametrize("e", [1.0, 0.7, 0.3])
def test_saltation_determinant_is_e_squared(e):
    """det S = e² to the round-off of S (~100 operations) and its determinant (LU of a 6x6),
    amplified by S's condition: 100 EPS κ(S) relative."""
    p = paper_parameters(0.75, e=e)
    S = functions()["mbx_salt3"]
    for x in _impacting_states(p, 5, np.random.default_rng(1)):
        Sx = np.asarray(S(x, 0.3, p.vector()))
        assert np.linalg.det(Sx) == pytest.approx(e * e, rel=100 * EPS * np.linalg.cond(Sx))


@pytest.mark.tight
def test_contact_entry_map_projects_onto_the_contact_manifold():
    """The entry map is singular (two directions collapse): |det S| is round-off, at most
    100 EPS of ‖S‖⁶ (its smallest singular value round-off, the others at most ‖S‖); perturbed
    states after it keep h3 = 0 and ḣ3 = 0 to first order: the one-sided differences' truncation,
    estimated by halving ε (2 |J(ε) - J(ε/2)|), plus their round-off, 2 × 16 EPS of the gap's
    scale over ε."""
    p = paper_parameters(0.75)
    S0 = functions()["mbx_stick3"]
    gaps = functions()["mbx_gaps"]
    scale = p.eta + 1 + p.lambda2 + p.lambda3
    for x in _impacting_states(p, 3, np.random.default_rng(2)):
        x = x.copy()
        x[3:] *= 1e-4  # a slow impact, as the rattling rule requires
        S = np.asarray(S0(x, 0.3, p.vector()))
        assert abs(np.linalg.det(S)) <= 100 * EPS * np.linalg.norm(S, 2) ** 6
        # perturbed states after the map keep h3 = 0 and hdot3 = 0 to first order
        xp = np.asarray(functions()["mbx_impact3"](x, np.r_[p.vector()[:-1], 0.0])[0]).ravel()
        base = np.array([np.asarray(gaps(xp, p.vector())[k]).ravel()[2] for k in (0, 1)])

        def J(eps, xp=xp, base=base, S=S):
            return np.array([np.array([np.asarray(gaps(xp + eps * col, p.vector())[k]).ravel()[2] for k in (0, 1)])
                             - base for col in S.T]) / eps
        eps = 1e-7
        j1, j2 = J(eps), J(eps / 2)
        bound = 2 * np.abs(j1 - j2).max() + 2 * 16 * EPS * scale * np.abs(S).max() / eps
        assert np.abs(j1).max() <= bound, (np.abs(j1).max(), bound)


@pytest.mark.tight
def test_variational_matrix_matches_perturbed_trajectories():
    """Φ over a span with impacts (Müller's rule, Eq. 32-35) = finite differences of the flow map
    (the same RK4 on the same lattice, so Φ is the discrete map's derivative): within the
    central differences' truncation, O(ε²), a third of |D(ε) - D(2ε)|, and their noise, the
    flow's arithmetic floor (its event locations and round-off: FLOOR_SAFETY × the spread of the
    final state over the reference's arithmetic variants) over ε."""
    p = paper_parameters(0.75)
    t1 = 4.5
    flow = Flow(p, X_CHAOS, 0.0, variational=True)
    span = flow.advance(t1)
    assert len(span.impacts) >= 4
    phi = flow.phi

    def fd(eps):
        out = np.zeros((6, 6))
        for j in range(6):
            d = np.zeros(6)
            d[j] = eps
            plus = Flow(p, np.add(X_CHAOS, d), 0.0)
            minus = Flow(p, np.subtract(X_CHAOS, d), 0.0)
            plus.advance(t1)
            minus.advance(t1)
            assert plus.impacts_total == minus.impacts_total == len(span.impacts)
            out[:, j] = (plus.x - minus.x) / (2 * eps)
        return out
    eps = 1e-6
    d1, d2 = fd(eps), fd(2 * eps)
    floor = arithmetic_spread(scenario_from_params(p, X_CHAOS, run={"t_end": t1}, name="fd"), dt_out=0.0)["x_final"]
    tol = np.abs(d1 - d2).max() / 3 + FLOOR_SAFETY * floor / eps
    print(f"|Φ - FD| = {np.abs(phi - d1).max():.3g}, derived {tol:.3g}, max |Φ| = {np.abs(phi).max():.3g}")
    np.testing.assert_allclose(phi, d1, rtol=0, atol=tol)
    # without the saltation correction the two would differ at O(1)
    assert np.abs(d1).max() > 1.0


@pytest.mark.tight
def test_variational_matrix_matches_finite_differences_of_the_oracle():
    """Φ of the compiled variational flow (Müller's rule at impacts) = central differences of the
    independent oracle's flow map (scipy DOP853 with terminal events) over a span with impacts.

    Tolerance, derived term by term for the Richardson value R(ε) = (4 D(ε) - D(2ε)) / 3 of the
    central differences D (error O(ε⁴)):
    * truncation: |R(ε) - R(2ε)| / 15 (the ε⁴ law);
    * noise: the oracle's error δ at rtol 1e-13 enters D(ε) as δ/ε, so R as 1.5 δ/ε; δ <=
      E/24 with E = |oracle(1e-11) - oracle(1e-13)| (global error ~ rtol^q, q >= 0.7, checked
      by test_oracle_tolerance_proportionality: error(1e-11) <= 25/24 E, error(1e-13) <=
      error(1e-11)/25);
    * the compiled Φ's own error: 25/24 |Φ(rtol 1e-12) - Φ(rtol 1e-14)| (the same law).
    """
    from oracle import solve
    p = paper_parameters(0.75)
    t1, eps, rtol = 4.5, 1e-4, 1e-13

    def phi(r):
        f = Flow(p, X_CHAOS, 0.0, variational=True,
                 options=IntegratorOptions(integrator="dopri5", rtol=r, atol=r / 100, event_tol=1e-14))
        span = f.advance(t1)
        return f.phi, span.impacts

    phi1, impacts = phi(1e-12)
    phi2, _ = phi(1e-14)
    assert len(impacts) >= 8

    def flow_map(x, r=rtol):
        res = solve(p, x, 0.0, t1, rtol=r, atol=r / 100)
        assert [i.constraint for i in res.impacts] == [i.constraint for i in impacts]
        return res.x_final

    delta = np.abs(flow_map(X_CHAOS, 1e-11) - flow_map(X_CHAOS)).max() / 24
    D = {}
    for h in (eps, 2 * eps, 4 * eps):
        D[h] = np.column_stack([(flow_map(np.add(X_CHAOS, h * e)) - flow_map(np.subtract(X_CHAOS, h * e)))
                                / (2 * h) for e in np.eye(6)])
    R1, R2 = (4 * D[eps] - D[2 * eps]) / 3, (4 * D[2 * eps] - D[4 * eps]) / 3
    tol = np.abs(R1 - R2).max() / 15 + 1.5 * delta / eps + 25 / 24 * np.abs(phi1 - phi2).max()
    err = np.abs(R1 - phi1).max()
    # and the flow map's own arithmetic floor over ε (its round-off carried by the orbit)
    floor = arithmetic_spread(scenario_from_params(p, X_CHAOS, run={"t_end": t1}, name="fd"),
                              {"integrator": "dopri5", "rtol": 1e-12, "atol": 1e-14}, dt_out=0.0)["x_final"]
    tol += 1.5 * FLOOR_SAFETY * floor / eps
    print(f"|Φ - FD(oracle)| = {err:.3g}, derived tolerance {tol:.3g}, max |Φ| = {np.abs(phi1).max():.3g}")
    assert err <= tol
    assert tol < 1e-5 * np.abs(phi1).max()         # a sharp check: Φ is O(10) here


#: two-point geometry (two-point-contact's rods) with e = 0, rod 3 a little above the wall:
#: O3 lands first (plastic: held), the tip lands while O3 is held (both held), O3 lifts off
DROP_X0 = np.array([0.0, math.acos(0.8) + 0.02, math.pi / 2 + 0.01, 0.0, 0.0, 0.0])


def drop_params():
    from mbxval.reference import load_scenario
    return load_scenario("two-point-contact").params.replace(e=0.0)


@pytest.mark.tight
def test_variational_matrix_through_two_held_points_matches_the_oracle():
    """Φ through two entries into persistent contact -- O3's plastic impact, then the tip's
    while O3 is held (the saltation of an impact on A = {O3, tip} into the field with both
    held) -- and O3's release = central differences of the oracle's flow map; Φ has rank 2
    (two directions collapse per held point).  Tolerance: the derivation of
    test_variational_matrix_matches_finite_differences_of_the_oracle."""
    from oracle import solve
    p = drop_params()
    t1, eps, rtol = 1.5, 1e-4, 1e-13

    def phi(r):
        f = Flow(p, DROP_X0, 0.0, variational=True,
                 options=IntegratorOptions(integrator="dopri5", rtol=r, atol=r / 100, event_tol=1e-14))
        span = f.advance(t1)
        return f, span

    f1, span = phi(1e-12)
    f2, _ = phi(1e-14)
    phi1, phi2 = f1.phi, f2.phi
    assert [i.constraint for i in span.impacts] == [2, 3] and [c.constraint for c in span.contacts] == [2]
    assert f1.held == (3,) and f1.span_collapsed_points == 2 and f1.stats["max_held"] == 2

    def flow_map(x, r=rtol):
        res = solve(p, x, 0.0, t1, rtol=r, atol=r / 100)
        assert [i.constraint for i in res.impacts] == [2, 3]
        assert [c.constraint for c in res.contacts] == [2, 3]
        return res.x_final

    delta = np.abs(flow_map(DROP_X0, 1e-11) - flow_map(DROP_X0)).max() / 24
    D = {}
    for h in (eps, 2 * eps, 4 * eps):
        D[h] = np.column_stack([(flow_map(DROP_X0 + h * e) - flow_map(DROP_X0 - h * e)) / (2 * h)
                                for e in np.eye(6)])
    R1, R2 = (4 * D[eps] - D[2 * eps]) / 3, (4 * D[2 * eps] - D[4 * eps]) / 3
    tol = np.abs(R1 - R2).max() / 15 + 1.5 * delta / eps + 25 / 24 * np.abs(phi1 - phi2).max()
    err = np.abs(R1 - phi1).max()
    floor = arithmetic_spread(scenario_from_params(p, DROP_X0, run={"t_end": t1}, name="fd"),
                              {"integrator": "dopri5", "rtol": 1e-12, "atol": 1e-14}, dt_out=0.0)["x_final"]
    tol += 1.5 * FLOOR_SAFETY * floor / eps
    print(f"|Φ - FD(oracle)| = {err:.3g}, derived tolerance {tol:.3g}, max |Φ| = {np.abs(phi1).max():.3g}")
    assert err <= tol
    assert tol < 1e-8 * np.abs(phi1).max()
    sv = np.linalg.svd(phi1, compute_uv=False)
    # rank 2: four directions gone, their singular values round-off (64 EPS of the largest)
    assert sv[1] > 0.1 and sv[2] <= 64 * EPS * sv[0]


def test_spectrum_counts_two_collapsed_directions_per_held_point():
    """A window in which two points end up held at once (each through a plastic impact) has
    four exponents of -inf; a run whose only such entry is of one point has two."""
    from mbxval.reference import load_scenario
    period = 2 * math.pi
    spec = variational_spectrum(scenario(drop_params(), DROP_X0), t_transient=0.0, t_end=4 * period)
    assert spec.collapsed == 4 and np.all(np.isinf(spec.exponents[2:]))
    assert np.all(np.isfinite(spec.exponents[:2])) and spec.contact_phases >= 2
    # two-point-contact: O3 and the tip rest from t = 0 (they join at rest: nothing collapses),
    # later only the tip comes to rest through an impact (the rattling rule)
    sc = load_scenario("two-point-contact")
    spec = variational_spectrum(scenario(sc.params, sc.x0), t_transient=0.0, t_end=2 * period)
    assert spec.collapsed == 2 and np.all(np.isfinite(spec.exponents[:4]))


# --------------------------------------------------------------- spectra --

@pytest.mark.tight
def test_exponent_sum_equals_mean_contraction_rate():
    """Σλ = (∫ tr A dt + 2 N ln e) / T, with e < 1 so that the impact term matters."""
    p = paper_parameters(0.75, e=0.8)
    sc = scenario(p, X_CHAOS)
    window = dict(t_transient=50.0, t_end=50.0 + 40 * 2 * math.pi)
    spec = variational_spectrum(sc, **window)
    assert spec.impacts > 20
    impact_term = 2 * spec.impacts * math.log(0.8) / (spec.t_end - spec.t_transient)
    assert abs(impact_term) > 0.01
    assert spec.exponent_sum == pytest.approx(spec.contraction_rate, abs=sum_rule_bound(sc, spec, **window))
    np.testing.assert_allclose(spec.exponents_bits, spec.exponents / LN2, rtol=2 * EPS)
    assert np.all(np.diff(spec.exponents) <= 0)


@pytest.mark.tight
def test_stable_periodic_orbit_has_only_the_trivial_zero():
    """No wall, from rest: a stable forced oscillation; the 7-D spectrum (Eq. 24) is 0 and six negatives."""
    p = paper_parameters(0.75, eta=math.inf)
    sc = scenario(p, [0.0] * 6)
    window = dict(t_transient=150.0, t_end=150.0 + 100 * 2 * math.pi)
    spec = variational_spectrum(sc, **window)
    lam7 = spec.spectrum7
    assert np.sum(np.abs(lam7) < 1e-3) == 1 and lam7[0] == 0.0
    assert np.all(spec.exponents < -0.03), spec.exponents
    assert np.all(spec.stderr < 0.02)
    assert spec.kaplan_yorke == 1.0  # a limit cycle of the 7-D flow
    assert spec.impacts == 0
    assert spec.exponent_sum == pytest.approx(spec.contraction_rate, abs=sum_rule_bound(sc, spec, **window))


def test_stopping_rule_and_history():
    p = paper_parameters(0.75)
    sc = scenario(p, X_CHAOS)
    spec = variational_spectrum(sc, t_transient=20.0, t_end=20.0 + 2000 * 2 * math.pi,
                                stop_stderr=0.05, min_periods=100, blocks=10)
    assert spec.stopped_early and spec.t_end < 20.0 + 2000 * 2 * math.pi
    assert np.all(spec.stderr < 0.05)
    assert spec.history.shape == (len(spec.history_t), 6)
    assert np.all(np.diff(spec.history_t) > 0)
    d = spec.to_dict()
    assert {"exponents", "exponents_bits", "stderr", "kaplan_yorke", "impacts", "t_transient",
            "t_end", "method"} <= set(d)


# ------------------------------------------------------------ statistics --

@pytest.mark.tight
def test_kaplan_yorke_dimension():
    # a few additions and a division: their round-off
    assert kaplan_yorke([0.06, 0.01, 0.0, -0.67, -0.94, -1.48, -2.10]) == pytest.approx(3 + 0.07 / 0.67, rel=16 * EPS)
    assert kaplan_yorke([-0.1, -0.2]) == 0.0
    assert kaplan_yorke([0.0, -0.5, -1.0]) == pytest.approx(1.0, rel=16 * EPS)
    assert kaplan_yorke([0.5, 0.2]) == 2.0


def test_batch_stderr_matches_iid_theory():
    rng = np.random.default_rng(3)
    n, dt, sigma = 4000, 0.5, 0.3
    logs = rng.normal(0.1 * dt, sigma, size=(n, 2))
    blocks = 40
    se = batch_stderr(logs, np.full(n, dt), blocks=blocks)
    expected = sigma / math.sqrt(n) / dt
    # 3σ of the estimate's own scatter: a standard deviation from b blocks is off by a relative
    # 1 / sqrt(2 (b - 1)) (0.11 here)
    assert np.all(np.abs(se / expected - 1) < 3 / math.sqrt(2 * (blocks - 1))), (se, expected)


@pytest.mark.tight
def test_qr_positive_and_accumulator():
    """Householder QR of a 6x6: Q orthogonal to its round-off (~10 n EPS); |det| from LU and
    from R agree to the determinant's, 100 EPS κ(m); the accumulator's sums are exact logs."""
    rng = np.random.default_rng(4)
    m = rng.normal(size=(6, 6))
    q, r = qr_positive(m)
    np.testing.assert_allclose(q.T @ q, np.eye(6), rtol=0, atol=60 * EPS)
    assert np.all(r > 0)
    np.testing.assert_allclose(np.abs(np.linalg.det(m)), np.prod(r), rtol=100 * EPS * np.linalg.cond(m))
    acc = SpectrumAccumulator(0.0)
    for _ in range(100):
        acc.add(np.log([2.0, 1.0, 0.5, 0.25, 0.1, 3.0]), 1.0, impacts=1, divergence=-1.0)
    spec = acc.result(method="perturbation", e=1.0)
    np.testing.assert_allclose(spec.exponents, np.sort(np.log([2.0, 1.0, 0.5, 0.25, 0.1, 3.0]))[::-1],
                               rtol=0, atol=100 * 16 * EPS)   # 100 sums of logs of size <= 2.3
    assert spec.contraction_rate == pytest.approx(-1.0, rel=100 * EPS) and spec.impacts == 100
    assert spec.method == "perturbation" and spec.t_end == 100.0 and spec.collapsed == 0
    # contact phases: 2 collapsed directions per point held at once (1 if the engine does not say)
    for held, collapsed in ((None, 2), (1, 2), (2, 4), (3, 6)):
        acc = SpectrumAccumulator(0.0)
        acc.add(np.log([2.0, 1.0, 0.5, 0.25, 0.1, 3.0]), 1.0, contact_phases=1, max_held=held)
        acc.add(np.log([2.0, 1.0, 0.5, 0.25, 0.1, 3.0]), 1.0, contact_phases=0, max_held=3)
        spec = acc.result(method="variational", e=1.0)
        assert spec.collapsed == collapsed and np.sum(np.isinf(spec.exponents)) == collapsed


# ------------------------------------------------------------------- CLI --

def test_lyapunov_cli_json(capsys):
    from mbxval.comparisons.cli import main
    assert main(["lyapunov", "smooth", "--t-transient", "0", "--t-end", "120", "--json", "--quiet"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["exponents"]) == 6 and d["method"] == "variational"
    assert d["exponents"] == sorted(d["exponents"], reverse=True)
    np.testing.assert_allclose(d["exponents_bits"], np.array(d["exponents"]) / LN2, rtol=2 * EPS)
    assert main(["lyapunov", "smooth", "--t-transient", "0", "--t-end", "13", "--method",
                 "perturbation", "--json", "--quiet"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["method"] == "perturbation" and len(d["exponents"]) == 6
