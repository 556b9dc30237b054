"""Each engine's error from its own declared law, a posteriori, and the bounds of the contact
rule's tests that follow from it (tests/engines/test_contact_rule.py): one rule for every
engine, the engine's own numbers in it.

* An engine's error law (:meth:`mbxval.engines.Engine.error_law`): error ≈ C s^p in one setting
  s.  Its error at s is estimated from the same run at finer settings of that law, the way the
  tests of the reference and of the oracle do (tests/reference/test_oracle.py):

  - error-controlled (s a tolerance, rtol or accuracy, ladder 10): τ against τ/100; the
    global error scales like τ^q with q >= 0.7 (a ratio of at least 100^0.7 = 25 per factor 100:
    test_dopri5_tolerance_proportionality, test_oracle_tolerance_proportionality), so
    error(τ) <= E + error(τ)/25, i.e. error(τ) <= 25/24 E (:data:`ADAPTIVE_FACTOR`);
  - a fixed step of order p (ladder r = 2): s, s/r, s/r², E1 = |q(s) - q(s/r)|, E2 = |q(s/r) -
    q(s/r²)|; the ladder contracts at its local order q = log_r(E1 / E2) (at an impact
    accumulation, or in a held phase discretised otherwise, not yet p), taken 0.2 lower and at
    most p - 0.2 (the pre-asymptotic bend test_rk4_converges_with_order_4 allows RK4: order
    3.8), ρ = r^-(min(q, p) - 0.2), so error(s) <= E1 / (1 - ρ), the geometric tail; asserted:
    ρ <= 1/r (a real convergence), unless both differences are at the quantity's round-off
    (then they are the error).

* The engine's model against the reference model: AGREE(E), the largest relative tolerance
  the crosscheck holds its family's model probes to for the mass matrix, the gaps, their
  gradients and the impact map (:func:`mbxval.comparisons.analysis.crosscheck.tolerance`; 0 for
  the reference engine, whose model is the reference model).

* The contact rule's bounds of an engine on a scenario (:class:`Bounds`, :func:`check_phase`,
  :func:`force_bounds`), from those two: as tests/engines/test_contact_rule.py's docstring
  states them.
"""
from __future__ import annotations

import functools

import numpy as np
from contact_formulas import VELOCITY_TOL, held_kkt, terms

from mbxval.comparisons.analysis.crosscheck import tolerance as crosscheck_tolerance
from mbxval.engines import engine_classes, make_engine
from mbxval.engines.plumbing import COMMON_OPTIONS
from mbxval.reference import load_scenario

EPS = float(np.finfo(float).eps)
#: DOP853 / DOPRI5 / LSODAR at rtol τ against τ/100: error(τ) <= 25/24 |run(τ) - run(τ/100)|
ADAPTIVE_FACTOR = 25 / 24
#: DOPRI5 at rtol τ against τ/10 (the reference's CONVERGED_CHECK against CONVERGED):
#: error(τ) <= E / (1 - 10^-0.7)
DECADE_FACTOR = 1 / (1 - 10**-0.7)
#: a fixed step's ladder: its local order, less this (RK4: at most 3.8; module docstring)
ORDER_SLACK = 0.2
#: the Delassus matrices' condition at the held and impact states of the contact rule's tests
#: is below this (checked where it is used)
KAPPA = 10.0
#: the model quantities a contact computation uses (the crosscheck's names)
MODEL_QUANTITIES = ("mass_matrix", "gaps", "gap_gradients", "impact")


@functools.cache
def scenario(name: str, sets: tuple = ()):
    return load_scenario(name, list(sets))


def option(engine, key: str):
    """An engine option as the engine runs it: given, else the common set's default (the
    scenario's ``[run]`` where the common set says so)."""
    value = engine.options.get(key)
    if value is not None:
        return value
    default = COMMON_OPTIONS[key].default
    return getattr(engine.scenario.run, key) if default == "run" else default


@functools.cache
def agreement(name: str) -> float:
    """AGREE(E): the crosscheck tolerance of engine ``name``'s model (module docstring)."""
    cls = engine_classes()[name]
    if not cls.probe_family:
        return 0.0
    probes = cls.model_probes(scenario("two-point-contact").physical)
    return max(crosscheck_tolerance(p, q) for p in probes for q in MODEL_QUANTITIES if q in p.quantities)


def controlled(law) -> bool:
    """An error-controlled law (a tolerance), else a fixed step."""
    return law.setting in ("rtol", "accuracy")


def ladder_values(law) -> tuple:
    """The law's setting and its finer ones the estimate runs: τ, τ/100 or s, s/r, s/r²."""
    r = law.ladder if law.order > 0 else 1.0 / law.ladder
    return (law.value, law.value / r**2) if controlled(law) else (law.value, law.value / r, law.value / r**2)


def law_error(law, values, noise: float = 0.0, what: str = "") -> float:
    """The error of ``values[0]`` (a quantity at the law's setting) from the same quantity at
    the finer settings of :func:`ladder_values` (module docstring); ``noise``: the quantity's
    round-off."""
    qs = [np.asarray(v, float) for v in values]
    e1 = float(np.abs(qs[0] - qs[1]).max(initial=0.0))
    if controlled(law):
        return ADAPTIVE_FACTOR * e1
    e2 = float(np.abs(qs[1] - qs[2]).max(initial=0.0))
    if max(e1, e2) <= noise:
        return max(e1, e2)
    measured = e2 / e1 if e1 > 0 else np.inf
    rho = max(measured * law.ladder**ORDER_SLACK, law.ladder ** -(law.order - ORDER_SLACK))
    assert rho <= 1 / law.ladder, (f"{what}: the {law.line} ladder does not converge: differences "
                                   f"{e1:.3g}, {e2:.3g} (ratio {rho:.3g})")
    return e1 / (1 - rho)


@functools.cache
def law_of(name: str, sc_name: str, sets: tuple = ()):
    return make_engine(name, scenario(sc_name, sets)).error_law()


@functools.cache
def _run(name: str, sc_name: str, sets: tuple, options: tuple, simulate: tuple):
    return make_engine(name, scenario(sc_name, sets), **dict(options)).simulate(**dict(simulate))


def run(name: str, sc_name: str, sets: tuple = (), options: dict | None = None, **simulate):
    """One run (cached for the module: the tests share them)."""
    return _run(name, sc_name, sets, tuple(sorted((options or {}).items())), tuple(sorted(simulate.items())))


def ladder(name: str, sc_name: str, sets: tuple = (), options: dict | None = None, **simulate):
    """(law, runs): engine ``name`` at its law's setting (its defaults) and at the finer ones."""
    law = law_of(name, sc_name, sets)
    return law, [run(name, sc_name, sets, {**(options or {}), **law.options_at(v)}, **simulate)
                 for v in ladder_values(law)]


def same_discretisation(a, b) -> bool:
    """Two laws of the same scheme on the same setting (the same line, setting, value and
    order): the two engines solve the same discrete problem, and their truncation errors are
    the same -- they differ by round-off and their event locators only (free flight: a held
    phase may be discretised otherwise)."""
    return (a.line, a.setting, a.value, a.order) == (b.line, b.setting, b.value, b.order)


# ------------------------------------------------- the contact rule's bounds of an engine --
def force_tol(name) -> float:
    """Forces and impact velocities through the Delassus matrix of the engine's model, relative."""
    return KAPPA * (agreement(name) + 100 * EPS)


def velocity_tol(name) -> float:
    return max(VELOCITY_TOL, force_tol(name))


def conversion_roundoff(x) -> float:
    """ψ̇⁻ through the engine's coordinate conversions and back: 16 EPS of |ψ̇|."""
    return 16 * EPS * max(1.0, np.abs(x[3:]).max())


def rest_tol(x) -> float:
    """The reference driver's definition of a point at rest, 1e-12 (1 + |ψ̇|_1)."""
    return 1e-12 * (1.0 + np.abs(x[3:]).sum())


def rate_bound(sc, x, err) -> float:
    """|ḣ| a held point may show: the rest definition plus (Σ|∇h| + Σλ|ψ̇|) × the states' error."""
    _, _, G, _, _, _ = terms(sc, x, 0.0)
    lam = np.array([1.0, sc.params.lambda2, sc.params.lambda3])
    return rest_tol(x) + (np.abs(G).sum(axis=1).max() + lam.sum() * np.abs(x[3:]).max()) * err


class Bounds:
    """Engine ``name``'s bounds on scenario ``sc_name`` (test_contact_rule.py's docstring), from its ladder of
    runs (``simulate``: their t_end, dt_out); err_x the states' error over the samples held in
    every run (where the held rates are judged)."""

    def __init__(self, name, sc_name, sets=(), **simulate):
        self.name, self.sc = name, scenario(sc_name, sets)
        self.law, self.runs = ladder(name, sc_name, sets, **simulate)
        eng = make_engine(name, self.sc)
        self.gap, self.event_tol = option(eng, "gap_tol"), option(eng, "event_tol")
        self.force = force_tol(name)
        assert all(np.array_equal(r.t, self.res.t) for r in self.runs)
        assert all([c.constraint for c in r.contacts] == [c.constraint for c in self.res.contacts]
                   for r in self.runs)
        held = np.zeros(self.res.t.size, bool)  # the samples inside a phase in every run
        for i in range(len(self.res.contacts)):
            held |= np.logical_and.reduce([(self.res.t > r.contacts[i].t_start) & (self.res.t < r.contacts[i].t_end)
                                           for r in self.runs])
        self.err_x = law_error(self.law, [r.x[held] for r in self.runs], what=f"{name}: held states")

    @property
    def res(self):
        return self.runs[0]

    def rate(self, x) -> float:
        return rate_bound(self.sc, x, self.err_x)

    def release(self, phase) -> float:
        """|λ| allowed at a release located to event_tol: |dλ/dt| event_tol (dλ/dt from the last
        samples before it) plus the force tolerance."""
        (t1, t2), (y1, y2) = phase.force_t[-3:-1], phase.force[-3:-1]
        return abs((y2 - y1) / (t2 - t1)) * self.event_tol + self.force


def check_phase(b: Bounds, res, phase, rows_at) -> dict:
    """Along a phase of ``res``: the gap held at 0, λ >= 0, samples at the start, the end and
    every grid time inside, the points not held off the wall or not pressed into it; returns
    the force's relative discrepancy from the KKT solve at the engine's states, per grid time."""
    sc, k = b.sc, phase.constraint - 1
    ft, f = np.asarray(phase.force_t), np.asarray(phase.force)
    assert ft[0] == phase.t_start and ft[-1] == phase.t_end
    assert np.all(np.diff(ft) >= 0) and np.all(f >= -b.force * max(1.0, np.abs(f).max()))
    inside = (res.t > phase.t_start) & (res.t < phase.t_end)
    assert inside.sum() > 10 and set(res.t[inside]) <= set(ft)
    out = {}
    for t, x in zip(res.t[inside], res.x[inside]):
        rows = rows_at(t)
        M, _, G, _, h, hd = terms(sc, x, t)
        assert abs(h[k]) <= b.gap and abs(hd[k]) <= b.rate(x), (t, h[k], hd[k])
        assert np.linalg.cond(G[rows] @ np.linalg.solve(M, G[rows].T)) <= KAPPA   # the tolerances' premise
        _, lam, hdd = held_kkt(sc, x, t, rows)
        assert np.all(lam >= 0.0)
        for j in set(range(3)) - set(rows):
            assert h[j] > 0.0 or hdd[j] >= 0.0   # off the wall, or at rest and not pressed
        i = int(np.flatnonzero(ft == t)[0])
        out[float(t)] = (f[i] - lam[rows.index(k)]) / max(1.0, np.abs(lam).max())
    return out


def force_bounds(b: Bounds, pick) -> list[tuple[float, float]]:
    """Per phase of ``pick(res)`` -> [(phase, rows_at)]: (the largest relative discrepancy of its
    force from the KKT solve at the engine's states, its bound), the bound the force tolerance
    plus the discrepancy's own error from the engine's law (module docstring), over the grid
    times all the ladder's runs share (:func:`check_phase` on every run)."""
    per_run = [[check_phase(b, r, ph, rows) for ph, rows in pick(r)] for r in b.runs]
    out = []
    for i, first in enumerate(per_run[0]):
        common = sorted(set.intersection(*(set(p[i]) for p in per_run)))
        assert len(common) > 10
        disc = law_error(b.law, [[p[i][t] for t in common] for p in per_run], noise=b.force,
                         what=f"{b.name}: forces")
        out.append((max(abs(v) for v in first.values()), b.force + disc))
    return out
