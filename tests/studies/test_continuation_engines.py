"""Continuation through the engine protocol: on Pinocchio's perturbation tangent, against the
reference's variational one; the command's --engine and --option.

The reference continues blue's branch with its variational monodromy (exact for its discrete
map, saltation matrices at every impact); Pinocchio, which has no variational equations,
with central differences of restarts (:class:`~mbxval.engines.PerturbationTangent`,
step ``OrbitSettings.tangent_eps``).  The Neimark-Sacker point both locate must agree within
what the perturbation tangent's error can move it, derived in
:func:`test_neimark_sacker_point_on_pinocchio_agrees_with_the_reference`.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scipy.linalg
from cli_runner import run_cli

from mbxval.comparisons import studies
from mbxval.comparisons.analysis.derivation import SAFETY
from mbxval.reference import load_scenario

#: the smallest span that holds blue's Neimark-Sacker point (q1 = 0.7882637 on the reference)
#: with orbits on both sides: one step of 5e-6 above it, three below; the whole of Fig. 4c's
#: 0.7880:0.7885 takes ~2 minutes on Pinocchio (45 orbits, 13 runs per tangent map)
LO, HI, STEP = 0.78825, 0.78827, 5e-6


def _critical(mu):
    """The multiplier of the upper half plane nearest the unit circle (the Neimark-Sacker pair's)."""
    mu = np.asarray(mu, complex)
    upper = mu[mu.imag > 1e-10]
    return upper[np.argmin(np.abs(np.abs(upper) - 1.0))]


def _ns(res):
    (branch,) = res.branches
    (ns,) = [f for f in branch.bifurcations if f.kind == "neimark-sacker"]
    return branch, ns


@pytest.fixture(scope="module")
def blue():
    """Blue's branch over [LO, HI] on the reference, then on Pinocchio from the reference's orbit
    at HI (a Pinocchio transient of 300 periods would take 15 s more and find the same orbit)."""
    sc = load_scenario("paper-q07885-blue")
    seed = studies.scenario_seed(sc.with_params(q1=HI), transient=300)
    settings = studies.ContinuationSettings(step=STEP, first_step=1.0, switch_period_doubling=False)
    ref = studies.continuation(sc, lo=LO, hi=HI, seeds=[seed], directions=("down",),
                               settings=settings)
    top = next(p for p in ref.branches[0].points if p.value == HI)
    start = studies.BranchSeed(label="blue", value=HI, state=top.state, period=1, origin="reference")
    pin = studies.continuation(sc, lo=LO, hi=HI, seeds=[start], directions=("down",),
                               engine="pinocchio", settings=settings)
    return sc, settings, ref, pin


@pytest.mark.pinocchio
@pytest.mark.tight
def test_neimark_sacker_point_on_pinocchio_agrees_with_the_reference(blue):
    """The Neimark-Sacker value on Pinocchio (perturbation tangent) and on the reference
    (variational), within the perturbation tangent's error carried to the parameter.

    Derivation.  Each engine locates the value q where the critical multiplier crosses
    |μ| = 1; near it |μ| moves with slope s = d|μ|/dq, so an error δμ of the multiplier moves
    the crossing by δμ / |s| (s: the smallest secant slope (|μ| - 1) / (q - q_NS) of the
    reference branch's points nearest the point, a lower bound of |s| there).  The
    multiplier's error is the monodromy's, δμ = yᴴ δM x / yᴴx to first order (x, y its right
    and left eigenvectors on the reference), so |δμ| <= |y|ᵀ B |x| / |yᴴx| for an entrywise
    bound B >= |δM|.  Column j of the central difference with step ε (``tangent_eps``) is off
    the exact column by

    (a) truncation: ε²/6 ∂³P/∂x_j³ = ε²/6 ∂²M_j/∂x_j², the second derivative of the
        reference's exact column along e_j (central differences of its variational M at
        x ± h e_j, h = 1e-3);
    (b) the integrator: each of the two restarts is off the exact period map by at most the
        engine's error δ_E at its tolerance, so their quotient by at most δ_E / ε.  δ_E from
        the tolerance law (error ∝ rtol, :func:`mbxval.engines.laws.tolerance_law`):
        10/9 |P(rtol) - P(rtol/10)|, the engine's own period map a decade tighter;
    (c) the orbit: Pinocchio's orbit is off the reference's by Δx = (I - M)⁻¹ (P_E - P_R),
        |Δx| <= ||(I - M)⁻¹||∞ (δ_E + δ_R) (δ_R the reference's error, the same way), which
        moves M by Σ_k |∂M/∂x_k| |Δx| (∂M/∂x_k by central differences on the reference).

    B = (a) + (b) + (c) is checked against Pinocchio's actual monodromy error at the
    reference's orbit (SAFETY × B: the derivation's rule), and the located values must agree
    within SAFETY |y|ᵀB|x| / (|yᴴx| |s|) plus each engine's precision (the bisection's
    bracket, at most ``locate_tol``).  Sharper, each engine's crossing refined from its own
    multiplier at its located point, q + (|μ| - 1)/|s| (the slope's change across the
    bracket, from three branch points, bounds the refinement's error), must agree within the
    multiplier bound alone.
    """
    sc, settings, ref, pin = blue
    branch, ns_r = _ns(ref)
    _, ns_e = _ns(pin)
    # Pinocchio's continuation measured its maps' noise first and ran at what it allows
    noise = pin.settings["noise"]
    assert noise is not None and ref.settings["noise"] is None
    orbit = studies.noise_settings(settings.orbit, noise)
    assert pin.settings["orbit"] == dataclasses.asdict(orbit)
    eps, rtol = orbit.tangent_eps, orbit.rtol
    assert pin.settings["tangent"] == {"method": "perturbation", "eps": eps, "scheme": "central"}
    assert ref.settings["tangent"] == {"method": "variational"}
    params = sc.params.replace(q1=ns_r.value)
    x = np.asarray(ns_r.state, float)
    R, E = studies.PeriodMaps(sc, "reference"), studies.PeriodMaps(sc, "pinocchio")
    M = studies.period_map(params, x, 1, orbit, maps=R).monodromy
    # (a) and the derivatives of (c): the reference's exact monodromy at x ± h e_j
    h = 1e-3
    d1, d2 = np.zeros((6, 6, 6)), np.zeros((6, 6))
    for j in range(6):
        e = h * np.eye(6)[j]
        plus = studies.period_map(params, x + e, 1, orbit, maps=R)
        minus = studies.period_map(params, x - e, 1, orbit, maps=R)
        assert plus.n_impacts == minus.n_impacts == 4     # one impact sequence: P is smooth there
        d1[j] = (plus.monodromy - minus.monodromy) / (2 * h)
        d2[:, j] = (plus.monodromy[:, j] - 2 * M[:, j] + minus.monodromy[:, j]) / h**2
    truncation = eps**2 / 6 * np.abs(d2)
    # (b): each engine's period-map error at its tolerance, by the tolerance law
    finer = studies.OrbitSettings(rtol=rtol / 10)

    def error(maps):
        p = [studies.period_map(params, x, 1, s, variational=False, maps=maps).x_end
             for s in (orbit, finer)]
        return 10 / 9 * np.abs(p[0] - p[1]).max()

    delta_e, delta_r = error(E), error(R)
    integrator = np.full((6, 6), delta_e / eps)
    # (c): the orbit's shift
    shift = np.abs(np.linalg.inv(np.eye(6) - M)).sum(axis=1).max() * (delta_e + delta_r)
    moved = np.abs(d1).sum(axis=0) * shift
    bound = truncation + integrator + moved
    # the monodromy Pinocchio's perturbation tangent gives at the reference's orbit
    M_e = studies.period_map(params, x, 1, orbit, maps=E).monodromy
    print(f"monodromy error {np.abs(M_e - M).max():.3g} (bound: truncation {truncation.max():.3g}, "
          f"integrator {delta_e / eps:.3g}, orbit {moved.max():.3g})")
    assert np.all(np.abs(M_e - M) <= SAFETY * bound)
    # the multiplier's bound
    w, vl, vr = scipy.linalg.eig(M, left=True, right=True)
    i = int(np.argmin(np.abs(w - _critical(w))))
    y, v = vl[:, i], vr[:, i]
    dmu = np.abs(y) @ bound @ np.abs(v) / abs(np.conj(y) @ v)
    # the slope of |μ| (its largest modulus is the pair's) at the crossing, and its change
    pts = sorted(branch.points, key=lambda p: abs(p.value - ns_r.value))[:4]
    secants = [abs(max(abs(complex(m)) for m in p.multipliers) - 1.0) / abs(p.value - ns_r.value)
               for p in pts]
    slope = min(secants)
    tol = SAFETY * dmu / slope
    print(f"NS: reference {ns_r.value:.10f} (± {ns_r.precision:.1g}), pinocchio {ns_e.value:.10f} "
          f"(± {ns_e.precision:.1g}), |μ| bound {dmu:.3g}, slope {slope:.3g}, tolerance "
          f"{tol + ns_r.precision + ns_e.precision:.3g}")
    assert abs(ns_e.value - ns_r.value) <= tol + ns_r.precision + ns_e.precision
    # refined: the crossing from each engine's own multiplier at its located point
    bend = (max(secants) - min(secants)) / slope * max(ns_r.precision, ns_e.precision)
    refined = {k: f.value + (abs(f.critical) - 1.0) / slope for k, f in (("r", ns_r), ("e", ns_e))}
    print(f"refined crossings: reference {refined['r']:.12f}, pinocchio {refined['e']:.12f}, "
          f"tolerance {tol + 2 * bend:.3g}")
    assert abs(refined["e"] - refined["r"]) <= tol + 2 * bend
    # the same branch: stable above the point, unstable below, 4 impacts per period on both
    for res in (ref, pin):
        (b,) = res.branches
        assert all(p.impacts_per_period == 4 for p in b.points)
        assert all(p.stable == (p.value > ns_r.value) for p in b.points)




@pytest.mark.parametrize("argv,names", [
    (["--engine", "nosuch"], "--engine"),
    (["--engine", "pinocchio", "--option", "nosuch=1"], "nosuch"),
    (["--engine", "pinocchio", "--option", "integrator=euler"], "integrator"),
    (["--option", "rtol=1e-300"], "rtol"),
    (["--tangent-eps", "1e-5"], "--tangent-eps"),
    (["--tangent-eps", "-1"], "--tangent-eps"),
])
def test_engine_flags_are_checked_before_any_work(argv, names):
    code, _, err = run_cli(["continuation", "paper-q07885-blue", "--range", "0.7880:0.7885", *argv])
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and names in lines[0], err


def test_json_names_the_engine_and_its_tangent():
    code, out, _ = run_cli(["continuation", "paper-q07885-table1-6d", "--range", "0.7883:0.7885",
                         "--transient", "0", "--step", "1e-4", "--engine", "reference",
                         "--option", "rtol=1e-12", "--json"])
    assert code == 0
    d = json.loads(out)
    assert d["engine"] == "reference" and d["options"] == {"rtol": 1e-12}
    assert d["settings"]["tangent"] == {"method": "variational"}
    assert d["settings"]["integrator"] == "dopri5, rtol 1e-12, atol 1e-13"
    assert d["settings"]["noise"] is None    # a variational tangent: no noise probe
    assert [b["kind"] for b in d["branches"][0]["bifurcations"]] == ["fold"]
