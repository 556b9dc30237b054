"""The Python API (``import mbxval``): the README's example runs, the import stays cheap, every
exported name resolves, and results convert to xarray without losing a value.

Tolerances: the sum rule Σλ = mean contraction from the variational RK4's law (its residual is
the defect in ln det Φ, O(h⁴): the same spectrum at twice the steps per period bounds it, as in
tests/analysis/test_lyapunov.py); the comparison's own tolerances are derived (it must pass);
the conversions are exact (equal values).
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import mbxval
from mbxval.comparisons.runs.compare import CHECKS
from mbxval.reference.results import ContactPhase, Impact, Result, Status

README = Path(__file__).resolve().parents[1] / "README.md"
EPS = float(np.finfo(float).eps)
#: RK4's ladder N -> 2N contracts by at least 2^-3.8 (tests/reference: test_rk4_converges_with_order_4)
RK4_RHO = 2.0**-3.8
#: the engine libraries ``import mbxval`` must not import
HEAVY = ("mujoco", "pydrake", "exudyn", "pinocchio")


def readme_example() -> str:
    """The ```python blocks of the README's "Python API" section, joined."""
    text = README.read_text(encoding="utf-8")
    m = re.search(r"^## Python API\n(.*?)(?=^## )", text, flags=re.S | re.M)
    assert m, "README.md has no '## Python API' section"
    blocks = re.findall(r"^```python\n(.*?)^```", m.group(1), flags=re.S | re.M)
    assert blocks, "the README's Python API section has no ```python block"
    return "\n".join(blocks)


@pytest.mark.pinocchio
@pytest.mark.tight
def test_readme_example_runs(capsys):
    ns = {"__name__": "readme_example"}
    exec(compile(readme_example(), f"{README}:Python API", "exec"), ns)
    sc, runs, outcome, ds, checks, spec = (ns[k] for k in ("sc", "runs", "outcome", "ds", "checks", "spec"))
    # the edit reached every run, and the comparison found the calibrated case by its content
    assert sc.run.t_end == 10.0
    assert all(r.status is Status.SUCCESS and r.t_final == 10.0 for r in runs.values())
    assert outcome.passed, [p.reasons for p in outcome.pairs]
    assert outcome.pairs[0].derivation.case == "impacting-periodic|run.t_end=10"
    # the run's dataset: every sample, its impacts
    r = runs["pinocchio"]
    assert dict(ds.sizes) == {"t": r.t.size, "state": 6, "impact": len(r.impacts), "joint": 3,
                              "contact": 0, "force_sample": 0}
    assert len(r.impacts) == 3 and ds.attrs["engine"] == "pinocchio"
    # the comparison's dataset: every evaluated check within its tolerance, as the outcome says
    assert checks.sizes["engine"] == 1 and list(checks.check.values) == list(CHECKS)
    pin = checks.sel(engine="pinocchio")
    assert bool(pin.passed) and bool(pin.within.all())
    assert bool(pin.evaluated.sel(check=["state", "impact_time", "impacts_missed"]).all())
    pair = outcome.pairs[0]
    assert float(pin.error.sel(check="state")) == pair.max_state_error
    assert float(pin.tolerance.sel(check="state")) == pair.tolerances.state_tol
    assert str(pin.tolerance_kind.sel(check="state").item()) == "law"
    # the spectrum: Σλ = mean contraction rate to the variational RK4's law
    window = {"t_transient": 0.0, "t_end": 20 * sc.period}
    fine = mbxval.lyapunov_spectrum(mbxval.make_engine("reference", sc, steps_per_period=2 * sc.run.steps_per_period),
                                    method="variational", **window)
    assert spec.method == "variational" and spec.sum_rule_applies
    r1, r2 = spec.exponent_sum - spec.contraction_rate, fine.exponent_sum - fine.contraction_rate
    bound = abs(r1 - r2) / (1 - RK4_RHO) + 64 * EPS * np.abs(spec.exponents).sum()
    assert spec.exponent_sum == pytest.approx(spec.contraction_rate, abs=bound)
    assert "PASSED" in capsys.readouterr().out


def test_import_is_cheap():
    """``import mbxval`` and its ``__all__`` load no engine library (nor, lazily, NumPy)."""
    code = ("import json, sys, mbxval; mbxval.__all__; dir(mbxval); "
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
            f"{HEAVY + ('numpy', 'casadi', 'xarray')!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert json.loads(out.stdout) == []


def test_every_exported_name_resolves():
    assert len(set(mbxval.__all__)) == len(mbxval.__all__)
    for name in mbxval.__all__:
        assert getattr(mbxval, name) is not None, name
        assert name in dir(mbxval)
    assert mbxval.__version__ == version("mbxval")
    shipped = sorted(p.stem for p in (README.parent / "reference" / "scenarios").glob("*.toml"))
    assert sorted(mbxval.scenario_names()) == shipped and "smooth" in shipped
    # re-exported, not copied
    from mbxval.comparisons import studies
    from mbxval.comparisons.analysis.lyapunov import lyapunov_spectrum
    from mbxval.engines import make_engine
    assert mbxval.studies is studies and mbxval.bifurcation is studies.bifurcation
    assert mbxval.make_engine is make_engine and mbxval.lyapunov_spectrum is lyapunov_spectrum
    with pytest.raises(AttributeError, match="no attribute 'nonesuch'"):
        mbxval.nonesuch  # noqa: B018


def constructed_result() -> Result:
    """A result with two impacts (one double) and two contact phases, one with its wall forces."""
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 3.0, 31)
    x = rng.normal(size=(31, 6))
    impacts = (Impact(t=0.55, constraint=3, psi=rng.normal(size=3), dpsi_minus=rng.normal(size=3),
                      dpsi_plus=rng.normal(size=3)),
               Impact(t=1.25, constraint=1, psi=rng.normal(size=3), dpsi_minus=rng.normal(size=3),
                      dpsi_plus=rng.normal(size=3)))
    contacts = (ContactPhase(1.5, 2.0, 2, force_t=(1.5, 1.75, 2.0), force=(0.3, 0.2, 0.1)),
                ContactPhase(2.5, 2.75, 3))
    return Result(engine="constructed", t=t, x=x, impacts=impacts, t_final=3.0, x_final=x[-1],
                  status=Status.TIME_LIMIT, message="stopped at t=3", contacts=contacts,
                  stats={"steps": 300, "wall_time": 0.25}, provenance={"version": "1.0", "options": {"k": 2}})


def assert_holds(ds, r: Result) -> None:
    np.testing.assert_array_equal(ds.t.values, r.t)
    np.testing.assert_array_equal(ds.x.values, r.x)
    for i, name in enumerate(mbxval.STATE_NAMES):
        np.testing.assert_array_equal(ds.x.sel(state=name).values, r.x[:, i])
    np.testing.assert_array_equal(ds.x_final.values, r.x_final)
    np.testing.assert_array_equal(ds.impact_t.values, r.impact_times)
    np.testing.assert_array_equal(ds.impact_constraint.values, r.impact_constraints)
    for key in ("psi", "dpsi_minus", "dpsi_plus"):
        np.testing.assert_array_equal(ds[f"impact_{key}"].values, [getattr(i, key) for i in r.impacts])
    np.testing.assert_array_equal(ds.contact_t_start.values, [c.t_start for c in r.contacts])
    np.testing.assert_array_equal(ds.contact_t_end.values, [c.t_end for c in r.contacts])
    np.testing.assert_array_equal(ds.contact_constraint.values, [c.constraint for c in r.contacts])
    for k, c in enumerate(r.contacts):
        own = ds.contact_force_phase.values == k
        np.testing.assert_array_equal(ds.contact_force_t.values[own], c.force_t)
        np.testing.assert_array_equal(ds.contact_force.values[own], c.force)
    assert ds.attrs["engine"] == r.engine and ds.attrs["status"] == r.status.name
    assert ds.attrs["status_code"] == r.status.code and ds.attrs["message"] == (r.message or r.status.message)
    assert ds.attrs["t_final"] == r.t_final
    assert json.loads(ds.attrs["stats"]) == r.stats and json.loads(ds.attrs["provenance"]) == r.provenance


def test_result_to_xarray_holds_every_value(tmp_path):
    r = constructed_result()
    ds = r.to_xarray()
    assert_holds(ds, r)
    assert ds.sizes["force_sample"] == 3 and ds.sizes["contact"] == 2 and ds.sizes["impact"] == 2
    # NetCDF-writable, and read back the same
    ds.to_netcdf(tmp_path / "run.nc")
    with xr.open_dataset(tmp_path / "run.nc") as back:
        assert_holds(back.load(), r)
    # an engine's own run, impacts and all
    sc = mbxval.load_scenario("impacting-periodic", ["run.t_end=5"])
    run = mbxval.make_engine("reference", sc).simulate()
    assert len(run.impacts) >= 1
    assert_holds(run.to_xarray(), run)


@pytest.mark.parametrize("name", ["impacting-periodic", "unequal-rods-collapse"])  # non-dimensional, physical
def test_edits_reach_the_data_workers_rebuild_the_scenario_from(name):
    """``with_run`` and ``with_initial`` change the TOML data the worker processes build from as
    they change the fields (in the file's units: seconds and rad/s for a physical scenario)."""
    sc = mbxval.load_scenario(name)
    x0 = np.r_[sc.x0[:3], 0.5 * sc.x0[3:] + 0.1]  # the same angles (clear of the wall), other rates
    edited = sc.with_run(t_end=sc.t0 + 5.0, dt_out=0.25).with_initial(x0, t0=sc.t0)
    again = mbxval.load_scenario(edited.data)
    assert again.run.t_end == pytest.approx(edited.run.t_end, rel=4 * EPS)
    assert again.run.dt_out == pytest.approx(edited.run.dt_out, rel=4 * EPS)
    assert np.allclose(again.x0, edited.x0, rtol=4 * EPS, atol=0.0) and again.t0 == pytest.approx(sc.t0)


def test_compare_refuses_fields_its_workers_would_not_run():
    """A scenario whose fields were replaced behind its data would run another problem in the
    worker processes: refused."""
    import dataclasses
    sc = mbxval.load_scenario("impacting-periodic")
    sc = dataclasses.replace(sc, run=dataclasses.replace(sc.run, t_end=5.0))
    with pytest.raises(ValueError, match="fields differ from its data"):
        mbxval.compare(sc, engines=["reference"], workers=1)


def test_outcome_to_xarray_of_a_pair_that_could_not_be_compared(tmp_path):
    from mbxval.comparisons.runs.compare import ScenarioOutcome, _failed_pair
    sc = mbxval.load_scenario("smooth")
    out = ScenarioOutcome(scenario=sc, engines=["reference", "e"], reference="reference", results={},
                          run_errors={"e": "boom"}, spectra={}, spectrum_errors={},
                          pairs=[_failed_pair("e", "reference", "e failed: boom")], perturbed={},
                          scenarios_run={}, lambda1=None, lambda1_source="unknown", timings={})
    ds = out.to_xarray()
    assert dict(ds.sizes) == {"engine": 1, "check": len(CHECKS)}
    assert bool(ds.evaluated.any()) is False and bool(ds.passed.item()) is False
    assert ds.verdict.item() == "FAIL" and ds.reasons.item() == "e failed: boom"
    assert ds.attrs["passed"] == 0 and np.isnan(ds.attrs["lambda1"])
    ds.to_netcdf(tmp_path / "checks.nc")  # NetCDF-writable (strings, booleans)
    with xr.open_dataset(tmp_path / "checks.nc") as back:
        assert back.verdict.item() == "FAIL" and back.check.values.tolist() == list(CHECKS)
