"""The MuJoCo engine against the reference model and the rigid reference engine.

Stated tolerances and where they come from:

* model probe (MuJoCo's CRBA, RNE, passive and actuator forces, site kinematics of the
  MJCF built from the physical parameters) against the reference model at random
  states, identical and unequal rods: 1e-12 relative (measured <= 1e-14: round-off);
* smooth scenario: MuJoCo's RK4 on the reference's own step is the same classical
  RK4 (the forcing is evaluated at each stage's time by the control callback), so
  the two agree to round-off accumulation: 1e-10 over t = 10 (measured 4e-13); the
  convergence orders fitted over a factor 4 in the timestep: RK4 4 ± 0.2 (measured
  4.04 on N = 200..800 steps per period), the first-order integrators (Euler,
  implicit, implicitfast, and RK4 with the zero-order-hold forcing) 1 ± 0.05
  (measured 1.000-1.001);
* first impact time (before any contact: free flight only) within 1e-6 of the rigid
  reference (the issue's bound; measured ~1e-13 with RK4 at h = 5e-4);
* restitution: MuJoCo's measured -ḣ⁺/ḣ⁻ approaches e linearly in the contact
  duration T (law measured: e_eff = e + c T, c = 1.07 on the red orbit, 0.30 on the
  unequal rods): halving T halves e_eff - e (ratio 0.5 ± 0.1), and the Richardson
  limit 2 e(T/2) - e(T) is e within 1e-3 for the no-tension rule, while the textbook
  'linear' rule converges to its own no-tension prediction (0.808 for e = 0.8) within
  1e-3;
* a point resting on the wall: MuJoCo's normal force (units of M1/l1) equals the
  reference's constraint multiplier at static equilibrium to 1e-8.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mbxval.comparisons.analysis.calibration import fit_order as _fit_order
from mbxval.engines import make_engine, model_probes
from mbxval.engines.reference import CONVERGED
from mbxval.reference import load_scenario, model, paper_parameters, realize
from mbxval.reference.params import to_nondim
from mbxval.reference.results import Status

pytestmark = pytest.mark.mujoco

PROBE_TOL = 1e-12
FIRST_IMPACT_TOL = 1e-6


def rigid(sc):
    """The converged reference (the yardstick, DOPRI5 at rtol 1e-13: accurate to ~1e-13 here)."""
    return make_engine("reference", sc, **CONVERGED)


def fit_order(hs, errs) -> float:
    return _fit_order(hs, errs)["order"]


# ------------------------------------------------------------------------------ the model --

def _reference_terms(md, x, t, p):
    M, B, C, D, F = (np.array(a) for a in md.terms(x, t, p))
    w = x[3:]
    pts, jac = (np.array(a) for a in md.points(x, p))
    h, hdot, grad = (np.array(a) for a in md.gaps(x, p))
    return {"mass_matrix": M, "bias_forces": B @ w**2 + D.ravel(), "gravity": D.ravel(),
            "velocity_terms": B @ w**2, "generalized_forces": (F - B @ w[:, None] ** 2 - C @ w[:, None] - D).ravel(),
            "accelerations": np.array(md.rhs(x, t, p)).ravel()[3:], "points": pts.reshape(3, 2),
            "point_jacobians": jac.reshape(3, 2, 3), "gaps": h.ravel(), "gap_gradients": grad,
            "gap_rates": hdot.ravel()}


@pytest.mark.parametrize("rods", ["identical", "unequal"])
def test_probe_matches_reference_model(rods):
    ph = realize(paper_parameters()) if rods == "identical" else load_scenario("unequal-rods").physical
    p = to_nondim(ph).vector()
    md = model()
    (probe,) = model_probes("mujoco", ph)
    rng = np.random.default_rng(11 if rods == "identical" else 12)
    worst = {}
    for _ in range(40):
        x = np.r_[rng.uniform(-np.pi, np.pi, 3), rng.normal(0.0, 2.0, 3)]
        t = float(rng.uniform(0.0, 20.0))
        for q, ref in _reference_terms(md, x, t, p).items():
            got = probe.evaluate(q, x, t)
            assert got.shape == ref.shape, q
            rel = np.linalg.norm(got - ref) / np.linalg.norm(ref)
            worst[q] = max(worst.get(q, 0.0), rel)
    assert set(worst) == set(probe.quantities)
    bad = {q: v for q, v in worst.items() if not v <= PROBE_TOL}
    assert not bad, f"mujoco probe vs reference model ({rods} rods): {bad}"


def test_mjcf_is_built_from_the_physical_parameters():
    sc = load_scenario("unequal-rods")
    eng = make_engine("mujoco", sc)
    m, ph = eng.chain.model, sc.physical
    np.testing.assert_array_equal(m.body_mass[1:], ph.mass)
    np.testing.assert_array_equal(m.body_inertia[1:, 2], ph.inertia)
    np.testing.assert_array_equal(-m.body_ipos[1:, 1], ph.com)
    np.testing.assert_array_equal(m.dof_damping, ph.joint_damping)
    assert m.actuator_gear[0, 0] == ph.forcing_amplitude
    np.testing.assert_allclose(m.opt.gravity, [0.0, -ph.gravity, 0.0])
    # the wall's contact parameters: the direct solref of the mapped spring-damper, flat impedance
    wall = m.geom("wall")
    assert wall.solref[0] < 0 and wall.solref[1] < 0 and wall.solimp[0] == wall.solimp[1] == 0.9999
    assert (m.geom("O4").contype, m.geom("O4").conaffinity, m.geom("wall").contype) == (1, 0, 0)


# ------------------------------------------------------------------------ smooth motion --

def test_rk4_is_the_reference_rk4_on_the_same_step():
    sc = load_scenario("smooth")
    ref = make_engine("reference", sc).simulate(t_end=10.0, dt_out=0.5)
    res = make_engine("mujoco", sc).simulate(t_end=10.0, dt_out=0.5)
    assert res.status is Status.SUCCESS
    np.testing.assert_allclose(res.t, ref.t, rtol=0, atol=1e-12)
    assert np.abs(res.x - ref.x).max() < 1e-10


@pytest.mark.parametrize("integrator, forcing, steps, order, margin", [
    ("rk4", "native", (200, 400, 800), 4.0, 0.2),
    ("euler", "native", (1000, 2000, 4000), 1.0, 0.05),
    ("implicit", "native", (1000, 2000, 4000), 1.0, 0.05),
    ("implicitfast", "native", (1000, 2000, 4000), 1.0, 0.05),
    ("rk4", "hold", (1000, 2000, 4000), 1.0, 0.05),  # a load held over each step: first order
])
def test_convergence_order_on_the_smooth_scenario(integrator, forcing, steps, order, margin):
    sc = load_scenario("smooth")
    ref = rigid(sc).simulate(t_end=5.0, dt_out=0.5)
    hs, errs = [], []
    for n in steps:
        eng = make_engine("mujoco", sc, integrator=integrator, forcing=forcing, steps_per_period=n)
        res = eng.simulate(t_end=5.0, dt_out=0.5)
        hs.append(eng.timestep)
        errs.append(np.abs(res.x - ref.x).max())
    assert errs[-1] < errs[0]
    p = fit_order(hs, errs)
    assert abs(p - order) <= margin, f"{integrator}/{forcing}: order {p:.3f}, errors {errs}"


def test_python_forcing_callback_is_the_native_one():
    sc = load_scenario("smooth")
    a = make_engine("mujoco", sc, forcing="native").simulate(t_end=3.0, dt_out=0.5)
    b = make_engine("mujoco", sc, forcing="python").simulate(t_end=3.0, dt_out=0.5)
    assert np.abs(a.x - b.x).max() < 1e-13


# --------------------------------------------------------------------------------- impacts --

@pytest.mark.parametrize("name", ["impacting-periodic", "unequal-rods"])
def test_first_impact_time_matches_the_rigid_reference(name):
    sc = load_scenario(name)
    first = rigid(sc).simulate(t_end=sc.t0 + 5.0, dt_out=0.0).impacts[0]
    eng = make_engine("mujoco", sc, contact_time=1e-2)  # 20 steps per contact: h = 5e-4
    res = eng.simulate(t_end=first.t + 5 * eng.contact_time, dt_out=0.0)
    assert res.status is Status.SUCCESS and res.impacts
    imp = res.impacts[0]
    assert imp.constraint == first.constraint
    assert abs(imp.t - first.t) < FIRST_IMPACT_TOL
    # before the contact MuJoCo and the reference integrate the same free flight
    np.testing.assert_allclose(imp.dpsi_minus, first.dpsi_minus, atol=1e-9)
    # the contact lasts its nominal duration (to O(T): loads during the contact)
    assert abs(res.stats["contact_durations"][0] / eng.contact_time - 1.0) < 0.05


def _restitution(sc, x0, t0, t1, T, rule):
    eng = make_engine("mujoco", sc, contact_time=T, steps_per_contact=640, restitution_rule=rule)
    res = eng.simulate(x0=x0, t0=t0, t_end=t1 + 4 * T, dt_out=0.0)
    return res.stats["restitution"][0]


@pytest.mark.parametrize("name", ["impacting-periodic", "unequal-rods"])
def test_effective_restitution_approaches_e_linearly_in_the_contact_time(name):
    from mbxval.engines.mujoco.contact import damping_ratio_for, restitution_of
    sc = load_scenario(name)
    rg = rigid(sc)
    t1 = rg.simulate(t_end=sc.t0 + 5.0, dt_out=0.0).impacts[0].t
    t0 = t1 - 0.05  # restart from the rigid state shortly before the first impact (free flight)
    x0 = rg.simulate(t_end=t0, dt_out=0.0).x_final
    e = sc.physical.restitution
    Ts = (2e-2, 1e-2, 5e-3)
    eff = [_restitution(sc, x0, t0, t1, T, "no-tension") for T in Ts]
    dev = np.abs(np.array(eff) - e)
    for a, b in zip(dev[:-1], dev[1:]):
        assert abs(b / a - 0.5) < 0.1, f"e_eff {eff}: not first order in T"
    assert abs(2 * eff[-1] - eff[-2] - e) < 1e-3, f"e_eff {eff} does not extrapolate to e = {e}"
    if e < 1.0:  # the textbook rule: its limit is the no-tension law's prediction, not e
        lin = [_restitution(sc, x0, t0, t1, T, "linear") for T in Ts[1:]]
        predicted = restitution_of(damping_ratio_for(e, "linear"), "no-tension")
        assert abs(predicted - e) > 5e-3
        assert abs(2 * lin[-1] - lin[-2] - predicted) < 1e-3, f"linear rule: {lin} vs {predicted}"


def test_contact_laws_are_consistent():
    from mbxval.engines.mujoco.contact import damping_ratio_for, duration_factor, from_solref, restitution_of, soft_wall
    for e in (1.0, 0.95, 0.8, 0.5, 0.2):
        for rule in ("no-tension", "linear"):
            assert abs(restitution_of(damping_ratio_for(e, rule), rule) - e) < 1e-12
    # no tension: the damping ratio -> 1 returns exp(-2); the linear rule reaches any e
    assert restitution_of(1.0 - 1e-12) == pytest.approx(math.exp(-2.0), rel=1e-5)
    with pytest.raises(ValueError, match="restitution"):
        damping_ratio_for(0.1)
    assert damping_ratio_for(0.1, "linear") < 1.0
    assert duration_factor(0.0) == pytest.approx(math.pi)
    w = soft_wall(0.8, 0.01)
    back = from_solref(w.solref, w.solimp)
    assert back.zeta == pytest.approx(w.zeta, rel=1e-12) and back.duration == pytest.approx(0.01, rel=1e-12)
    # the standard format (timeconst, dampratio) is the same spring-damper
    std = from_solref((1.0 / (w.omega_n * w.zeta), w.zeta), w.solimp)
    assert std.omega_n == pytest.approx(w.omega_n, rel=1e-12) and std.zeta == pytest.approx(w.zeta, rel=1e-12)


def _resting_scenario(psi3):
    nd = paper_parameters(q1=0.0, e=0.5, eta=2.5)
    return load_scenario({"name": "resting", "nondimensional": nd.as_dict(),
                          "initial": {"psi": [0.0, 0.0, psi3], "dpsi": [0.0, 0.0, 0.0]},
                          "run": {"t_end": 4.0, "dt_out": 0.5}})


def test_resting_tip_is_a_contact_phase_with_the_reference_force():
    # rods 1, 2 hanging, rod 3 at 60 degrees with its tip on the wall at eta = 2.5: a static
    # equilibrium in which the wall carries the tip; the normal force is the constraint multiplier
    sc = _resting_scenario(math.pi / 3)
    res = make_engine("mujoco", sc, contact_time=1e-2).simulate()
    assert res.status is Status.SUCCESS and not res.impacts
    (phase,) = res.contacts
    assert (phase.constraint, phase.t_start, phase.t_end) == (3, sc.t0, res.t_final)
    p = sc.params.vector()
    lam = float(np.array(model().contact_rhs[2](res.x_final, res.t_final, p)[1]).ravel()[0])
    assert lam > 0 and abs(phase.force[-1] / lam - 1.0) < 1e-8


def test_collapse_ends_in_a_contact_phase():
    # the tip released above the wall bounces (e = 0.5), the bounces collapse, the tip rests
    sc = _resting_scenario(math.pi / 3 + 0.05)
    ref = make_engine("reference", sc).simulate()
    eng = make_engine("mujoco", sc, contact_time=1e-2, steps_per_contact=40)
    res = eng.simulate()
    assert res.status is Status.SUCCESS
    (rp,), (mp,) = ref.contacts, res.contacts
    assert mp.constraint == rp.constraint == 3 and mp.t_end == res.t_final
    assert abs(mp.t_start - rp.t_start) < 10 * eng.contact_time  # a few bounces, each O(T) off
    assert abs(res.impacts[0].t - ref.impacts[0].t) < FIRST_IMPACT_TOL
    assert min(mp.force) > 0.0 and len(mp.force) > 1000


# ------------------------------------------------------------------------- restart, flows --

def test_flow_in_spans_is_one_run_and_advance_restarts():
    sc = load_scenario("impacting-periodic")
    eng = make_engine("mujoco", sc, contact_time=1e-2)
    grid = np.arange(0.0, 4.0 + 1e-9, 0.25)
    one = eng.simulate(t_end=4.0, dt_out=0.25)
    assert len(one.impacts) == 1  # the contact at t = 1.692 .. 1.702 straddles the span end 1.695
    fl = eng.flow()
    spans = [fl.advance(t1, grid[(grid > t0) & (grid <= t1)]) for t0, t1 in ((0.0, 1.0), (1.0, 1.695), (1.695, 4.0))]
    xs = np.vstack([s.x for s in spans])
    np.testing.assert_allclose(xs, one.x[1:], rtol=0, atol=1e-12)
    assert [i.t for s in spans for i in s.impacts] == [i.t for i in one.impacts]
    # a restart from a state of the run reproduces its continuation (to the integrator's accuracy)
    x2 = one.x[np.searchsorted(one.t, 2.0)]
    np.testing.assert_allclose(eng.advance(x2, 2.0, 4.0), one.x_final, atol=1e-9)


def test_perturbation_tangent_runs():
    sc = load_scenario("impacting-periodic")
    eng = make_engine("mujoco", sc, contact_time=1e-2)
    tan = eng.tangent(method="perturbation")
    step = tan.advance(2.5, np.eye(6))
    assert step.phi.shape == (6, 6) and np.all(np.isfinite(step.phi)) and not step.mismatched
    assert step.impacts == 1


def test_options_are_checked():
    sc = load_scenario("impacting-periodic")
    with pytest.raises(ValueError, match="option stiffnes"):
        make_engine("mujoco", sc, stiffnes=1.0)
    with pytest.raises(ValueError, match="option integrator"):
        make_engine("mujoco", sc, integrator="dopri5")
    with pytest.raises(Exception, match="solref"):
        make_engine("mujoco", sc, solref=[1.0])
    eng = make_engine("mujoco", sc, solref=[-1e6, -100.0])
    assert eng.settings()["solref"] == [-1e6, -100.0]
    with pytest.raises(Exception, match="restitution"):
        make_engine("mujoco", load_scenario("impacting-periodic", ["nondimensional.e=0"]))
