"""Recognising known attractors (early labels of basin cells, continuation points).

Synthetic section sequences whose answer follows from the construction, the
real reference engine on the paper's grids compared with the current rules
(``recurrence=False``: every cell run to its own classification), and the
invariants the recognition must keep: labels that do not depend on the
executor or on a resume, a period or impact change never masked.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mbxval.comparisons import studies
from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.reference import load_scenario
from mbxval.reference.geometry import state_distance
from mbxval.reference.scenario import scenario_from_params

GREEN_075 = "paper-q0750-green"
GREEN_07885 = "paper-q07885-green"
RS = studies.RecurrenceSettings()


def _from(sc, x0):
    """``sc`` started at ``x0`` (its parameters and integrator): for arithmetic floors."""
    return scenario_from_params(sc.params, x0, run={"integrator": sc.run.integrator,
                                                    "steps_per_period": sc.run.steps_per_period,
                                                    "t_end": sc.run.t_end}, name="cell")


def on_cycle_within(sc, section) -> float:
    """How far the last point of a section approaching a stable period-1 cycle may still be
    from it: |x - x*| <= |P(x) - x| / (1 - ρ) at its first point (ρ the largest multiplier
    modulus, Floquet), carried k periods on by ρ^k: d1 ρ^k / (1 - ρ), k = len(section) - 1."""
    from mbxval.comparisons.analysis.table1 import floquet_exponents
    lam, *_ = floquet_exponents(sc.params, sc.x0)
    rho = float(np.exp(np.max(lam) * sc.period))
    d1 = float(state_distance(section[1], section[0]))
    return d1 * rho ** (len(section) - 1) / (1 - rho)


def _quiet(**kw) -> studies.SweepOptions:
    return studies.SweepOptions(progress=False, **kw)


# ------------------------------------------------------------- synthetic ----

def test_recogniser_needs_consecutive_periods_the_cycle_phase_and_its_impacts():
    rng = np.random.default_rng(3)
    a, b = rng.uniform(-1, 1, (2, 6))
    b[0] = a[0] + 1.0  # the two cycle points are far apart (1 >> radius)
    # a period-2 cycle with one impact per period: 2 per cycle
    cyc = studies.KnownAttractor("periodic", (tuple(a), tuple(b)), 1.0, period=2)
    near = 0.5 * RS.radius

    def run(points, impacts):
        rec = studies.Recogniser([cyc], RS)
        return [rec.feed(x, n) for x, n in zip(points, impacts)], rec

    alternating = [(a if k % 2 == 0 else b) + near * rng.uniform(-1, 1, 6) for k in range(12)]
    got, rec = run(alternating, [1] * 12)
    # recognised after `consecutive` points in a row (at least a cycle between first and last)
    assert got.index(0) == RS.consecutive - 1 and rec.recognised == 0
    # the cycle as detect_period gives it: the last row is the phase of the last point fed
    assert np.allclose(rec.cycle_at()[-1], a if (RS.consecutive - 1) % 2 == 0 else b)
    assert np.allclose(rec.cycle_at(1)[-1], b if (RS.consecutive - 1) % 2 == 0 else a)
    # other impacts than the cycle's (none, or twice as many): not this attractor
    assert run(alternating, [0] * 12)[0] == [None] * 12
    assert run(alternating, [2] * 12)[0] == [None] * 12
    # the impacts of the period that ends at the first point came from outside: not counted
    assert run(alternating, [5] + [1] * 11)[0].index(0) == RS.consecutive - 1
    # near the cycle's points but not in its order: not recognised
    assert run([a + 0 * near] * 12, [1] * 12)[0] == [None] * 12
    # one point outside the neighbourhood starts the count again
    broken = list(alternating)
    broken[2] = broken[2] + 2 * RS.radius
    assert run(broken, [1] * 12)[0].index(0) == 3 + RS.consecutive - 1
    # a non-periodic attractor: its net, impacts or none as it has
    cloud = rng.uniform(-0.3, 0.3, (40, 6))
    net = studies.KnownAttractor("non-periodic", tuple(map(tuple, cloud)), 4.2)
    walk = [cloud[rng.integers(40)] + near * rng.uniform(-1, 1, 6) for _ in range(8)]
    rec = studies.Recogniser([net, cyc], RS)
    assert [rec.feed(x, 4) for x in walk].index(0) == RS.consecutive - 1
    assert rec.cycle_at() is None
    rec = studies.Recogniser([net], RS)
    assert [rec.feed(x, 0) for x in walk] == [None] * 8


def test_seed_waves_partition_the_grid_coarse_first():
    for shape, stride in (((12, 12), 8), ((5, 7), 4), ((1, 1), 8), ((6, 6), 1)):
        waves = studies.seed_waves(shape, stride)
        flat = [k for w in waves for k in w]
        assert sorted(flat) == list(range(shape[0] * shape[1]))  # every cell once
        assert all(w == sorted(w) and w for w in waves)  # grid order, none empty
        first = [k for k in range(shape[0] * shape[1])
                 if (k // shape[1]) % stride == 0 and (k % shape[1]) % stride == 0]
        assert waves[0] == first
    assert len(studies.seed_waves((12, 12), 8)) == 4  # strides 8, 4, 2, 1


# -------------------------------------------------------- basins: engine ----

def test_recurrence_labels_agree_with_the_current_rules_on_fig6a():
    sc = load_scenario(GREEN_07885)
    kw = dict(resolution=(12, 12), run=_quiet(workers=2))
    new = studies.basins(sc, settings=studies.BasinSettings(exponent_periods=0), **kw)
    old = studies.basins(sc, settings=studies.BasinSettings(exponent_periods=0, recurrence=False),
                         **kw)
    tol = studies.ClassifySettings().match_tol
    ta, tb = {a.id: a for a in new.attractors}, {a.id: a for a in old.attractors}
    la, lb = np.asarray(new.labels).ravel(), np.asarray(old.labels).ravel()
    same = [i == j if min(i, j) < 0 else studies.same_attractor(ta[i], tb[j], tol)
            for i, j in zip(la, lb)]
    assert sum(same) >= len(same) - 1  # >= 99 % of 144 cells: all, or all but one
    assert np.array_equal(la == studies.INFEASIBLE, lb == studies.INFEASIBLE)
    # the three periodic solutions of Fig. 6a, with basins of the same size
    big = lambda r: sorted((a.period, round(a.impacts_per_period), a.cells)  # noqa: E731
                           for a in r.attractors if a.cells > 1)
    assert [x[:2] for x in big(new)] == [(1, 0), (1, 2), (1, 4)] == [x[:2] for x in big(old)]
    assert all(abs(x[2] - y[2]) <= 1 for x, y in zip(big(new), big(old)))
    # recognised cells stopped before the current rules can confirm anything (two checks,
    # min_periods and one chunk later); those that were not ran by the current rules
    st = studies.BasinSettings()
    assert new.mean_periods_per_cell < st.min_periods < old.mean_periods_per_cell


def test_recurrence_labels_do_not_depend_on_the_executor_or_a_resume(tmp_path):
    """q1 = 0.75 (Fig. 5a): hyperchaos and the green orbit; a known non-periodic attractor is
    recognised by the net of its section points."""
    sc = load_scenario(GREEN_075)
    st = studies.BasinSettings(exponent_periods=0)
    store = tmp_path / "cells.jsonl"
    serial = studies.basins(sc, resolution=(8, 8), settings=st, run=_quiet(workers=1))
    par = studies.basins(sc, resolution=(8, 8), settings=st, run=_quiet(workers=2, store=store))
    assert par.labels == serial.labels
    assert [(a.kind, a.cells, a.cycle) for a in par.attractors] == \
        [(a.kind, a.cells, a.cycle) for a in serial.attractors]
    assert par.mean_periods_per_cell == serial.mean_periods_per_cell
    kinds = {a.kind for a in serial.attractors}
    assert kinds == {"periodic", "non-periodic"}
    # an interrupted sweep: the first 20 finished cells kept (whatever wave they are of)
    lines = store.read_text().splitlines()
    store.write_text("\n".join(lines[:21]) + "\n")
    resumed = studies.basins(sc, resolution=(8, 8), settings=st,
                             run=_quiet(workers=2, store=store, resume=True))
    assert resumed.sweep.reused == 20 and resumed.labels == serial.labels
    # cells recognised as the non-periodic attractor: labelled with it, far fewer periods
    cells = [studies.BasinCell.from_dict(json.loads(line)["record"])
             for line in store.read_text().splitlines()[1:]]
    rec = [c for c in cells if c.how == "recurrence" and c.kind == "non-periodic"]
    own = [c for c in cells if c.how != "recurrence" and c.kind == "non-periodic"]
    assert rec and own and all(c.points for c in own) and not any(c.points for c in rec)
    assert max(c.periods_run for c in rec) < st.settle_periods <= min(c.periods_run for c in own)


@pytest.mark.tight
def test_a_cell_near_no_known_attractor_runs_the_current_rules():
    """Watching costs engine calls of other lengths, never another classification."""
    sc = load_scenario(GREEN_075)
    far = studies.KnownAttractor("periodic", ((3.0, 3.0, 3.0, 9.0, 9.0, 9.0),), 0.0, period=1)
    for x0 in ((0.0, 1.92, 1.93, 0.0, 0.0, 0.0), tuple(sc.x0)):  # hyperchaotic, green
        cells = [studies.basin_cell(studies.CellTask(
            scenario=sc, x0=x0, settings=studies.BasinSettings(recurrence=r), known=known))
            for r, known in ((False, ()), (True, (far,)))]
        old, new = cells
        assert (new.kind, new.period, new.how, new.periods_run, new.impacts_per_period) == \
            (old.kind, old.period, old.how, old.periods_run, old.impacts_per_period)
        # the spans start at other multiples of T: round-off apart, which hyperchaos grows
        # (λ1 ≈ 0.04 per unit time over 120 periods: by ~e^30) and a stable orbit does not:
        # FLOOR_SAFETY × the run's arithmetic floor
        if new.kind == "periodic":
            run = dict(t_end=sc.t0 + new.periods_run * sc.period, dt_out=0.0)
            floor = arithmetic_spread(_from(sc, x0), **run)["x_final"]
            assert state_distance(new.x_final, old.x_final) <= FLOOR_SAFETY * floor
        # a non-periodic cell carries the net of its section points, spaced radius / 2
        if new.kind == "non-periodic":
            net = np.asarray(new.points)
            assert old.points is None and len(net) > 1
            d = state_distance(net[:, None], net[None])
            assert d[~np.eye(len(net), dtype=bool)].min() >= RS.radius / 2


# ---------------------------------------------------------- continuation ----

@pytest.mark.tight
def test_a_run_stops_once_settled_on_the_reference_cycle_and_only_then():
    """The green orbit of q1 = 0.7885 from a state on it: it settles at once on its own cycle,
    never on one with other impacts, another period or another place."""
    sc = load_scenario(GREEN_07885)
    eng = studies.make_study_engine("reference", sc)
    x0 = np.asarray(sc.x0, float)
    kw = dict(transient_periods=50, periods=100)
    plain = studies.run_section(eng, x0, **kw)
    assert not plain.recognised and plain.t_final / sc.period >= 50 + 60

    def ref(cycle, impacts=0.0, period=1):
        return studies.KnownAttractor("periodic", tuple(map(tuple, cycle)), impacts, period)

    on = studies.run_section(eng, x0, reference=ref([x0]), recurrence=RS, **kw)
    assert on.recognised and on.t_final / sc.period <= 20
    assert studies.classify_section(on.section).period == 1 and on.impacts == 0
    # the same cycle: the same engine's discrete cycle, the early stop still approaching it (the
    # plain run's 150 periods are on it): within the approach's geometric tail, plus the floor
    floor = arithmetic_spread(_from(sc, x0), t_end=plain.t_final, dt_out=0.0)["x_final"]
    assert state_distance(on.section[-1], plain.section[-1]) <= (
        on_cycle_within(sc, on.section) + on_cycle_within(sc, plain.section) + FLOOR_SAFETY * floor)
    shifted = x0.copy()
    shifted[3] += 2 * RS.radius
    for other in (ref([x0], impacts=2.0),  # another impact count (a grazing)
                  ref([x0, x0], period=2),  # another period (a period halving)
                  ref([shifted])):  # another cycle (a jump)
        run = studies.run_section(eng, x0, reference=other, recurrence=RS, **kw)
        # not recognised: the current rules' run, sampled the same (spans of other lengths)
        assert not run.recognised and run.t_final == plain.t_final
        assert run.section.shape == plain.section.shape
        # spans of other lengths on a stable cycle: round-off apart (FLOOR_SAFETY × the floor)
        floor = arithmetic_spread(_from(sc, x0), t_end=plain.t_final, dt_out=0.0)["x_final"]
        assert np.abs(run.section - plain.section).max() <= FLOOR_SAFETY * floor


def test_continuation_with_recurrence_keeps_every_classification():
    sc = load_scenario(GREEN_07885)

    def diagram(recurrence):
        return studies.bifurcation(
            sc, lo=0.7870, hi=0.7885, points=4, seeds=[sc.x0], directions=("down",),
            settings=studies.BifurcationSettings(transient=50, first_transient=60, periods=100,
                                                 recurrence=recurrence),
            run=_quiet(workers=1))

    new, old = diagram(True), diagram(False)
    assert [p.recognised for p in new.points] == [True, True, True, False]  # sorted by value
    assert not any(p.recognised for p in old.points)
    for p, q in zip(new.points, old.points):
        assert (p.kind, p.period, p.impacts_per_period) == (q.kind, q.period, q.impacts_per_period)
        assert len(p.section) < len(q.section) if p.recognised else p.section == q.section
        assert state_distance(p.section[-1], q.section[-1]) < 1e-5
    assert [t.kind for t in new.transitions] == [t.kind for t in old.transitions]


@pytest.mark.parametrize("field, value", [("radius", 0.0), ("consecutive", 1), ("span", 0),
                                          ("seed_stride", 6), ("net_points", 0)])
def test_recurrence_settings_name_the_bad_parameter(field, value):
    with pytest.raises(ValueError, match=field):
        studies.RecurrenceSettings(**{field: value})


def test_settings_record_the_recurrence():
    on, off = studies.BasinSettings(), studies.BasinSettings(recurrence=False)
    assert on.cell_settings()["recurrence"]["radius"] == RS.radius
    assert "recurrence" not in off.cell_settings()  # the current rules' stores stay valid
    assert math.isclose(on.recognition.radius, studies.ClassifySettings().match_tol)
