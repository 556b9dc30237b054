"""The PyBullet engines: the model (probe) against the reference at round-off, the engine
protocol (simulate, advance, flow, tangent, statuses, option errors), smooth flight and impact
times against the reference at PyBullet's order, the corrected variant's resting contact, and
the defaults' restitution finding.

Where the tolerances come from:

* probe: every quantity is a short, well-conditioned computation in PyBullet and in the
  reference model, so they agree to round-off: 1e-12 relative, the crosscheck's default
  (``mbxval.comparisons.analysis.crosscheck.TOLERANCES``; measured <= 3e-15);
* orders: PyBullet's step is semi-implicit Euler (velocities, then positions with the new
  velocities), first order; a fitted order matches when 1 lies in its 95% interval or, where
  the interval excludes it, when the local orders approach 1 monotonically as Δt shrinks (an
  O(Δt²) term bending the line) -- the work-precision study's criterion
  (``comparisons/studies/_workprecision_fits._verdict``), applied to the same kind of fit;
* restarts at step boundaries repeat the same arithmetic: round-off (1e-12);
* the resting contact's impulse: over the common part of two phases whose motion differs mainly
  by a shift of their start and end, the wall's impulse ∫ λ dt can move by at most the share
  the shifts cover, 2 (|Δs| + |Δe|) max λ / ∫ λ.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.pybullet

ROOT = Path(__file__).resolve().parents[2]
PROBE_TOL = 1e-12


@pytest.fixture(scope="module")
def scenarios():
    from mbxval.reference import load_scenario
    return {n: load_scenario(n) for n in ("smooth", "paper-q07885-blue", "unequal-rods", "unequal-rods-collapse")}


def _truth(sc, t_end, **kw):
    from mbxval.engines import make_engine
    return make_engine("reference", sc, integrator="dopri5", rtol=1e-13, atol=1e-14).simulate(t_end=t_end, **kw)


def _order_matches(xs, ys) -> tuple[bool, dict]:
    """The work-precision study's verdict on a fitted order against theory 1 (module docstring)."""
    from mbxval.comparisons.studies.workprecision.fits import _verdict, fit_order
    pts = sorted(zip(xs, ys))
    fit = fit_order([p[0] for p in pts], [p[1] for p in pts])
    fit.update(axis="time_step", local_orders=[math.log(b[1] / a[1]) / math.log(b[0] / a[0])
                                               for a, b in zip(pts[:-1], pts[1:])])
    v = _verdict(fit, 1.0)
    ok = bool(v["matches"]) or (v["explanation"] or "").startswith("pre-asymptotic")
    return ok, {**fit, **v}


# -- registry, options ---------------------------------------------------------------------

def test_registered_with_capabilities():
    from mbxval.engines import ENGINES, get_engine, probe_families
    assert ENGINES["pybullet"] == "mbxval.engines.pybullet:PyBulletEngine"
    assert ENGINES["pybullet-corrected"] == "mbxval.engines.pybullet:PyBulletCorrectedEngine"
    assert probe_families()["pybullet"] is get_engine("pybullet")
    for name in ("pybullet", "pybullet-corrected"):
        d = get_engine(name).describe()
        assert not d["version"].startswith("unavailable"), d["version"]
        caps = d["capabilities"]
        assert caps["contact"] == ["soft", "velocity-lcp"] and caps["integrators"] == ["semi-implicit-euler"]
        assert caps["spectra"] == ["perturbation"] and caps["restart"] and not caps["persistent_contact"]


@pytest.mark.parametrize("options, match", [
    ({"contact_erp": -1.0}, "pybullet: option contact_erp: must be non-negative"),
    ({"time_step": 0.0}, "pybullet: option time_step: must be positive"),
    ({"solver_iterations": 0}, "pybullet: option solver_iterations: expected an integer >= 1"),
    ({"predictive_contacts": "yes"}, "pybullet: option predictive_contacts: expected true or false"),
    ({"integrator": "rk4"}, "pybullet: option integrator: expected one of semi-implicit-euler"),
    ({"stiffness": 1e6}, "pybullet: option stiffness: unknown"),
])
def test_bad_options_name_the_option(scenarios, options, match):
    from mbxval.engines import make_engine
    from mbxval.engines.plumbing import EngineOptionError
    with pytest.raises(EngineOptionError, match=match):
        make_engine("pybullet", scenarios["smooth"], **options)


def test_bad_option_on_the_command_line_is_exit_2(capsys):
    from mbxval.comparisons.cli import main
    assert main(["simulate", "smooth", "--engine", "pybullet-corrected", "--option", "contact_slop=-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pybullet-corrected: option contact_slop: must be non-negative" in err[0]


def test_json_output_is_clean_of_pybullet_messages():
    """PyBullet prints from C (URDF warnings to stdout, its build time to stderr at import):
    the engine silences them, so `--json` stdout parses."""
    out = subprocess.run([sys.executable, "-m", "mbxval.comparisons.cli", "simulate", "unequal-rods", "--engine",
                          "pybullet-corrected", "--t-end", "0.5", "--dt-out", "0", "--json", "--quiet"],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["engine"] == "pybullet-corrected" and d["status"] == "SUCCESS"
    assert "build time" not in out.stderr


# -- the model -------------------------------------------------------------------------------

def test_urdf_is_built_from_the_physical_parameters(scenarios):
    from mbxval.engines import make_engine
    sc = scenarios["unequal-rods"]
    ph = sc.physical
    eng = make_engine("pybullet", sc)
    ch = eng.chain
    p, c = ch.p, ch.client
    for i in range(3):
        info = p.getDynamicsInfo(ch.body, i, physicsClientId=c)
        assert info[0] == ph.mass[i] and info[2][2] == ph.inertia[i]
        assert info[3] == (0.0, -ph.com[i], 0.0)  # the centre of mass in the link frame
        assert info[1] == 0.0 and info[5] == 1.0  # friction off, restitution 1 (times the wall's e)
    np.testing.assert_array_equal(ch.joint_damping(), ph.joint_damping)
    assert p.getDynamicsInfo(ch.wall, -1, physicsClientId=c)[5] == ph.restitution
    eng.close()
    assert not p.isConnected(c)


def _reference_terms(x, t, p):
    from mbxval.reference import model
    md = model()
    M, B, C, D, F = (np.array(a) for a in md.terms(x, t, p))
    w = x[3:]
    pts, jac = (np.array(a) for a in md.points(x, p))
    h, hdot, grad = (np.array(a) for a in md.gaps(x, p))
    return {"mass_matrix": M, "bias_forces": B @ w**2 + D.ravel(), "gravity": D.ravel(), "velocity_terms": B @ w**2,
            "generalized_forces": (F - B @ w[:, None] ** 2 - C @ w[:, None] - D).ravel(),
            "accelerations": np.array(md.rhs(x, t, p)).ravel()[3:], "points": pts.reshape(3, 2),
            "point_jacobians": jac.reshape(3, 2, 3), "gaps": h.ravel(), "gap_gradients": grad,
            "gap_rates": hdot.ravel()}


@pytest.mark.parametrize("rods", ["identical", "unequal"])
def test_probe_matches_reference_model(rods, scenarios):
    from mbxval.engines import PROBE_QUANTITIES, model_probes
    from mbxval.reference import paper_parameters, realize, to_nondim
    ph = realize(paper_parameters()) if rods == "identical" else scenarios["unequal-rods"].physical
    p = to_nondim(ph).vector()
    (probe,) = model_probes("pybullet", ph)
    assert set(probe.quantities) <= set(PROBE_QUANTITIES) and "accelerations" in probe.quantities
    rng = np.random.default_rng(21 if rods == "identical" else 22)
    worst = dict.fromkeys(probe.quantities, 0.0)
    for _ in range(20):
        x = np.r_[rng.uniform(-np.pi, np.pi, 3), rng.normal(0.0, 2.0, 3)]
        t = float(rng.uniform(0.0, 20.0))
        ref = _reference_terms(x, t, p)
        for q in probe.quantities:
            got = probe.evaluate(q, x, t)
            assert got.shape == ref[q].shape, q
            worst[q] = max(worst[q], float(np.linalg.norm(got - ref[q]) / np.linalg.norm(ref[q])))
    bad = {q: v for q, v in worst.items() if not v <= PROBE_TOL}
    assert not bad, f"pybullet probe vs reference model ({rods} rods): {bad}"


# -- smooth flight ------------------------------------------------------------------------------

def test_smooth_flight_is_first_order(scenarios):
    """No wall: both engines step alike (their settings are contact settings), and the final-state
    error over 5 time units is first order in Δt (measured 0.99 Δt)."""
    from mbxval.engines import make_engine
    sc = scenarios["smooth"]
    ref = _truth(sc, 5.0, dt_out=0.0)
    dts = (4e-3, 2e-3, 1e-3, 5e-4)
    runs = [make_engine("pybullet", sc, time_step=dt).simulate(t_end=5.0, dt_out=0.0) for dt in dts]
    errs = [float(np.abs(r.x_final - ref.x_final).max()) for r in runs]
    ok, fit = _order_matches(dts, errs)
    assert ok, (errs, fit)
    same = make_engine("pybullet-corrected", sc, time_step=dts[0]).simulate(t_end=5.0, dt_out=0.0)
    np.testing.assert_array_equal(same.x_final, runs[0].x_final)


# -- impacts ---------------------------------------------------------------------------------------

def test_corrected_impact_times_are_first_order(scenarios):
    """pybullet-corrected on the blue orbit (e = 1): the first impact (after free flight) and the
    largest error of the first four (through three contacts) are first order in Δt; the
    effective restitution is e + O(Δt)."""
    from mbxval.engines import make_engine
    sc = scenarios["paper-q07885-blue"]
    ref = _truth(sc, 12.0, dt_out=0.0)
    assert len(ref.impacts) == 4
    dts = (4e-3, 2e-3, 1e-3, 5e-4)
    first, four = [], []
    for dt in dts:
        res = make_engine("pybullet-corrected", sc, time_step=dt).simulate(t_end=12.0, dt_out=0.0)
        assert res.status.ok and len(res.impacts) == 4 and not res.contacts
        assert [i.constraint for i in res.impacts] == [i.constraint for i in ref.impacts]
        d = [abs(a.t - b.t) for a, b in zip(res.impacts, ref.impacts)]
        first.append(d[0])
        four.append(max(d))
    for errs in (first, four):
        ok, fit = _order_matches(dts, errs)
        assert ok, (errs, fit)
    e = np.array(res.stats["restitution"])
    assert np.all(np.abs(e - 1.0) < 0.05), e  # e + O(Δt): 1 ± 0.016 at Δt = 2e-3 (measured)


def test_defaults_wall_is_nearly_plastic(scenarios):
    """pybullet at PyBullet's defaults, blue orbit (e = 1), Δt = 1e-3 (τ step 3.1e-4 s, the tip's
    v Δτ = 1.1e-3 m): predictive contacts act within the breaking threshold (PyBullet reported
    them at 7.2e-3 m), far beyond (1 + e) v Δτ, so the predictive target e v - d/Δτ repeats until
    the rebound is at most e |a| Δτ (finding P1, reports/engine-findings.md): the first impact's
    rebound is lost (e_eff below e/2) and the tip comes to rest on the wall."""
    from mbxval.engines import make_engine
    sc = scenarios["paper-q07885-blue"]
    res = make_engine("pybullet", sc, time_step=1e-3).simulate(t_end=6.0, dt_out=0.0)
    assert res.status.ok
    assert res.stats["restitution"][0] < 0.5, res.stats["restitution"]
    assert any(c.constraint == 3 for c in res.contacts)  # the reference has none: the tip bounces


def test_contact_slop_takes_restitution_on_shallow_penetrations(scenarios):
    """Finding P3 of reports/engine-findings.md (no stand-alone reproducer: it needs a slow
    impact whose penetration falls below the slop): PyBullet adds its contact slop (1e-5 m) to
    the contact distance, so a penetration shallower than the slop gets the predictive target
    e v - (slop - p)/Δτ.  unequal-rods-collapse (e = 0.9), Δt = 2.5e-4 (τ step 7.2e-5 s), the
    first 4.2 time units: with the slop an impact whose penetration p falls below it loses
    (slop - p)/(v Δτ) of its rebound, up to slop/(v Δτ) ~ 0.05 to 0.5 at these impacts' v Δτ
    (2e-5 to 2e-4 m); without it every impact restitutes e (1 + Δt a/ḣ) (the first-order term:
    the impulse acts on v* = v + Δτ a), 2e-3 at most here.  The threshold 0.01 on |e_eff - e|
    (and 0.05 below e for the slop's loss) lies between the two."""
    from mbxval.engines import make_engine
    sc = scenarios["unequal-rods-collapse"]
    t_end = sc.t0 + 4.2
    runs = {slop: make_engine("pybullet-corrected", sc, time_step=2.5e-4, **kw).run(sc.x0, sc.t0, [t_end], t_end)
            for slop, kw in (("none", {}), ("pybullet", {"contact_slop": 1e-5 / sc.physical.length[0]}))}
    clean = [e for e in runs["none"].stats["restitution"] if math.isfinite(e)]
    assert all(abs(e - 0.9) < 0.01 for e in clean), clean
    slopped = [e for e in runs["pybullet"].stats["restitution"] if math.isfinite(e)]
    assert min(slopped) < 0.9 - 0.05, (
        f"contact slop no longer takes restitution ({slopped}): update finding P3 of reports/engine-findings.md")


def test_corrected_resting_contact_is_one_phase(scenarios):
    """unequal-rods-collapse (e = 0.9): the reference rests on the tip over [6.075, 8.280].
    pybullet-corrected's resting point rattles (threshold 0); merged, it is one contact phase
    of constraint 3 overlapping the reference's, with normal-force samples whose impulse over the
    common part is the reference's within the share its start and end shifts can move (module
    docstring).  Measured (not asserted: the collapse's ~120 impacts amplify e_eff - e into the
    phase's start): start +0.03 to +0.16, end within 0.09, impulse within 2.8e-3 at Δt 2e-3 to
    2.5e-4."""
    from mbxval.engines import make_engine
    sc = scenarios["unequal-rods-collapse"]
    t_end = sc.t0 + 9.0
    ref = make_engine("reference", sc, integrator="dopri5", rtol=1e-13, atol=1e-14).run(
        sc.x0, sc.t0, np.arange(sc.t0, t_end, 0.005), t_end)
    (rp,) = ref.contacts
    res = make_engine("pybullet-corrected", sc, time_step=5e-4).run(sc.x0, sc.t0, [t_end], t_end)
    assert res.status.ok
    (phase,) = [c for c in res.contacts if c.constraint == 3 and c.t_end > rp.t_start]
    lo, hi = max(phase.t_start, rp.t_start), min(phase.t_end, rp.t_end)
    assert hi > lo
    ft, f = np.array(rp.force_t), np.array(rp.force)
    sel = (ft >= lo) & (ft <= hi)
    ia = np.trapezoid(f[sel], ft[sel])
    pt, pf = np.array(phase.force_t), np.array(phase.force)
    assert pf.min() >= 0.0 and pf.max() > 0.0
    ps = (pt >= lo) & (pt <= hi)
    ib = np.trapezoid(pf[ps], pt[ps])
    shift = abs(phase.t_start - rp.t_start) + abs(phase.t_end - rp.t_end)
    assert abs(ib - ia) / ia <= 2 * shift * f.max() / np.trapezoid(f, ft), (ia, ib, shift)


# -- the protocol: restarts, flows, tangents, statuses ------------------------------------------------

def test_advance_restarts_on_the_step_grid_reproduce_one_run(scenarios):
    """Split at multiples of Δt (through the first impacts) the run is the same arithmetic."""
    from mbxval.engines import make_engine
    sc = scenarios["unequal-rods"]
    eng = make_engine("pybullet-corrected", sc, time_step=1e-3)
    full = eng.simulate(t_end=2.0, dt_out=0.0)
    assert len(full.impacts) >= 2
    x = eng.advance(sc.x0, 0.0, 0.6)
    x = eng.advance(x, 0.6, 1.1)
    x = eng.advance(x, 1.1, 2.0)
    assert np.abs(x - full.x_final).max() < 1e-12
    flow = eng.flow()
    spans = [flow.advance(t1) for t1 in (0.6, 1.1, 2.0)]
    assert np.abs(flow.x - full.x_final).max() < 1e-12
    assert sum(len(s.impacts) for s in spans) == len(full.impacts)


def test_perturbation_tangent_converges_to_the_variational_map(scenarios):
    """The perturbation tangent (central differences of restarts) over half a unit of the smooth
    scenario is the tangent map of PyBullet's first-order scheme: its error against the
    reference's variational map halves with Δt (eps = 1e-6: truncation ~eps², noise ~1e-10,
    both far below the scheme's O(Δt)); local order 1 ± 0.1."""
    from mbxval.engines import make_engine
    sc = scenarios["smooth"]
    x0 = np.array(sc.x0, float)
    ref = make_engine("reference", sc, integrator="dopri5", rtol=1e-13, atol=1e-14).tangent(
        x0, 0.0, method="variational").advance(0.5, np.eye(6)).phi
    errs = []
    for dt in (1e-3, 5e-4):
        eng = make_engine("pybullet-corrected", sc, time_step=dt)
        tan = eng.tangent(x0, 0.0, eps=1e-6, scheme="central")
        assert tan.method == "perturbation"
        errs.append(float(np.abs(tan.advance(0.5, np.eye(6)).phi - ref).max() / np.abs(ref).max()))
    assert abs(math.log2(errs[0] / errs[1]) - 1.0) < 0.1, errs


def test_wall_clock_limit_stops_with_a_message(scenarios):
    from mbxval.engines import make_engine
    from mbxval.reference import Status
    res = make_engine("pybullet-corrected", scenarios["unequal-rods"], wall_clock_limit=0.05,
                      time_step=1e-4).simulate(t_end=50.0)
    assert res.status is Status.TIME_LIMIT
    assert res.message.startswith("pybullet-corrected: wall-clock limit of 0.05 s reached at t = ")
    assert res.t_final < 50.0


def test_accumulating_impacts_stop_with_a_named_status(scenarios):
    """The collapse's impacts come ever faster and slower: the rattle guard and the events limit
    of the common options stop the run with their statuses."""
    from mbxval.engines import make_engine
    from mbxval.reference import Status
    sc = scenarios["unequal-rods-collapse"]
    t_end = sc.t0 + 7.0
    res = make_engine("pybullet-corrected", sc, time_step=1e-3, max_rattle_impacts=3).run(sc.x0, sc.t0, [t_end], t_end)
    assert res.status is Status.IMPACT_ACCUMULATION and "constraint 3" in res.message
    res = make_engine("pybullet-corrected", sc, time_step=1e-3, steps_per_period=4,
                      max_events_per_step=2).run(sc.x0, sc.t0, [t_end], t_end)
    assert res.status is Status.MAX_EVENTS and res.message.startswith("pybullet-corrected: more than 2 contacts")


def test_deep_initial_state_is_refused(scenarios):
    from mbxval.engines import make_engine
    from mbxval.reference import SimulationError
    with pytest.raises(SimulationError, match="deep in the wall: h3"):
        make_engine("pybullet", scenarios["paper-q07885-blue"]).simulate(x0=[0.0] * 6, t_end=0.1)
