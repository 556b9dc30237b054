"""The MuJoCo engine against the reference model and the rigid reference engine.

Tolerances, by kind (tests/conftest.py):

* model probe (MuJoCo's CRBA, RNE, passive and actuator forces, site kinematics of the MJCF
  built from the physical parameters) against the reference model at random states, identical
  and unequal rods: the crosscheck's tolerance (round-off, 1e-12 relative);
* the same RK4 in two codes (MuJoCo's on the reference's own step; the forcing evaluated at
  each stage's time by the control callback): their round-off, summed over the steps (10 EPS
  of |x| per step and engine: the update and h times the rhs's ~100 operations) and carried by
  the flow (the reference's variational growth ‖Φ(T, t)‖ over the run), :func:`rk4_roundoff`;
* the same run along another path (spans, a restart): round-off where it differs, what the
  orbit makes of it -- FLOOR_SAFETY × the engine's own arithmetic floor (the run with x0 moved
  by one ulp), :func:`engine_floor`;
* convergence orders: the order band of tests/conftest.py, theory 4 for RK4 and 1 for the
  first-order integrators (Euler, implicit, implicitfast, and RK4 with the zero-order-hold
  forcing);
* the first impact (free flight only) against the converged reference: MuJoCo's RK4 error by
  its law C h^4 with C measured here at coarser steps (the largest |error| / h^4, SAFETY ×
  that: the derivation's rule), the reference's own error and the floor;
* the soft wall's laws: the contact lasts its nominal duration T up to the other loads acting
  over it (SAFETY |ḧ_free| T / |ḣ⁻|); MuJoCo's measured -ḣ⁺/ḣ⁻ approaches e linearly in T
  (the order band over three T), and the Richardson limit 2 e(T/2) - e(T) is e within its
  O(T²) remainder (4/3 of its change between two levels) plus SAFETY (1 - d): MuJoCo applies
  the wall's reference acceleration with the impedance d = solimp[0] = 0.9999, the remainder
  (1 - d) with the unconstrained motion's (measured: the limit sits 9e-5 below e = 0.8 on the
  unequal rods, and does not move with T); the textbook 'linear' rule converges to its own
  no-tension prediction (0.808 for e = 0.8) alike; a collapse's rest starts within the soft
  contacts' durations summed, T (n + e/(1 - e)) (the penalty wall's argument:
  tests/engines/test_exudyn_penalty.py);
* a point resting on the wall: MuJoCo's normal force is the reference's constraint multiplier
  up to the residual motion, F - Λ = m* ḧ exactly for one held point (m* the effective mass,
  ḧ the gap's acceleration, from the last steps), to the models' agreement (the crosscheck's
  tolerance) and the difference's round-off.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mbxval.comparisons.analysis.crosscheck import tolerance as crosscheck_tolerance
from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY, SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.engines import make_engine, model_probes
from mbxval.engines.reference import CONVERGED, CONVERGED_CHECK
from mbxval.engines.reference.flow import Flow
from mbxval.reference import load_scenario, model, paper_parameters, realize
from mbxval.reference.params import to_nondim
from mbxval.reference.results import Status

pytestmark = pytest.mark.mujoco

EPS = float(np.finfo(float).eps)
#: RK4's ladder N -> 2N contracts by at least 2^-3.8 (tests/reference: test_rk4_converges_with_order_4)
RK4_RHO = 2.0**-3.8


def rigid(sc):
    """The converged reference (the yardstick, DOPRI5 at rtol 1e-13: accurate to ~1e-13 here)."""
    return make_engine("reference", sc, **CONVERGED)


def growth(sc, t_end, t0=0.0, x0=None) -> float:
    """max over t of ‖Φ(t_end, t)‖_inf along the reference's variational flow: the most an error
    committed on [t0, t_end] grows by t_end."""
    f = Flow(sc.params, sc.x0 if x0 is None else x0, t0, variational=True)
    phis = []
    for t in np.linspace(t0, t_end, 41)[1:]:
        f.advance(t)
        phis.append(f.phi.copy())
    return max([np.abs(phis[-1]).sum(axis=1).max()]
               + [np.abs(phis[-1] @ np.linalg.inv(ph)).sum(axis=1).max() for ph in phis])


def rk4_roundoff(sc, t_end, h, x_max) -> float:
    """Two codes of the same RK4 on the same steps: 10 EPS of |x| per step and engine (module
    docstring), summed over the steps and carried by the flow."""
    return 2 * (t_end / h) * 10 * EPS * x_max * growth(sc, t_end)


def engine_floor(name, sc, options=None, **simulate) -> dict:
    """An engine's own arithmetic floor on a run: its spread when x0 moves by one ulp, on the
    samples and the final state (the reference's own is arithmetic_spread)."""
    eng = make_engine(name, sc, **(options or {}))
    a = eng.simulate(**simulate)
    x0 = np.asarray(sc.x0, float)
    b = eng.simulate(x0=x0 + np.spacing(np.maximum(np.abs(x0), 1.0)), **simulate)
    return {"x": float(np.abs(a.x - b.x).max()), "x_final": float(np.abs(a.x_final - b.x_final).max())}


def converged_error(sc, **simulate) -> dict:
    """The converged reference's first impact and its error bound (1/4 of its distance to
    CONVERGED_CHECK: the law q >= 0.7 over a factor 10 in rtol)."""
    c = rigid(sc).simulate(**simulate).impacts[0]
    k = make_engine("reference", sc, **CONVERGED_CHECK).simulate(**simulate).impacts[0]
    return c, {"t": abs(c.t - k.t) / 4, "rates": float(np.abs(c.dpsi_minus - k.dpsi_minus).max()) / 4}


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


@pytest.mark.tight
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
    bad = {q: v for q, v in worst.items() if not v <= crosscheck_tolerance("mujoco", q)}
    assert not bad, f"mujoco probe vs reference model ({rods} rods): {bad}"


@pytest.mark.tight
def test_mjcf_is_built_from_the_physical_parameters():
    sc = load_scenario("unequal-rods")
    eng = make_engine("mujoco", sc)
    m, ph = eng.chain.model, sc.physical
    np.testing.assert_array_equal(m.body_mass[1:], ph.mass)
    np.testing.assert_array_equal(m.body_inertia[1:, 2], ph.inertia)
    np.testing.assert_array_equal(-m.body_ipos[1:, 1], ph.com)
    np.testing.assert_array_equal(m.dof_damping, ph.joint_damping)
    assert m.actuator_gear[0, 0] == ph.forcing_amplitude
    np.testing.assert_array_equal(m.opt.gravity, [0.0, -ph.gravity, 0.0])
    # the wall's contact parameters: the direct solref of the mapped spring-damper, flat impedance
    wall = m.geom("wall")
    assert wall.solref[0] < 0 and wall.solref[1] < 0 and wall.solimp[0] == wall.solimp[1] == 0.9999
    assert (m.geom("O4").contype, m.geom("O4").conaffinity, m.geom("wall").contype) == (1, 0, 0)


# ------------------------------------------------------------------------ smooth motion --

@pytest.mark.tight
def test_rk4_is_the_reference_rk4_on_the_same_step():
    sc = load_scenario("smooth")
    ref = make_engine("reference", sc).simulate(t_end=10.0, dt_out=0.5)
    eng = make_engine("mujoco", sc)
    res = eng.simulate(t_end=10.0, dt_out=0.5)
    assert res.status is Status.SUCCESS
    np.testing.assert_allclose(res.t, ref.t, rtol=0, atol=4 * EPS * 10.0)   # t0 + k dt: an ulp or two
    bound = rk4_roundoff(sc, 10.0, eng.timestep, np.abs(ref.x).max())
    print(f"MuJoCo's RK4 against the reference's: {np.abs(res.x - ref.x).max():.3g}, round-off bound {bound:.3g}")
    assert np.abs(res.x - ref.x).max() <= bound


@pytest.mark.parametrize("integrator, forcing, steps, order", [
    ("rk4", "native", (200, 400, 800), 4.0),
    ("euler", "native", (1000, 2000, 4000), 1.0),
    ("implicit", "native", (1000, 2000, 4000), 1.0),
    ("implicitfast", "native", (1000, 2000, 4000), 1.0),
    ("rk4", "hold", (1000, 2000, 4000), 1.0),  # a load held over each step: first order
])
def test_convergence_order_on_the_smooth_scenario(integrator, forcing, steps, order, orders):
    sc = load_scenario("smooth")
    ref = rigid(sc).simulate(t_end=5.0, dt_out=0.5)
    hs, errs = [], []
    for n in steps:
        eng = make_engine("mujoco", sc, integrator=integrator, forcing=forcing, steps_per_period=n)
        res = eng.simulate(t_end=5.0, dt_out=0.5)
        hs.append(eng.timestep)
        errs.append(np.abs(res.x - ref.x).max())
    assert errs[-1] < errs[0]
    orders(hs, errs, order, f"{integrator}/{forcing}")


def test_python_forcing_callback_is_the_native_one():
    """The same control at the same stage times: bit for bit."""
    sc = load_scenario("smooth")
    a = make_engine("mujoco", sc, forcing="native").simulate(t_end=3.0, dt_out=0.5)
    b = make_engine("mujoco", sc, forcing="python").simulate(t_end=3.0, dt_out=0.5)
    np.testing.assert_array_equal(a.x, b.x)


# --------------------------------------------------------------------------------- impacts --

def first_impact_bound(sc, first, conv_err, T, t_end) -> dict:
    """MuJoCo's first-impact errors (time, rates before it) at contact time T, 20 steps per
    contact, by the RK4 law C h^4, C the largest |error| / h^4 at 2 and 4 steps per contact
    (h 10 and 5 times larger: truncation, far above round-off), SAFETY × that, plus the
    converged reference's own error and FLOOR_SAFETY × the floor (module docstring)."""
    C = {"t": 0.0, "rates": 0.0}
    for spc in (2, 4):
        eng = make_engine("mujoco", sc, contact_time=T, steps_per_contact=spc)
        imp = eng.simulate(t_end=t_end, dt_out=0.0).impacts[0]
        C["t"] = max(C["t"], abs(imp.t - first.t) / eng.timestep**4)
        C["rates"] = max(C["rates"], np.abs(imp.dpsi_minus - first.dpsi_minus).max() / eng.timestep**4)
    h = make_engine("mujoco", sc, contact_time=T).timestep
    floor = arithmetic_spread(sc, CONVERGED, t_end=t_end, dt_out=0.0)
    return {"t": SAFETY * C["t"] * h**4 + conv_err["t"] + FLOOR_SAFETY * floor["impacts"],
            "rates": SAFETY * C["rates"] * h**4 + conv_err["rates"] + FLOOR_SAFETY * floor["x_final"]}


@pytest.mark.tight
@pytest.mark.parametrize("name", ["impacting-periodic", "unequal-rods"])
def test_first_impact_time_matches_the_rigid_reference(name):
    """The first onset comes after free flight only: MuJoCo's RK4 against the converged
    reference, within the bound of :func:`first_impact_bound` (measured ~1e-13 at h = 5e-4:
    round-off; the law's constant C, 0.15 and 0.03, from h = 5e-3, 2.5e-3); and the contact
    lasts its nominal duration T up to the other loads acting over it: SAFETY |ḧ_free| T / |ḣ⁻|
    relative (the free gap acceleration at the touch, Eq. 36)."""
    sc = load_scenario(name)
    first, conv_err = converged_error(sc, t_end=sc.t0 + 5.0, dt_out=0.0)
    eng = make_engine("mujoco", sc, contact_time=1e-2)  # 20 steps per contact: h = 5e-4
    t_end = first.t + 5 * eng.contact_time
    res = eng.simulate(t_end=t_end, dt_out=0.0)
    assert res.status is Status.SUCCESS and res.impacts
    imp = res.impacts[0]
    assert imp.constraint == first.constraint
    tol = first_impact_bound(sc, first, conv_err, eng.contact_time, t_end)
    print(f"{name}: onset {imp.t - first.t:.3g}, rates {np.abs(imp.dpsi_minus - first.dpsi_minus).max():.3g}; derived {tol}")
    assert abs(imp.t - first.t) <= tol["t"]
    # before the contact MuJoCo and the reference integrate the same free flight
    np.testing.assert_allclose(imp.dpsi_minus, first.dpsi_minus, rtol=0, atol=tol["rates"])
    # the contact lasts its nominal duration (to O(T): loads during the contact)
    md, p = model(), sc.params.vector()
    x = np.r_[first.psi, first.dpsi_minus]
    k = first.constraint - 1
    hdd = abs(float(np.array(md.gap_acceleration(x, first.t, p)).ravel()[k]))
    hd = abs(float(np.array(md.gaps(x, p)[1]).ravel()[k]))
    assert abs(res.stats["contact_durations"][0] / eng.contact_time - 1.0) <= SAFETY * hdd * eng.contact_time / hd


def _restitution(sc, x0, t0, t1, T, rule):
    eng = make_engine("mujoco", sc, contact_time=T, steps_per_contact=640, restitution_rule=rule)
    res = eng.simulate(x0=x0, t0=t0, t_end=t1 + 4 * T, dt_out=0.0)
    return res.stats["restitution"][0]


def _richardson(eff):
    """The Richardson limits 2 e(T/2) - e(T) of a ladder T, T/2, T/4 and the last one's O(T²)
    remainder, 4/3 of its change."""
    R = [2 * b - a for a, b in zip(eff, eff[1:])]
    return R[-1], abs(R[-1] - R[-2]) * 4 / 3


@pytest.mark.parametrize("name", ["impacting-periodic", "unequal-rods"])
def test_effective_restitution_approaches_e_linearly_in_the_contact_time(name, orders):
    """Module docstring: e_eff - e first order in T (the order band), its Richardson limit e
    within the limit's remainder plus SAFETY (1 - d), d MuJoCo's impedance."""
    from mbxval.engines.mujoco.contact import damping_ratio_for, restitution_of
    sc = load_scenario(name)
    rg = rigid(sc)
    t1 = rg.simulate(t_end=sc.t0 + 5.0, dt_out=0.0).impacts[0].t
    t0 = t1 - 0.05  # restart from the rigid state shortly before the first impact (free flight)
    x0 = rg.simulate(t_end=t0, dt_out=0.0).x_final
    e = sc.physical.restitution
    d = make_engine("mujoco", sc).chain.model.geom("wall").solimp[0]
    Ts = (2e-2, 1e-2, 5e-3)
    eff = [_restitution(sc, x0, t0, t1, T, "no-tension") for T in Ts]
    orders(Ts, np.abs(np.array(eff) - e), 1.0, f"e_eff {eff}")
    limit, remainder = _richardson(eff)
    print(f"{name}: Richardson limit {limit:.6g} (e = {e}), remainder {remainder:.2g}, 1 - d = {1 - d:.2g}")
    assert abs(limit - e) <= remainder + SAFETY * (1 - d), f"e_eff {eff} does not extrapolate to e = {e}"
    if e < 1.0:  # the textbook rule: its limit is the no-tension law's prediction, not e
        lin = [_restitution(sc, x0, t0, t1, T, "linear") for T in Ts]
        predicted = restitution_of(damping_ratio_for(e, "linear"), "no-tension")
        assert abs(predicted - e) > 5e-3
        limit, remainder = _richardson(lin)
        assert abs(limit - predicted) <= remainder + SAFETY * (1 - d), f"linear rule: {lin} vs {predicted}"


@pytest.mark.tight
def test_contact_laws_are_consistent():
    """Closed formulas and their inverses (a root-find for the damping ratio): to their
    round-off, 64 EPS; near ζ = 1 the no-tension formula divides by sqrt(1 - ζ²), which
    amplifies its round-off to 100 EPS / sqrt(1 - ζ²) (the limit's own deviation is O(1 - ζ))."""
    from mbxval.engines.mujoco.contact import damping_ratio_for, duration_factor, from_solref, restitution_of, soft_wall
    for e in (1.0, 0.95, 0.8, 0.5, 0.2):
        for rule in ("no-tension", "linear"):
            assert abs(restitution_of(damping_ratio_for(e, rule), rule) - e) <= 64 * EPS
    # no tension: the damping ratio -> 1 returns exp(-2); the linear rule reaches any e
    zeta = 1.0 - 1e-12
    assert restitution_of(zeta) == pytest.approx(math.exp(-2.0), rel=100 * EPS / math.sqrt(1 - zeta**2) + 100 * (1 - zeta))
    with pytest.raises(ValueError, match="restitution"):
        damping_ratio_for(0.1)
    assert damping_ratio_for(0.1, "linear") < 1.0
    assert duration_factor(0.0) == pytest.approx(math.pi, rel=4 * EPS)
    w = soft_wall(0.8, 0.01)
    back = from_solref(w.solref, w.solimp)
    assert back.zeta == pytest.approx(w.zeta, rel=64 * EPS) and back.duration == pytest.approx(0.01, rel=64 * EPS)
    # the standard format (timeconst, dampratio) is the same spring-damper
    std = from_solref((1.0 / (w.omega_n * w.zeta), w.zeta), w.solimp)
    assert std.omega_n == pytest.approx(w.omega_n, rel=64 * EPS) and std.zeta == pytest.approx(w.zeta, rel=64 * EPS)


def _resting_scenario(psi3):
    nd = paper_parameters(q1=0.0, e=0.5, eta=2.5)
    return load_scenario({"name": "resting", "nondimensional": nd.as_dict(),
                          "initial": {"psi": [0.0, 0.0, psi3], "dpsi": [0.0, 0.0, 0.0]},
                          "run": {"t_end": 4.0, "dt_out": 0.5}})


@pytest.mark.tight
def test_resting_tip_is_a_contact_phase_with_the_reference_force():
    """Rods 1, 2 hanging, rod 3 at 60 degrees with its tip on the wall at eta = 2.5: a static
    equilibrium in which the wall carries the tip; the normal force is the constraint
    multiplier up to the residual motion (module docstring: F - Λ = m* ḧ, ḧ from the gap rate
    over the last step), to the models' agreement and the difference's round-off (the rate's,
    EPS |∇h| |ψ̇| per sample, over the step)."""
    sc = _resting_scenario(math.pi / 3)
    eng = make_engine("mujoco", sc, contact_time=1e-2)
    res = eng.simulate(dt_out=eng.timestep)
    assert res.status is Status.SUCCESS and not res.impacts
    (phase,) = res.contacts
    assert (phase.constraint, phase.t_start, phase.t_end) == (3, sc.t0, res.t_final)
    md, p = model(), sc.params.vector()
    x = res.x_final
    lam = float(np.array(md.contact_rhs[2](x, res.t_final, p)[1]).ravel()[0])
    M, G = np.array(md.mass_matrix(x, p)), np.array(md.gaps(x, p)[2])[2]
    m_star = 1.0 / float(G @ np.linalg.solve(M, G))
    rate = lambda y: float(np.array(md.gaps(y, p)[1]).ravel()[2])  # noqa: E731
    dt = res.t[-1] - res.t[-2]
    hdd = (rate(res.x[-1]) - rate(res.x[-2])) / dt
    noise = 2 * 16 * EPS * np.abs(G).sum() * max(1.0, np.abs(x[3:]).max()) / dt
    models = crosscheck_tolerance("mujoco", "generalized_forces") * abs(lam)
    print(f"resting: F/Λ - 1 = {phase.force[-1] / lam - 1:.3g}, m* ḧ / Λ = {m_star * hdd / lam:.3g}")
    assert lam > 0 and abs(phase.force[-1] - lam) <= m_star * (abs(hdd) + noise) + models


@pytest.mark.tight
def test_collapse_ends_in_a_contact_phase():
    """The tip released above the wall bounces (e = 0.5), the bounces collapse, the tip rests:
    the rest starts within the soft contacts' durations summed, T (n + e/(1 - e)) (module
    docstring; measured 1.9e-3 with n = 4); the first impact after free flight only, within the
    reference's RK4 error (its ladder N, 2N, 4N) and MuJoCo's (the law of
    :func:`first_impact_bound`) plus the floor."""
    sc = _resting_scenario(math.pi / 3 + 0.05)
    ref = make_engine("reference", sc).simulate()
    eng = make_engine("mujoco", sc, contact_time=1e-2, steps_per_contact=40)
    res = eng.simulate()
    assert res.status is Status.SUCCESS
    (rp,), (mp,) = ref.contacts, res.contacts
    assert mp.constraint == rp.constraint == 3 and mp.t_end == res.t_final
    e = sc.physical.restitution
    n = sum(1 for i in res.impacts if i.t < mp.t_start)
    assert abs(mp.t_start - rp.t_start) <= eng.contact_time * (n + e / (1 - e))
    # the first impact
    t1 = ref.impacts[0].t
    rk4 = [make_engine("reference", sc, steps_per_period=k).simulate(t_end=t1 + 0.1, dt_out=0.0).impacts[0].t
           for k in (2 * sc.run.steps_per_period, 4 * sc.run.steps_per_period)]
    e1, e2 = abs(t1 - rk4[0]), abs(rk4[0] - rk4[1])
    ref_err = e1 / (1 - max(e2 / e1, RK4_RHO)) if e1 > 0 else 0.0
    first, conv_err = converged_error(sc, t_end=t1 + 0.1, dt_out=0.0)
    mine = first_impact_bound(sc, first, conv_err, eng.contact_time, t1 + 0.1)["t"]
    # MuJoCo at 40 steps per contact: the law at h/2 is 1/16 of the bound at 20, which bounds it
    floor = arithmetic_spread(sc, t_end=t1 + 0.1, dt_out=0.0)["impacts"]
    assert abs(res.impacts[0].t - t1) <= ref_err + mine + FLOOR_SAFETY * floor
    assert min(mp.force) > 0.0 and len(mp.force) > 1000


# ------------------------------------------------------------------------- restart, flows --

@pytest.mark.tight
def test_flow_in_spans_is_one_run_and_advance_restarts():
    sc = load_scenario("impacting-periodic")
    eng = make_engine("mujoco", sc, contact_time=1e-2)
    grid = np.arange(0.0, 4.0 + 1e-9, 0.25)
    one = eng.simulate(t_end=4.0, dt_out=0.25)
    assert len(one.impacts) == 1  # the contact at t = 1.692 .. 1.702 straddles the span end 1.695
    fl = eng.flow()
    spans = [fl.advance(t1, grid[(grid > t0) & (grid <= t1)]) for t0, t1 in ((0.0, 1.0), (1.0, 1.695), (1.695, 4.0))]
    xs = np.vstack([s.x for s in spans])
    # the same steps; a span boundary inside the contact starts MuJoCo's solver anew there:
    # round-off, what the orbit makes of it (FLOOR_SAFETY × MuJoCo's own floor on the run)
    floor = engine_floor("mujoco", sc, {"contact_time": 1e-2}, t_end=4.0, dt_out=0.25)
    np.testing.assert_allclose(xs, one.x[1:], rtol=0, atol=FLOOR_SAFETY * floor["x"])
    assert [i.t for s in spans for i in s.impacts] == [i.t for i in one.impacts]
    # a restart from a state of the run (t = 2, on MuJoCo's step lattice) reproduces its
    # continuation: the same steps from the same state, round-off as above
    x2 = one.x[np.searchsorted(one.t, 2.0)]
    np.testing.assert_allclose(eng.advance(x2, 2.0, 4.0), one.x_final, rtol=0, atol=FLOOR_SAFETY * floor["x_final"])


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


def _central_tangent(maps, params, x, eps):
    from mbxval.comparisons.studies import period_map
    cols = []
    for j in range(6):
        e = np.zeros(6)
        e[j] = eps
        a, b = (period_map(params, x + sgn * e, 1, variational=False, maps=maps).x_end
                for sgn in (1.0, -1.0))
        cols.append((a - b) / (2.0 * eps))
    return np.array(cols).T


def test_aligned_onsets_make_the_period_map_differentiable():
    """``align_onsets`` (:meth:`_Run._aligned`): the step cut at every contact onset makes
    blue's period map smooth, so the perturbation tangent is a tangent.

    On a smooth map the central differences at ε = 1e-5 and 1e-4 differ by their truncation,
    (ε_b² - ε_a²)/6 |∂³P| (``TANGENT_CURVATURE``, measured on the reference's blue orbit: the
    same orbit, moved by the soft wall's O(T)), plus each one's noise δ/ε (``map_noise``);
    SAFETY × that bounds the reference and aligned MuJoCo alike (measured: 2.3e-6 and 3.0e-6
    against 2.3e-6 before SAFETY).  MuJoCo's fixed steps without the cut feel the damper's
    jump at whichever RK4 stage first lies inside, and its differences at the two steps are
    no derivative (measured: 18 against entries of ~2), past the bound by orders; the
    dynamics study therefore shoots MuJoCo only with the cut (``dynamics_options``)."""
    from mbxval.comparisons.studies import PeriodMaps, map_noise
    from mbxval.comparisons.studies.continuation.orbits import TANGENT_CURVATURE
    from mbxval.comparisons.studies.dynamics.transitions import reference_orbit, transition_spec
    spec = transition_spec("blue NS")
    sc = load_scenario(spec.seed).with_params(q1=spec.start)
    x = np.asarray(reference_orbit(spec)["state"], float)
    ea, eb = 1e-5, 1e-4
    spread = {}
    for name, opts in (("reference", {}), ("aligned", {"contact_time": 1e-2, "align_onsets": True}),
                       ("stepped", {"contact_time": 1e-2})):
        maps = PeriodMaps(sc, "reference" if name == "reference" else "mujoco", opts)
        noise = map_noise(sc.params, x, 1, maps=maps) if name != "stepped" else 0.0
        bound = SAFETY * ((eb**2 - ea**2) / 6.0 * TANGENT_CURVATURE + noise / ea + noise / eb)
        spread[name] = (float(np.abs(_central_tangent(maps, sc.params, x, ea)
                                     - _central_tangent(maps, sc.params, x, eb)).max()), bound)
    print({k: f"{d:.3g} (bound {b:.3g})" for k, (d, b) in spread.items()})
    assert spread["reference"][0] <= spread["reference"][1]
    assert spread["aligned"][0] <= spread["aligned"][1]
    assert spread["stepped"][0] > 100 * spread["stepped"][1]


def test_aligned_onsets_declare_located_impacts():
    """The cut changes what the engine declares: its onsets are located (to ``event_tol``),
    so the dynamics study continues it instead of sweeping it; its default steps stay stepped."""
    from mbxval.comparisons.studies.dynamics.transitions import engine_plan
    from mbxval.engines import get_engine
    cls = get_engine("mujoco")
    sc = load_scenario("impacting-periodic")
    assert make_engine("mujoco", sc).capabilities.impacts == cls.capabilities.impacts == "stepped"
    aligned = make_engine("mujoco", sc, contact_time=1e-2, align_onsets=True)
    assert aligned.capabilities.impacts == "located"
    assert aligned.capabilities == cls.capabilities_at({"align_onsets": True})
    plan = engine_plan("mujoco")
    assert plan["method"] == "continuation" and plan["options"] == {"align_onsets": True}
    with pytest.raises(ValueError, match="align_onsets"):
        make_engine("mujoco", sc, align_onsets="yes")
