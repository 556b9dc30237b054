"""The Drake engines: the model (probe) against the reference at 1e-12, the error control's
accuracy and the discrete plant's order on the smooth scenario, impact times and the
effective restitution of the compliant wall, resting contact, restarts and spectra.

Tolerances, by kind (tests/conftest.py; each test says which):

* the model probe against the reference: the crosscheck's tolerance (round-off, 1e-12
  relative);
* closed formulas of the Hunt–Crossley rule: their round-off, and a series' next term;
* integrations: each run's error from its own law -- Drake's error control scales with its
  accuracy (runge_kutta3's global error proportional to it: the order band of
  :func:`test_error_control_meets_its_accuracy_on_smooth_scenario`, so a run at accuracy a
  has the error <= E / (1 - r^-0.8) with E its distance to the run at a/r, q >= 0.8 the
  band's least), the reference's from its own law, plus FLOOR_SAFETY × the floor below 1e-6;
* orders (the discrete plant's, the compliant wall's k^(-1/2)): the order band;
* the compliant wall's times: its contact duration T_c = π sqrt(m*/k) (``contact_duration``).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY, SAFETY

pytestmark = pytest.mark.drake

EPS = float(np.finfo(float).eps)
#: Drake's error control at accuracy a against a/r: error(a) <= E / (1 - r^-0.8)
ACCURACY_FACTOR = 1 / (1 - 100**-0.8)
DECADE_FACTOR = 1 / (1 - 10**-0.8)


def _floor(sc, **simulate):
    from mbxval.comparisons.runs.calibrate import arithmetic_spread
    from mbxval.engines.reference import CONVERGED
    return arithmetic_spread(sc, CONVERGED, **simulate)


def _variant(scenario, **physical):
    """The scenario with physical fields changed (the non-dimensional set follows)."""
    from mbxval.reference import to_nondim
    ph = scenario.physical.replace(**physical)
    return dataclasses.replace(scenario, physical=ph, params=to_nondim(ph))


@pytest.fixture(scope="module")
def scenarios():
    from mbxval.reference import load_scenario
    return {name: load_scenario(name) for name in ("smooth", "impacting-periodic", "unequal-rods")}


@pytest.fixture(scope="module")
def truth(scenarios):
    """Reference runs with tight Dormand-Prince tolerances (errors ~1e-12), cached."""
    from mbxval.engines import make_engine
    cache = {}

    def get(name, t_end):
        if (name, t_end) not in cache:
            cache[name, t_end] = make_engine("reference", scenarios[name], integrator="dopri5",
                                             rtol=1e-13, atol=1e-14).simulate(t_end=t_end)
        return cache[name, t_end]
    return get


# -- registry ----------------------------------------------------------------------------

def test_registered_with_capabilities():
    from mbxval.engines import ENGINES, get_engine, probe_families
    assert ENGINES["drake"] == "mbxval.engines.drake:DrakeEngine"
    assert ENGINES["drake-discrete"] == "mbxval.engines.drake:DrakeDiscreteEngine"
    assert probe_families()["drake"] is get_engine("drake")
    for name in ("drake", "drake-discrete"):
        d = get_engine(name).describe()
        assert not d["version"].startswith("unavailable"), d["version"]
        caps = d["capabilities"]
        assert caps["contact"] == ["soft", "hunt-crossley"] and caps["restart"] and caps["spectra"] == ["perturbation"]
    assert set(get_engine("drake").capabilities.integrators) >= {"runge_kutta3", "radau3",
                                                                   "implicit_euler"}


def test_bad_options_name_the_option(scenarios):
    from mbxval.engines import make_engine
    from mbxval.engines.plumbing import EngineOptionError
    with pytest.raises(EngineOptionError, match="drake: option stifness: unknown"):
        make_engine("drake", scenarios["smooth"], stifness=1.0)
    with pytest.raises(EngineOptionError, match="option integrator"):
        make_engine("drake", scenarios["smooth"], integrator="rk4")
    with pytest.raises(EngineOptionError, match="option time_step: must be positive"):
        make_engine("drake-discrete", scenarios["smooth"], time_step=0.0)


# -- the model -----------------------------------------------------------------------------

def _reference_quantities(x, t, p):
    from mbxval.reference import model
    md = model()
    M, B, C, D, F = (np.array(z) for z in md.terms(x, t, p))
    w = x[3:]
    pts, pjac = (np.array(z) for z in md.points(x, p))
    h, hdot, grad = (np.array(z) for z in md.gaps(x, p))
    return {
        "mass_matrix": M, "velocity_terms": B @ w**2, "gravity": D.ravel(),
        "bias_forces": B @ w**2 + D.ravel(),
        "generalized_forces": (F - B @ w[:, None] ** 2 - C @ w[:, None] - D).ravel(),
        "accelerations": np.array(md.rhs(x, t, p)).ravel()[3:],
        "acceleration_jacobian": np.array(md.jacobian(x, t, p))[3:, :],
        "points": pts.reshape(3, 2), "point_jacobians": pjac.reshape(3, 2, 3),
        "gaps": h.ravel(), "gap_gradients": grad, "gap_rates": hdot.ravel(),
    }


@pytest.mark.tight
@pytest.mark.parametrize("rods", ["paper", "unequal-rods"])
def test_probe_agrees_with_reference_model(rods, scenarios):
    """Drake's CalcMassMatrix, CalcBiasTerm, CalcGravityGeneralizedForces, inverse and forward
    dynamics (and their AutoDiff Jacobian), point kinematics and signed distances, mapped to
    the reference's terms, equal Eq. 2-8, 34, 36 to round-off (1e-12 relative, norm-wise)."""
    from mbxval.engines import PROBE_QUANTITIES, model_probes
    from mbxval.reference import paper_parameters, realize, to_nondim
    ph = realize(paper_parameters()) if rods == "paper" else scenarios["unequal-rods"].physical
    p = to_nondim(ph).vector()
    (probe,) = model_probes("drake", ph)
    assert set(probe.quantities) <= set(PROBE_QUANTITIES)
    assert {"mass_matrix", "velocity_terms", "gravity", "gaps"} <= set(probe.quantities)
    rng = np.random.default_rng(11)
    worst = dict.fromkeys(probe.quantities, 0.0)
    for _ in range(40):
        x = np.r_[rng.uniform(-math.pi, math.pi, 3), rng.normal(0.0, 2.0, 3)]
        t = float(rng.uniform(0.0, 10.0))
        ref = _reference_quantities(x, t, p)
        for q in probe.quantities:
            got = np.asarray(probe.evaluate(q, x, t), float)
            assert got.shape == ref[q].shape, q
            worst[q] = max(worst[q], float(np.linalg.norm(got - ref[q]) / np.linalg.norm(ref[q])))
    from mbxval.comparisons.analysis.crosscheck import tolerance
    assert all(worst[q] <= tolerance(probe, q) for q in worst), worst


def test_probe_is_not_the_reference_of_other_rods(scenarios):
    """The probe is built from its own parameters: other rods give other mass matrices."""
    from mbxval.engines.drake.probe import DrakeProbe
    from mbxval.reference import paper_parameters, realize
    x = np.array([0.3, -0.2, 0.9, 0.1, 0.4, -0.3])
    a = DrakeProbe(realize(paper_parameters())).evaluate("mass_matrix", x, 0.0)
    b = DrakeProbe(scenarios["unequal-rods"].physical).evaluate("mass_matrix", x, 0.0)
    assert np.abs(a - b).max() > 1e-2


# -- the Hunt–Crossley rule -----------------------------------------------------------------

@pytest.mark.tight
def test_hunt_crossley_relation_against_ode():
    """(HC) of engines/drake/contact.py against a direct integration of m ẍ = -k x (1 + d ẋ):
    to that integration's error (DOP853 at rtol 1e-12 against 1e-10: 25/24 of the difference,
    test_oracle.py's law) plus the relation's round-off (a root-find: 64 EPS); the small-d
    series e ≈ 1 - (2/3) d v0 to its next term, O(d²) (measured at d and 2d: a quarter of the
    remainder at 2d, SAFETY × that)."""
    from scipy.integrate import solve_ivp

    from mbxval.engines.drake.contact import hc_alpha, hc_restitution
    m, k, v0 = 0.7, 3e4, 1.9
    for e in (0.3, 0.8, 0.95):
        d = hc_alpha(e) / v0
        hit = lambda t, y: y[0] if t > 0 else 1.0  # noqa: E731
        hit.terminal, hit.direction = True, -1
        out = []
        for rtol in (1e-12, 1e-10):
            sol = solve_ivp(lambda t, y, d=d: [y[1], -k * y[0] * (1 + d * y[1]) / m], (0.0, 1.0), [0.0, v0],
                            events=hit, rtol=rtol, atol=rtol * 1e-3, method="DOP853", max_step=1e-4)
            out.append(-sol.y_events[0][0][1] / v0)
        own = 25 / 24 * abs(out[1] - out[0]) / 25    # the rtol 1e-12 run's error
        assert abs(out[0] - e) <= own + 64 * EPS, (out, e)
        assert abs(hc_restitution(hc_alpha(e)) - e) <= 64 * EPS
    assert hc_alpha(1.0) == 0.0 and hc_restitution(0.0) == 1.0
    rest = lambda d: 1 - hc_restitution(d) - (2 / 3) * d  # noqa: E731  e ≈ 1 - (2/3) d v0
    assert abs(rest(1e-4)) <= SAFETY * abs(rest(2e-4)) / 4 + 64 * EPS


@pytest.mark.tight
def test_drake_point_contact_restitutes_at_matched_e():
    """Drake's own compliant point contact (a ball on a prismatic joint, no gravity, falling on
    the engines' half space with d = α(e)/v0) bounces back at e, to the integrator's error at
    accuracy 1e-10 (its distance to the run at 1e-12, ACCURACY_FACTOR × that)."""
    from pydrake.geometry import HalfSpace, Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, ContactModel
    from pydrake.multibody.tree import PrismaticJoint, SpatialInertia
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from mbxval.engines.drake.build import contact_properties, quiet_drake
    from mbxval.engines.drake.contact import hc_alpha

    k, v0, e = 1e5, 2.0, 0.8
    d = hc_alpha(e) / v0
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    ball = plant.AddRigidBody("ball", SpatialInertia.SolidSphereWithMass(0.5, 0.05))
    plant.AddJoint(PrismaticJoint("y", plant.world_frame(), ball.body_frame(), [0.0, 1.0, 0.0]))
    plant.RegisterCollisionGeometry(plant.world_body(), HalfSpace.MakePose([0, 1.0, 0], [0, 0, 0]),
                                    HalfSpace(), "wall", contact_properties(2 * k, 0.0))
    plant.RegisterCollisionGeometry(ball, RigidTransform(), Sphere(0.05), "ball",
                                    contact_properties(2 * k, 2 * d))
    plant.set_contact_model(ContactModel.kPoint)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    plant.Finalize()
    diagram = builder.Build()

    def bounce(accuracy):
        with quiet_drake():
            sim = Simulator(diagram)
        sim.get_mutable_integrator().set_target_accuracy(accuracy)
        ctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
        plant.SetPositions(ctx, [0.05])
        plant.SetVelocities(ctx, [-v0])
        sim.AdvanceTo(0.05)  # the contact lasts π sqrt(m/k) ≈ 7 ms
        assert plant.GetPositions(ctx)[0] > 0.05
        return plant.GetVelocities(ctx)[0] / v0
    got, finer = bounce(1e-10), bounce(1e-12)
    print(f"point contact: e_eff - e = {got - e:.3g}, its error estimate {ACCURACY_FACTOR * abs(got - finer):.3g}")
    assert abs(got - e) <= ACCURACY_FACTOR * abs(got - finer) + 64 * EPS


# -- smooth flight ------------------------------------------------------------------------------

def test_error_control_meets_its_accuracy_on_smooth_scenario(scenarios, truth, orders):
    """runge_kutta3: Drake's accuracy bounds the local error estimate per step (infinity norm,
    rad and rad/s), so the global error is at most the local ones carried to the end, n_steps ×
    accuracy × max ‖Φ(T, t)‖ (the reference's variational growth); and it is proportional to the
    accuracy: order 1 in the accuracy, the order band over 1e-5, 1e-6, 1e-7 (what
    ACCURACY_FACTOR's q >= 0.8 rests on; measured, the global error is 0.1-0.2 × accuracy)."""
    from mbxval.engines import make_engine
    from mbxval.engines.reference.flow import Flow
    sc = scenarios["smooth"]
    ref = truth("smooth", 10.0)
    f = Flow(sc.params, sc.x0, sc.t0, variational=True)
    phis = []
    for t in np.linspace(sc.t0, 10.0, 41)[1:]:
        f.advance(t)
        phis.append(f.phi.copy())
    growth = max(np.abs(phis[-1] @ np.linalg.inv(ph)).sum(axis=1).max() for ph in phis)
    accs, errs = (1e-5, 1e-6, 1e-7), []
    for acc in accs:
        res = make_engine("drake", sc, accuracy=acc).simulate(t_end=10.0)
        assert res.status.ok and len(res.t) == len(ref.t)
        errs.append(float(np.abs(res.x - ref.x).max()))
        assert errs[-1] <= res.stats["steps"] * acc * growth, (errs, res.stats["steps"], growth)
    orders(accs, errs, 1.0, "runge_kutta3 against its accuracy")


def test_discrete_plant_is_first_order(scenarios, truth, orders):
    """drake-discrete (Drake's semi-implicit discrete step): the final-state error on the smooth
    scenario halves with the time step: order 1, the order band."""
    from mbxval.engines import make_engine
    sc = scenarios["smooth"]
    ref = truth("smooth", 5.0)
    steps = (0.02, 0.01, 0.005)
    errs = [float(np.abs(make_engine("drake-discrete", sc, time_step=dt).simulate(t_end=5.0).x_final
                         - ref.x_final).max()) for dt in steps]
    orders(steps, errs, 1.0, "drake-discrete")


# -- impacts --------------------------------------------------------------------------------------

def _e_eff(probe, imp):
    """-ḣ⁺/ḣ⁻ of an impact record on its constraint, both with the normal at onset."""
    k = imp.constraint - 1
    hm = probe.evaluate("gap_rates", np.r_[imp.psi, imp.dpsi_minus], imp.t)[k]
    hp = probe.evaluate("gap_rates", np.r_[imp.psi, imp.dpsi_plus], imp.t)[k]
    return -hp / hm


@pytest.mark.tight
@pytest.mark.parametrize("name", ["impacting-periodic", "unequal-rods"])
def test_first_impact_time_matches_reference(name, scenarios, truth):
    """The first onset comes after free flight only: at accuracy 1e-8, with the witness
    isolated to event_tol, it agrees with the rigid reference within Drake's error (its distance
    to the run at accuracy 1e-9, DECADE_FACTOR × that), the reference's (DOPRI5 at rtol
    1e-13 against 1e-11: 1/24 of the difference) and FLOOR_SAFETY × the floor."""
    from mbxval.engines import make_engine
    sc = scenarios[name]
    ref = truth(name, 2.0)
    res = make_engine("drake", sc, accuracy=1e-8, stiffness=1e6).simulate(t_end=2.0, dt_out=0.0)
    fine = make_engine("drake", sc, accuracy=1e-9, stiffness=1e6).simulate(t_end=2.0, dt_out=0.0)
    check = make_engine("reference", sc, integrator="dopri5", rtol=1e-11, atol=1e-12).simulate(t_end=2.0)
    assert res.status.ok
    assert res.impacts[0].constraint == ref.impacts[0].constraint
    tol = (DECADE_FACTOR * abs(res.impacts[0].t - fine.impacts[0].t)
           + abs(check.impacts[0].t - ref.impacts[0].t) / 24
           + FLOOR_SAFETY * _floor(sc, t_end=2.0)["impacts"] + sc.run.event_tol)
    print(f"{name}: onset {res.impacts[0].t - ref.impacts[0].t:.3g} from the rigid impact, derived {tol:.3g}")
    assert abs(res.impacts[0].t - ref.impacts[0].t) <= tol


def test_effective_restitution_approaches_e(scenarios, orders):
    """unequal-rods (e = 0.8): with d matched to each onset speed the measured restitution
    -ḣ⁺/ḣ⁻ tends to e as the stiffness grows, e - e_eff ∝ k^(-1/2) (the contact time): the
    order band over k = 1e4, 1e5, 1e6, theory -1/2, from below (e_eff < e)."""
    from mbxval.engines import make_engine
    from mbxval.engines.drake.probe import DrakeProbe
    sc = scenarios["unequal-rods"]
    probe = DrakeProbe(sc.physical)
    ks, gap = (1e4, 1e5, 1e6), []
    for k in ks:
        res = make_engine("drake", sc, stiffness=k, accuracy=1e-7).simulate(t_end=1.0, dt_out=0.0)
        gap.append(sc.physical.restitution - _e_eff(probe, res.impacts[0]))
    assert all(g > 0.0 for g in gap), gap
    orders(ks, gap, -0.5, "e - e_eff against k")


def test_resting_contact_is_a_phase_with_the_reference_force(scenarios, orders):
    """unequal-rods with e = 0.5 collapses onto the wall at t ≈ 1.97 and rests on the tip (the
    reference holds it as a constraint until t ≈ 4.66).  Drake's soft contact records one long
    contact phase of constraint 3 covering the reference's, whose normal force converges to
    the reference's constraint multiplier Λ like k^(-1/2): the order band over k = 1e3, 1e4,
    1e5, theory -1/2."""
    from mbxval.engines import make_engine
    from mbxval.reference import model
    sc = _variant(scenarios["unequal-rods"], restitution=0.5)
    dense = make_engine("reference", sc, integrator="dopri5", rtol=1e-12, atol=1e-13).simulate(
        t_end=3.0, dt_out=0.002)
    (phase,) = dense.contacts
    p = sc.params.vector()
    md = model()
    errs = {}
    for k in (1e3, 1e4, 1e5):
        res = make_engine("drake", sc, stiffness=k, accuracy=1e-6).simulate(t_end=3.0)
        assert res.status.ok
        mine = [c for c in res.contacts if c.constraint == 3 and c.t_end >= 3.0]
        assert len(mine) == 1 and mine[0].t_start < phase.t_start + 0.01
        ft, f = np.array(mine[0].force_t), np.array(mine[0].force)
        assert np.all(f[ft > phase.t_start + 0.1] > 0.0)
        ts = np.linspace(phase.t_start + 0.2, 2.8, 25)
        rel = []
        for t in ts:
            x = np.array([np.interp(t, dense.t, dense.x[:, j]) for j in range(6)])
            lam = float(np.array(md.contact_rhs[2](x, t, p)[1]).ravel()[0])
            rel.append(abs(np.interp(t, ft, f) - lam) / lam)
        errs[k] = float(np.median(rel))
    orders(list(errs), list(errs.values()), -0.5, "resting force against k")


def test_explicit_fifth_order_goes_through_the_collapse_into_rest():
    """runge_kutta5 at a loose accuracy (1e-4, k = 1e6) on unequal-rods-collapse, with only two
    output times so that nothing but the engine limits the step: without the stability limit in
    the wall (h <= T/4, ContinuousRun.limit_step) the error control lets a step in the collapse
    grow past the scheme's stability bound and Drake stops on a non-finite pose near t = 5.9.
    With it the run finishes with the reference's one resting phase of the tip; its lift-off
    within SAFETY × T_c of the reference's: the rest forgets how it began, and a rest on a
    spring ends within the spring's response time of where the rigid multiplier reaches 0
    (T_c = π sqrt(m*/k), the wall's contact duration at the largest effective mass of the
    reference's impacts; the penalty wall's argument, tests/engines/test_exudyn_penalty.py;
    measured 6e-5 against T_c = 1.7e-3)."""
    from mbxval.engines import make_engine
    from mbxval.reference import load_scenario, model
    sc = load_scenario("unequal-rods-collapse")
    t_end = sc.t0 + 12.0
    rigid = make_engine("reference", sc).run(sc.x0, sc.t0, [t_end], t_end)
    (ref,) = rigid.contacts
    eng = make_engine("drake", sc, integrator="runge_kutta5", accuracy=1e-4, stiffness=1e6)
    res = eng.run(sc.x0, sc.t0, [sc.t0 + 1.0, t_end], t_end)
    assert res.status.ok, res.message
    (phase,) = res.contacts
    assert phase.constraint == ref.constraint == 3
    md, p = model(), sc.params.vector()
    m_star = 0.0
    for imp in rigid.impacts:
        x = np.r_[imp.psi, imp.dpsi_minus]
        G = np.array(md.gaps(x, p)[2])[imp.constraint - 1]
        m_star = max(m_star, 1.0 / float(G @ np.linalg.solve(np.array(md.mass_matrix(x, p)), G)))
    assert abs(phase.t_end - ref.t_end) <= SAFETY * eng.contact_duration(m_star)


# -- restarts ---------------------------------------------------------------------------------

@pytest.mark.tight
def test_advance_restarts_reproduce_one_run(scenarios):
    """A run split at t = 0.6 and t = 1.1 (through the first impact) equals the unsplit run:
    continuous to the integrator's error (restarts reset its step sizes: each run is within its
    error of the solution, the unsplit's estimated from the run at a tenth of the accuracy,
    DECADE_FACTOR × that, the split's by the same law: SAFETY × twice that); discrete, split on
    its steps, to round-off: FLOOR_SAFETY × its own floor (its spread when x0 moves by one ulp).
    The forcing's phase follows the restart time."""
    from mbxval.engines import make_engine
    sc = scenarios["unequal-rods"]
    acc = 1e-9
    eng = make_engine("drake", sc, accuracy=acc)
    full = eng.simulate(t_end=1.5, dt_out=0.0)
    finer = make_engine("drake", sc, accuracy=acc / 10).simulate(t_end=1.5, dt_out=0.0)
    x = eng.advance(sc.x0, 0.0, 0.6)
    x = eng.advance(x, 0.6, 1.1)
    x = eng.advance(x, 1.1, 1.5)
    own = DECADE_FACTOR * np.abs(full.x_final - finer.x_final).max()
    print(f"split run: {np.abs(x - full.x_final).max():.3g} from the unsplit, its error {own:.3g}")
    assert np.abs(x - full.x_final).max() <= SAFETY * 2 * own
    disc = make_engine("drake-discrete", sc, time_step=0.01)
    full = disc.simulate(t_end=1.5, dt_out=0.0)
    x0 = np.asarray(sc.x0, float)
    shifted = disc.simulate(x0=x0 + np.spacing(np.maximum(np.abs(x0), 1.0)), t_end=1.5, dt_out=0.0)
    x = disc.advance(sc.x0, 0.0, 0.6)
    x = disc.advance(x, 0.6, 1.5)
    assert np.abs(x - full.x_final).max() <= FLOOR_SAFETY * np.abs(shifted.x_final - full.x_final).max()


def test_restart_inside_a_contact(scenarios, orders):
    """A restart inside a contact (a flow's span boundary, a perturbed restart) goes on with it:
    no second impact record, and the matched dissipation recovered from the first integral
    of (HC), exact for one degree of freedom; on the chain the split run then differs from the
    unsplit one by O(contact time) = O(k^(-1/2)): the order band over k = 1e4, 1e5, 1e6."""
    from mbxval.engines import make_engine
    sc = scenarios["unequal-rods"]
    errs = {}
    for k in (1e4, 1e5, 1e6):
        eng = make_engine("drake", sc, stiffness=k, accuracy=1e-7)
        full = eng.simulate(t_end=1.2, dt_out=0.0)
        t_mid = full.impacts[0].t + 0.9 / math.sqrt(k)  # ~30 % into the contact
        first = eng.simulate(t_end=t_mid, dt_out=0.0)
        assert first.stats["open_contacts"] == 1 and len(first.impacts) == 1
        second = eng.simulate(x0=first.x_final, t0=t_mid, t_end=1.2, dt_out=0.0)
        assert all(i.t > t_mid for i in second.impacts)  # the contact in progress is no new impact
        errs[k] = float(np.abs(second.x_final - full.x_final).max())
    orders(list(errs), list(errs.values()), -0.5, "restart inside a contact")


def test_deep_initial_state_is_refused(scenarios):
    from mbxval.engines import make_engine
    from mbxval.reference import SimulationError
    sc = scenarios["impacting-periodic"]
    with pytest.raises(SimulationError, match="deep in the wall: h3"):
        make_engine("drake", sc).simulate(x0=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], t_end=0.1)


@pytest.mark.tight
def test_perturbation_tangent_matches_reference_variational(scenarios):
    """The perturbation spectrum's tangent map (central differences of restarts, eps = 1e-4)
    against the reference's variational map over half a unit of the smooth scenario, within
    the differences' truncation, O(eps²), estimated from eps and 2 eps (a third of their
    difference), and the restarts' noise, each restart's error over the half unit (DECADE_FACTOR
    × its distance to the run at a tenth of the accuracy) divided by the eps of the difference
    (twice, one per side); the reference's variational map to 1/24 of its distance to rtol 1e-11."""
    from mbxval.engines import make_engine
    sc = scenarios["smooth"]
    x0 = np.array(sc.x0, float)
    ref = make_engine("reference", sc, integrator="dopri5", rtol=1e-13, atol=1e-14).tangent(
        x0, 0.0, method="variational")
    phi_ref = ref.advance(0.5, np.eye(6)).phi
    check = make_engine("reference", sc, integrator="dopri5", rtol=1e-11, atol=1e-12).tangent(
        x0, 0.0, method="variational").advance(0.5, np.eye(6)).phi
    eps, acc = 1e-4, 1e-10
    phis = {}
    for h in (eps, 2 * eps):
        tan = make_engine("drake", sc, accuracy=acc).tangent(x0, 0.0, method="perturbation", eps=h, scheme="central")
        phis[h] = tan.advance(0.5, np.eye(6)).phi
    eng = make_engine("drake", sc, accuracy=acc)
    own = DECADE_FACTOR * np.abs(eng.advance(x0, 0.0, 0.5)
                                 - make_engine("drake", sc, accuracy=acc / 10).advance(x0, 0.0, 0.5)).max()
    truncation = np.abs(phis[eps] - phis[2 * eps]).max() / 3
    tol = truncation + 2 * own / (2 * eps) + np.abs(check - phi_ref).max() / 24
    err = np.abs(phis[eps] - phi_ref).max()
    print(f"tangent: {err:.3g} from the variational map; truncation {truncation:.3g}, noise {own / eps:.3g}")
    assert err <= tol


def test_wall_clock_limit_stops_with_a_message(scenarios):
    from mbxval.engines import make_engine
    from mbxval.reference import Status
    res = make_engine("drake", scenarios["unequal-rods"], wall_clock_limit=0.05,
                      accuracy=1e-10).simulate(t_end=15.0)
    assert res.status is Status.TIME_LIMIT
    assert res.message.startswith("drake: wall-clock limit of 0.05 s reached at t = ")
    assert res.t_final < 15.0
