"""The Siconos engines (event-driven LSODAR, Moreau–Jean) against the reference, and their contract.

Tolerances are derived from the error laws, not from observed values:

* **event-driven** (LSODAR, tolerance-controlled): its global error is proportional to its
  rtol (tolerance proportionality; LSODAR's order changes keep it within a decade of exact
  proportionality), the reference's DOPRI5 error to its own rtol.  So the test measures the
  constant at a coarse rtol where Siconos' error dominates (c = err(1e-7) / 1e-7, same run,
  same machine), and checks the run at rtol 1e-10 against
  ``tol = 10 · c · 1e-10 + floor``, floor = |reference(rtol 1e-13) - reference(rtol 1e-12)|
  (the reference's own error, bounded by its difference to the next tolerance) --
  a bound that follows the next machine's numbers, whatever they are.
* **Moreau–Jean** (first order in h): the fitted order of the impact-time error over
  h = 2π/(ω1 N), N = 1000 ... 8000, must contain 1 within its 95 % interval widened by the
  pre-asymptotic bend the work-precision study documents (±0.15).  Rest on the collapse:
  the scheme holds the point once a rebound flight is shorter than one step, and the
  reference's flights shrink by e per impact, so the rest starts within Σ_j h e^j = h/(1 - e)
  (+ one step) of the reference's accumulation point; the lift-off is where λ, O(h) accurate,
  reaches 0, the same bound.
"""
from __future__ import annotations

import gc
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from mbxval.engines import ENGINES, get_engine, make_engine, model_probes, probe_families
from mbxval.engines.plumbing import EngineOptionError
from mbxval.reference import EngineError, SimulationError, Status, load_scenario
from mbxval.reference.geometry import energy

pytestmark = pytest.mark.siconos

ED, MJ = "siconos-event-driven", "siconos-moreau-jean"


@pytest.fixture(scope="module")
def blue():
    return load_scenario("paper-q07885-blue", ["run.t_end=20"])


@pytest.fixture(scope="module")
def blue_reference(blue):
    fine = make_engine("reference", blue, integrator="dopri5", rtol=1e-13, atol=1e-14).simulate()
    coarse = make_engine("reference", blue, integrator="dopri5", rtol=1e-12, atol=1e-13).simulate()
    return fine, coarse


@pytest.fixture(scope="module")
def collapse():
    return load_scenario("unequal-rods-collapse")


@pytest.fixture(scope="module")
def collapse_reference(collapse):
    return make_engine("reference", collapse, integrator="dopri5", rtol=1e-12, atol=1e-13).simulate()


def errors(run, ref, n=10):
    """Impact-time, post-impact rate and sampled-state errors of ``run`` against ``ref``."""
    n = min(n, len(ref.impacts))
    assert len(run.impacts) >= n and [i.constraint for i in run.impacts[:n]] == \
        [i.constraint for i in ref.impacts[:n]]
    dt = np.abs(run.impact_times[:n] - ref.impact_times[:n]).max()
    dv = max(np.abs(a.dpsi_plus - b.dpsi_plus).max() for a, b in zip(run.impacts[:n], ref.impacts[:n]))
    dx = np.abs(run.x - ref.x).max() if run.x.shape == ref.x.shape else math.nan
    return dt, dv, dx


# -- registry, options, capabilities -----------------------------------------------------------
def test_registered_with_probe_and_honest_capabilities():
    assert ED in ENGINES and MJ in ENGINES and "siconos" in probe_families()
    ed, mj = get_engine(ED), get_engine(MJ)
    assert ed.capabilities.contact == ("rigid",) and not ed.capabilities.persistent_contact
    assert mj.capabilities.persistent_contact and mj.capabilities.multi_contact
    assert ed.capabilities.spectra == mj.capabilities.spectra == ("perturbation",)
    assert ed.describe()["version"][0].isdigit()


@pytest.mark.parametrize("name, options, fragment", [
    (ED, {"bogus": 1}, "option bogus: unknown"),
    (ED, {"refresh_mass": "yes"}, "option refresh_mass"),
    (ED, {"rtol": -1.0}, "option rtol"),
    (MJ, {"theta": 1.5}, "option theta"),
    (MJ, {"steps_per_period": 2}, "option steps_per_period"),
])
def test_option_errors_name_the_option(blue, name, options, fragment):
    with pytest.raises(EngineOptionError, match=fragment):
        make_engine(name, blue, **options)


def test_penetrating_start_is_an_error(blue):
    eng = make_engine(ED, blue)
    with pytest.raises(SimulationError, match="penetrates"):
        eng.simulate(x0=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], t_end=1.0)  # hanging straight down, η = 2.5 < 3


# -- event-driven against the reference --------------------------------------------------------
def test_event_driven_blue_agrees_at_its_error_law(blue, blue_reference):
    fine, coarse = blue_reference
    floor = max(errors(coarse, fine)[0], 1e-13), max(errors(coarse, fine)[1], 1e-13), \
        max(np.abs(coarse.x - fine.x).max(), 1e-13)
    loose = make_engine(ED, blue, rtol=1e-7, atol=1e-9).simulate()
    tight = make_engine(ED, blue, rtol=1e-10, atol=1e-12).simulate()
    assert loose.status.ok and tight.status.ok
    c = np.array(errors(loose, fine)) / 1e-7   # Siconos' constant in err = c rtol
    tol = 10.0 * c * 1e-10 + np.array(floor)
    got = np.array(errors(tight, fine))
    assert np.all(got <= tol), f"errors {got} above the derived {tol} (c = {c})"
    # and the error does follow the law: a thousandfold rtol buys at least tenfold
    assert np.all(got[:1] * 10.0 <= np.array(errors(loose, fine))[:1])


def test_stale_inverse_mass_switch_shows_the_defect(blue):
    """e = 1, one point: an impact must conserve the kinetic energy.  Refreshed: round-off of
    LSODAR's event state (1e-8 relative); Siconos' own inverse mass: the defect (2 % measured)."""
    p = blue.params

    def loss(res):
        i = res.impacts[0]
        before = energy(p, np.concatenate((i.psi, i.dpsi_minus)))[0]
        after = energy(p, np.concatenate((i.psi, i.dpsi_plus)))[0]
        kinetic = before + (math.cos(i.psi[0]) + p.mu2 * math.cos(i.psi[1]) + p.mu3 * math.cos(i.psi[2]))
        return abs(after - before) / kinetic

    fixed = make_engine(ED, blue, rtol=1e-12, atol=1e-13).simulate(t_end=6.0)
    stale = make_engine(ED, blue, rtol=1e-12, atol=1e-13, refresh_mass=False).simulate(t_end=6.0)
    assert fixed.stats["mass_refreshes"] >= 1 and stale.stats["mass_refreshes"] == 0
    assert loss(fixed) < 1e-8
    assert loss(stale) > 1e-3, "Siconos' impact uses the right inverse mass now: see reports/engine-findings.md"


def test_event_driven_collapse_ends_with_a_named_status(collapse, collapse_reference):
    res = make_engine(ED, collapse).simulate()
    assert res.status in (Status.IMPACT_ACCUMULATION, Status.ENGINE_FAILURE)
    assert "std::exception" in res.message and "impacts" in res.message
    rest = collapse_reference.contacts[0].t_start
    assert abs(res.t_final - rest) < 1e-3  # it dies at the accumulation point
    assert len(res.impacts) < len(collapse_reference.impacts)


# -- Moreau–Jean -------------------------------------------------------------------------------
def test_moreau_jean_is_first_order(blue, blue_reference):
    from mbxval.comparisons.studies.workprecision.fits import fit_order

    fine = blue_reference[0]
    Ns = (1000, 2000, 4000, 8000)
    errs = [errors(make_engine(MJ, blue, steps_per_period=N).simulate(t_end=10.0, dt_out=0.0), fine, n=3)[0]
            for N in Ns]
    fit = fit_order([blue.period / N for N in Ns], errs)
    assert abs(fit["order"] - 1.0) <= fit["order_ci95"] + 0.15, (fit, errs)


def test_moreau_jean_goes_through_the_collapse_into_rest_and_out(collapse, collapse_reference):
    N = 4000
    res = make_engine(MJ, collapse, steps_per_period=N).simulate()
    assert res.status.ok, res.message
    h = collapse.period / N
    bound = h / (1.0 - collapse.params.e) + h  # see the module docstring
    ref = collapse_reference.contacts[0]
    phases = [c for c in res.contacts if c.constraint == ref.constraint and c.duration > 0.5]
    assert len(phases) == 1
    ph = phases[0]
    assert abs(ph.t_start - ref.t_start) <= bound and abs(ph.t_end - ref.t_end) <= bound
    assert len(ph.force) >= 3 and min(ph.force) >= 0.0 and max(ph.force) > 0.0
    assert any(i.t > ph.t_end for i in res.impacts)  # out of rest: impacts again


# -- the protocol ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", [ED, MJ])
def test_advance_flow_and_tangent(blue, name):
    eng = make_engine(name, blue, steps_per_period=1000)
    full = eng.simulate(t_end=4.0, dt_out=1.0)
    x2 = eng.advance(blue.x0, 0.0, 2.0)
    x4 = eng.advance(x2, 2.0, 4.0)
    tol = 1e-8 if name == ED else 1e-2  # a restart of a first-order scheme moves its lattice
    assert np.allclose(x4, full.x_final, atol=tol)
    flow = eng.flow()
    span = flow.advance(2.0, t_out=[1.0, 2.0])
    assert span.status.ok and span.x.shape == (2, 6) and flow.t == 2.0
    tangent = eng.tangent(method="perturbation")
    step = tangent.advance(0.5, np.eye(6))
    assert step.phi.shape == (6, 6) and np.all(np.isfinite(step.phi))
    assert abs(np.linalg.det(step.phi)) > 0


def test_wall_clock_limit_stops_the_run(blue):
    res = make_engine(MJ, blue, wall_clock_limit=0.05).simulate(t_end=200.0, dt_out=0.0)
    assert res.status is Status.TIME_LIMIT and "wall-clock limit" in res.message
    assert 0.0 < res.t_final < 200.0


def test_a_dead_worker_is_a_named_error_and_the_next_call_restarts(blue):
    eng = make_engine(ED, blue)
    eng.advance(blue.x0, 0.0, 0.1)
    pid = eng.worker.pid
    os.kill(pid, signal.SIGKILL)
    with pytest.raises(EngineError, match=rf"Siconos worker \(pid {pid}\) died"):
        eng.advance(blue.x0, 0.0, 0.1)
    assert eng.worker.proc is None
    eng.advance(blue.x0, 0.0, 0.1)  # a fresh worker
    assert eng.worker.pid != pid
    with pytest.raises(EngineError, match="died with exit code 17"):
        eng.worker.call({"op": "crash"})


def test_worker_ends_with_its_engine(blue):
    eng = make_engine(MJ, blue)
    eng.advance(blue.x0, 0.0, 0.01)
    proc = eng.worker.proc
    del eng
    gc.collect()
    deadline = time.time() + 5
    while proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is not None


def test_worker_ends_when_its_parent_dies(tmp_path):
    """The worker's watchdog: a parent killed without cleanup leaves no worker behind."""
    script = ("import os, sys\n"
              "from mbxval.engines import make_engine\n"
              "from mbxval.reference import load_scenario\n"
              "eng = make_engine('siconos-moreau-jean', load_scenario('paper-q07885-blue'))\n"
              "eng.advance(eng.scenario.x0, 0.0, 0.01)\n"
              "print(eng.worker.pid, flush=True)\n"
              "os._exit(0)\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    pid = int(out.stdout.strip().splitlines()[-1])
    deadline = time.time() + 5
    while time.time() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    pytest.fail(f"the worker {pid} outlived its parent")


def test_probe_computes_through_siconos(blue):
    (probe,) = model_probes("siconos", blue.physical)
    x = np.array([0.3, -0.4, 1.1, 0.2, -0.5, 0.7])
    assert probe.evaluate("mass_matrix", x, 0.0).shape == (3, 3)
    v_plus = probe.evaluate("impact", x, 0.0, constraint=3)
    assert v_plus.shape == (3,) and not np.allclose(v_plus, x[3:])
