"""The attractors part of the dynamics study: basin fractions, Table 1 spectra, the result's forms."""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from mbxval.comparisons.studies._execution import SweepOptions
from mbxval.comparisons.studies.dynamics import attractors as att
from mbxval.comparisons.studies.dynamics.basin_agreement import (
    FIGURE_FRACTIONS,
    binomial_se,
    bonferroni_k,
    compare_basins,
    compare_with_figure,
)
from mbxval.comparisons.studies.dynamics.dataset import from_dataset
from mbxval.comparisons.studies.dynamics.spectra import (
    ColumnTask,
    column_record,
    integration_error,
    sum_tolerance,
    tangent_reason,
)
from mbxval.comparisons.studies.sweeps.basins import basins
from mbxval.engines import engine_classes, make_engine, unavailable_reason
from mbxval.reference import load_scenario

SERIAL = SweepOptions(workers=1, progress=False)


def test_bonferroni_quantiles_and_binomial_error():
    # two-sided 5 % over m comparisons: the normal quantile at 1 - 0.025 / m
    assert bonferroni_k(1) == pytest.approx(1.95996, abs=1e-4)
    assert bonferroni_k(2) == pytest.approx(2.24140, abs=1e-4)
    assert bonferroni_k(3) == pytest.approx(2.39398, abs=1e-4)
    # Agresti-pooled p: 10/100 vs 10/100 -> p = 21/202
    p = 21 / 202
    assert binomial_se(10, 100, 10, 100) == pytest.approx(math.sqrt(p * (1 - p) * 0.02))
    with pytest.raises(ValueError, match="n_a, n_b"):
        binomial_se(0, 0, 1, 10)


def test_reference_basins_agree_with_the_committed_figures():
    """At 6 x 6 the reference's fractions are the committed 100 x 100 / 50 x 50 figures' within
    the binomial bound of the two grid sizes (k over the figure's attractors, the printed
    1 % rounding added); every attractor of the figure is found, and nothing else."""
    for fig, name in att.FIGURES.items():
        res = basins(load_scenario(name), resolution=6, settings=att.CELL_SETTINGS, run=SERIAL)
        rows = compare_with_figure(res, fig)
        assert len(rows) == len(FIGURE_FRACTIONS[fig]["attractors"])
        assert all(r["within"] for r in rows), rows
        assert len(res.attractors) == len(rows)
        assert res.failed == 0


@pytest.mark.skipif(unavailable_reason("pinocchio") is not None, reason="pinocchio not installed")
def test_pinocchio_and_reference_basins_agree_within_the_bound():
    """Two engines known to agree (Pinocchio, event-driven, and the reference) give the same
    attractors of Fig. 6a on a 3 x 3 grid, fractions within k·SE (family-wise 5 %); cells that
    differ are allowed (near basin boundaries) as long as the fractions agree.  The cells are
    checked from 20 periods on every 10 (the same rules for both engines: a smaller cost)."""
    sc = load_scenario(att.FIGURES["fig6a"])
    st = dataclasses.replace(att.CELL_SETTINGS, min_periods=20, chunk=10)
    ref = basins(sc, resolution=3, settings=st, run=SERIAL)
    pin = basins(sc, resolution=3, engine="pinocchio", settings=st, run=SERIAL)
    assert len(ref.attractors) == 3  # the three periodic solutions of Fig. 6a, even at 3 x 3
    cmp = compare_basins(pin, ref)
    a = cmp["agreement"]
    assert a["agrees"], a
    assert all(r["found"] for r in a["attractors"])
    assert not a["extra_attractors"]
    assert a["disagreeing_cells"] <= a["cells"]
    for r in a["attractors"]:
        assert abs(r["difference"]) <= r["bound"]


def test_chaotic_spectrum_sum_equals_mean_contraction():
    """Σλ = <tr A> (Eq. 29-35 with e = 1) on the hyperchaotic attractor, variational tangent.

    Tolerance: RK4 at h = 2π/1000 commits (hL)⁵/5! per step in ln det Φ, L ≤ 10 the spectral
    radius of A on the attractor, i.e. L⁵h⁴/120 ≈ 1.3e-6 per unit time, independent of the
    averaging time (the error accumulates linearly with it, and so does the average's
    denominator); QR round-off adds O(1e-14)."""
    sc = load_scenario("paper-q0750-hyperchaotic")
    eng = make_engine("reference", sc)
    x0 = eng.advance(sc.x0, 0.0, 200.0)
    rec = column_record(ColumnTask("5b/c", "reference", {}, x0=tuple(x0), t0=200.0,
                                   settle=2, periods=60))
    assert rec["status"] == "ok", rec
    s = rec["sum_check"]
    tol = integration_error(eng)
    assert tol == pytest.approx(10.0**5 * (sc.period / 1000) ** 4 / 120)
    assert s["tolerance"] == pytest.approx(sum_tolerance(type("S", (), {"method": "variational"}),
                                                         0.0, tol))
    assert abs(s["exponent_sum"] - s["contraction_rate"]) <= s["tolerance"]
    assert s["holds"]
    lam = np.array(rec["exponents"])
    assert lam.size == 7 and np.all(np.diff(lam) <= 0)
    assert lam[0] > 0  # chaotic: a positive exponent, beyond its error bar
    assert lam[0] > 2 * rec["error"][0]


def test_periodic_column_sum_rule_with_impacts():
    """Column 6b (4 impacts per period): ln|det M|/T equals the mean of tr A over the orbit,
    within the exponents' error bars plus twice the estimated quadrature error (the
    trapezoid on the smooth pieces between impacts, O(Δt²), estimated from half the points:
    3x its true size) plus the integration error (6 rtol / T at DOPRI5 rtol 1e-12)."""
    sc = load_scenario("paper-q07885-blue")
    rec = column_record(ColumnTask("6b", "reference", {}, x0=tuple(sc.x0), transient=300))
    assert rec["status"] == "ok", rec
    s = rec["sum_check"]
    assert rec["impacts_per_period"] == pytest.approx(4.0)
    assert s["holds"], s
    assert s["quadrature_error"] < 1e-3
    printed = np.array(rec["paper_bits"])
    # the printed column (bits) to its printed digits (4 decimals): 6b is reproduced exactly
    assert np.max(np.abs(np.array(rec["exponents_bits"]) - printed)) < 1e-4


def test_plan_names_the_measured_cost_and_the_missing_tangent():
    p = att.plan("reference", 10.0, quick=True)
    assert p.resolution is None and p.chaotic_periods is None and not p.periodic
    assert "10 s per period" in p.reasons["basins"]
    assert all(c in p.reasons for c in ("5d", "6b", "5b/c", "7a/b/c"))
    for name, cls in engine_classes().items():
        why = tangent_reason(name, impacting=True)
        if cls.capabilities.impacts == "stepped" and "variational" not in cls.capabilities.spectra:
            assert why and "stepped" in why
        assert tangent_reason(name, impacting=False) is None or not cls.capabilities.restart


def test_result_round_trips_through_json_and_netcdf(tmp_path):
    res = att.attractors("reference", quick=True, run=SERIAL)
    d = res.to_dict()
    assert json.loads(json.dumps(d)) == d  # plain JSON
    assert res.status == "ok", res.reasons
    assert set(d["basins"]) == {"fig5a", "fig6a"}
    for b in d["basins"].values():
        assert b["resolution"] == [att.MAX_RESOLUTION[True]] * 2
        assert b["agreement"]["agrees"] and b["agreement"]["disagreeing_cells"] == 0
        assert sum(b["fractions"].values()) == pytest.approx(1.0)
    assert [s["column"] for s in d["spectra"]] == ["5b/c", "5d", "6b", "6c", "6d", "7a/b/c"]
    brief = res.summary()
    assert json.loads(json.dumps(brief)) == brief
    assert all(c["sum_check"]["holds"] for c in brief["spectra"])
    ds = res.to_xarray()
    path = tmp_path / "attractors.nc"
    ds.to_netcdf(path)
    import xarray as xr
    with xr.open_dataset(path) as back:
        assert from_dataset(back) == d
        for i, s in enumerate(d["spectra"]):
            np.testing.assert_array_equal(back["exponents"].values[i], s["exponents"])
            assert back["column_status"].values[i] == s["status"]
        figs = list(back["figure"].values)
        for f in figs:
            rows = d["basins"][f]["agreement"]["attractors"]
            got = back["basin_fraction"].sel(figure=f).values[:len(rows)]
            np.testing.assert_array_equal(got, [r["fraction"] for r in rows])


def test_a_noisy_maps_chaotic_spectrum_needs_the_central_tangent(monkeypatch):
    """Siconos event-driven on 7a/b/c (the torus, from the reference's state at t_transient, as
    the study starts it), 100 periods: at the chaotic columns' tangent (``CHAOTIC_TANGENT``,
    central at 1e-5) its two most contracting exponents and Σλ agree with the reference's
    variational ones within a Bonferroni bound of their standard errors; at
    ``lyapunov_spectrum``'s default forward 1e-7 its map noise (δ/ε against the period's
    smallest stretch, 7e-4) costs it contraction: λ6 beyond the bound, Σλ above the
    reference's by more than their summed error bars."""
    from mbxval.comparisons.studies.dynamics import spectra
    engine = "siconos-event-driven"
    if unavailable_reason(engine):
        pytest.skip(unavailable_reason(engine))
    sc = load_scenario(spectra.CHAOTIC_COLUMNS["7a/b/c"])
    t0 = sc.lyapunov.t_transient
    x0 = tuple(make_engine("reference", sc).advance(sc.x0, sc.t0, t0).tolist())
    task = ColumnTask("7a/b/c", engine, {}, x0=x0, t0=t0, settle=2, periods=100)
    ref = column_record(dataclasses.replace(task, engine="reference"))
    assert ref["status"] == "ok", ref
    lam_r, err_r = np.array(ref["exponents"]), np.array(ref["error"])
    k = bonferroni_k(6, 0.01)

    def against_reference(rec):
        assert rec["status"] == "ok", rec
        lam, err = np.array(rec["exponents"]), np.array(rec["error"])
        z = np.abs(lam - lam_r) / np.hypot(np.maximum(err, 1e-4), np.maximum(err_r, 1e-4))
        return z, lam.sum() - lam_r.sum(), err.sum() + err_r.sum()
    z, dsum, bars = against_reference(column_record(task))
    assert np.all(z[4:] <= k) and abs(dsum) <= bars, (z, dsum, bars)
    monkeypatch.setattr(spectra, "CHAOTIC_TANGENT", {"eps": 1e-7, "scheme": "forward"})
    z, dsum, bars = against_reference(column_record(task))
    assert z[5] > k and dsum > bars, (z, dsum, bars)


def test_the_plan_keeps_the_chaotic_columns_least_before_the_basins():
    """A perturbation engine whose budget holds the chaotic columns' least (MIN_PERIODS at the
    central tangent's 13 runs a period) and a grid gets both, the grid from what the columns
    leave; with the columns' least alone, no grid."""
    cost = 0.01
    least = 2 * (att.MIN_PERIODS + att.SETTLE) * 13 * cost
    cell = 2 * 20.0 * cost
    small = att.MIN_RESOLUTION ** 2 * cell
    p = att.plan("pinocchio", cost, quick=False, shooting_cost=1e-9, periods_per_cell=20.0,
                 budget=least + small / 0.6 * 1.01)
    assert p.resolution == att.MIN_RESOLUTION and p.chaotic_periods >= att.MIN_PERIODS, p
    p = att.plan("pinocchio", cost, quick=False, shooting_cost=1e-9, periods_per_cell=20.0,
                 budget=least * 1.01)
    assert p.resolution is None and p.chaotic_periods >= att.MIN_PERIODS, p
