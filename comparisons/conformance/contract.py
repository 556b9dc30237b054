"""The engine protocol's contract, checked on any registered engine (what every engine promises).

Each check takes the :class:`Context` (the engine's name and class, two short scenarios) and
returns nothing when the engine conforms, raises :class:`Skip` when the check does not apply
(an engine without a wall model on a wall scenario, ...) and raises ``AssertionError`` with
the reason when it does not conform.  The numbers a check holds an engine to are derived: the
same computation twice is equal to round-off; two integrations of one trajectory differ by the
engine's own error, estimated from its law's ladder (the run at its setting against the run one
ladder step finer, Richardson's factor 1/(1 - r^-p)); both plus the case's arithmetic floor.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Skip", "Context", "CONTRACT", "self_estimate"]

#: states and times of the contract's runs are O(1): "equal" computations agree to this
ROUNDOFF = 64 * float(np.finfo(float).eps)


class Skip(Exception):
    """The check does not apply to this engine (the message says why)."""


@dataclass
class Context:
    """What the checks share: the engine, its class and two short scenarios."""

    engine: str
    cls: type
    smooth: object = None
    wall: object = None
    cache: dict = field(default_factory=dict)

    def build(self, scenario, **options):
        return self.cls(scenario, **options)


def self_estimate(ctx: Context, scenario, t_end: float) -> float:
    """The engine's own error at t_end from its law's ladder: |x(s) - x(s/r)| / (1 - r^-|p|)."""
    key = ("estimate", scenario.name, t_end)
    if key not in ctx.cache:
        eng = ctx.build(scenario)
        law = eng.error_law()
        finer = ctx.build(scenario, **law.options_at(law.ladder_values()[2]))
        a = eng.advance(scenario.x0, scenario.t0, t_end)
        b = finer.advance(scenario.x0, scenario.t0, t_end)
        r = law.ladder ** abs(law.order)
        ctx.cache[key] = float(np.abs(a - b).max()) / (1.0 - 1.0 / r)
    return ctx.cache[key]


def _floor(ctx: Context, scenario, t_end: float) -> float:
    from ..runs.calibrate import arithmetic_spread
    key = ("floor", scenario.name, t_end)
    if key not in ctx.cache:
        ctx.cache[key] = arithmetic_spread(scenario, t_end=t_end, dt_out=0.0)["x_final"]
    return ctx.cache[key]


# ----------------------------------------------------------------------- declarations --

def declares(ctx: Context) -> None:
    """Name, capabilities (also at the dynamics study's options), version, error laws and (for a
    compliant wall) a contact duration, and an engine built at each rung of its dynamics ladder
    (``dynamics_rung``: the setting at that value among its options)."""
    from mbxval.engines import Capabilities, ErrorLaw
    cls = ctx.cls
    assert cls.name == ctx.engine, f"registered as {ctx.engine!r} but its class says name = {cls.name!r}"
    assert isinstance(cls.capabilities, Capabilities), "capabilities: not a Capabilities"
    v = cls.version()
    assert isinstance(v, str) and v.strip(), f"version(): expected a non-empty string, got {v!r}"
    for sc in (ctx.smooth, ctx.wall):
        eng = ctx.build(sc)
        law = eng.error_law()
        assert isinstance(law, ErrorLaw), f"error_law() on {sc.name}: not an ErrorLaw"
        assert law.value > 0 and math.isfinite(law.order) and law.order != 0
        opts = law.options_at(law.ladder_values()[2])
        assert math.isclose(law.value_of(opts), law.ladder_values()[2], rel_tol=0.5), \
            f"error law {law.line}: options_at does not run the setting asked for"
        assert math.isclose(ctx.build(sc, **opts).error_law().value, law.value_of(opts), rel_tol=1e-9), \
            f"error law {law.line}: the engine built at options_at reports another setting"
    dyn = cls.capabilities_at(dict(cls.dynamics_options))
    assert isinstance(dyn, Capabilities), "capabilities_at(dynamics_options): not a Capabilities"
    assert ctx.build(ctx.wall, **cls.dynamics_options).capabilities == dyn, \
        "an engine built at its dynamics_options must carry capabilities_at(those options)"
    ladder = cls.dynamics_compliance or cls.compliance
    for value in (ladder[1] if ladder else ()):
        rung = cls.dynamics_rung(value)
        assert rung.get(ladder[0]) == value, \
            f"dynamics_rung({value:g}): expected {ladder[0]} = {value:g} among its options, got {rung!r}"
        ctx.build(ctx.wall, **{**cls.dynamics_options, **rung})
    compliant = bool(set(cls.capabilities.contact) & {"penalty", "soft"})
    d = ctx.build(ctx.wall).contact_duration(1.0)
    if compliant or cls.capabilities.impacts == "stepped":
        assert d is not None and math.isfinite(d) and d > 0, \
            f"contact_duration: a compliant or time-stepping wall must say how long a contact lasts, got {d!r}"
    assert ctx.build(ctx.smooth).contact_duration(1.0) is None, "contact_duration without a wall: expected None"


def options(ctx: Context) -> None:
    """An unknown option and a bad value are errors naming the engine and the option."""
    from mbxval.engines.plumbing import EngineOptionError
    for bad, word in (({"no_such_option": 1}, "no_such_option"), ({"wall_clock_limit": "soon"}, "wall_clock_limit"),
                      ({"wall_clock_limit": -1.0}, "wall_clock_limit")):
        try:
            ctx.build(ctx.smooth, **bad)
        except EngineOptionError as exc:
            msg = str(exc)
            assert ctx.engine in msg and word in msg, f"{bad}: the message {msg!r} names not both"
        else:
            raise AssertionError(f"{bad}: accepted")


# ------------------------------------------------------------------------------- runs --

def simulate(ctx: Context) -> None:
    """A run: the Result's engine, grid, shapes, finite samples, status and final state."""
    from mbxval.engines import output_grid
    from mbxval.reference.results import Status
    sc = ctx.smooth
    t_end, dt = sc.t0 + math.pi, math.pi / 10
    res = ctx.build(sc).simulate(t_end=t_end, dt_out=dt)
    assert res.engine == ctx.engine, f"Result.engine {res.engine!r}"
    grid = output_grid(sc.t0, t_end, dt)
    assert res.t.shape == grid.shape and np.abs(res.t - grid).max() <= ROUNDOFF * max(1.0, t_end), \
        "samples not on the output grid"
    assert res.x.shape == (grid.size, 6) and np.all(np.isfinite(res.x)), "samples: shape or non-finite"
    assert res.status is Status.SUCCESS and abs(res.t_final - t_end) <= ROUNDOFF * max(1.0, t_end)
    assert np.abs(res.x_final - res.x[-1]).max() <= ROUNDOFF * max(1.0, np.abs(res.x[-1]).max()), \
        "x_final is not the last sample"


def bad_starts(ctx: Context) -> None:
    """A non-finite state, a run backwards in time and (with a wall) a start inside it are errors."""
    from mbxval.reference.results import SimulationError
    eng = ctx.build(ctx.smooth)
    for x0, t1, what in (([0.1, 0.2, 0.3, math.inf, 0, 0], 1.0, "a non-finite state"),
                         (ctx.smooth.x0, -1.0, "t_end < t0")):
        try:
            eng.run(x0, 0.0, [max(t1, 0.0)], t1)
        except SimulationError:
            continue
        raise AssertionError(f"{what}: accepted")
    deep = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # hanging straight down: every point below η?
    from mbxval.reference.geometry import gaps
    if np.min(gaps(ctx.wall.params, deep)) < -1e-3:
        try:
            ctx.build(ctx.wall).run(deep, 0.0, [0.1], 0.1)
        except (SimulationError, ValueError):
            return
        raise AssertionError("a start inside the wall: accepted")


def wall_clock(ctx: Context) -> None:
    """A run longer than its wall-clock limit stops with TIME_LIMIT, naming the engine, promptly."""
    import time

    from mbxval.reference.results import Status
    sc = ctx.wall
    eng = ctx.build(sc, wall_clock_limit=0.05)
    start = time.perf_counter()
    res = eng.simulate(t_end=sc.t0 + 1e5, dt_out=10.0)
    took = time.perf_counter() - start
    assert res.status is Status.TIME_LIMIT, f"status {res.status.name} after {res.t_final:g} time units"
    assert ctx.engine in res.message, f"message {res.message!r} does not name the engine"
    assert took < 30.0, f"stopped {took:.1f} s after a limit of 0.05 s"


def advance(ctx: Context) -> None:
    """advance(x, t0, t1) is the run from (x, t0) to t1: the same computation, equal to round-off."""
    sc = ctx.wall
    t1 = sc.t0 + 2.0
    eng = ctx.build(sc)
    a = eng.advance(sc.x0, sc.t0, t1)
    b = eng.run(sc.x0, sc.t0, [t1], t1).x_final
    assert a.shape == (6,) and np.abs(a - b).max() <= ROUNDOFF * max(1.0, np.abs(b).max()), \
        f"advance differs from the run by {np.abs(a - b).max():.3g}"


def flow(ctx: Context) -> None:
    """A flow advanced in two spans ends where one run does, to the engine's own error (its law's
    ladder) plus the case's floor: a restart may move a fixed step's lattice."""
    from ..analysis.derivation import FLOOR_SAFETY, SAFETY
    sc = ctx.wall
    t1, t2 = sc.t0 + 1.0, sc.t0 + 2.0
    f = ctx.build(sc).flow()
    f.advance(t1)
    span = f.advance(t2)
    assert span.status.ok, f"second span: {span.message}"
    one = ctx.build(sc).advance(sc.x0, sc.t0, t2)
    tol = 2 * SAFETY * self_estimate(ctx, sc, t2) + FLOOR_SAFETY * _floor(ctx, sc, t2)
    err = float(np.abs(f.x - one).max())
    assert abs(f.t - t2) <= ROUNDOFF * max(1.0, t2) and err <= tol, f"two spans vs one run: {err:.3g} > {tol:.3g}"


def tangent(ctx: Context) -> None:
    """The tangent map over a smooth interval is the reference's variational Φ (Eq. 26-27), to the
    engine's own error (its law's ladder on Φ) and, by perturbation, its finite differences'
    (Φ at ε against Φ at 10 ε)."""
    from mbxval.engines import make_engine
    from mbxval.engines.reference import CONVERGED

    from ..analysis.derivation import SAFETY
    sc = ctx.smooth
    t1 = sc.t0 + 1.0
    eng = ctx.build(sc)
    step = eng.tangent().advance(t1, basis=np.eye(6))
    phi = np.asarray(step.phi, float)
    assert phi.shape == (6, 6) and np.all(np.isfinite(phi)), "Φ: shape or non-finite"
    exact = np.asarray(make_engine("reference", sc, **CONVERGED).tangent(method="variational")
                       .advance(t1, basis=np.eye(6)).phi, float)
    law = eng.error_law()
    finer = ctx.build(sc, **law.options_at(law.ladder_values()[2]))
    phi_f = np.asarray(finer.tangent().advance(t1, basis=np.eye(6)).phi, float)
    estimate = float(np.abs(phi - phi_f).max()) / (1.0 - law.ladder ** -abs(law.order))
    if eng.tangent().method == "perturbation":
        coarse = np.asarray(eng.tangent(eps=1e-6).advance(t1, basis=np.eye(6)).phi, float)
        estimate += float(np.abs(coarse - phi).max())
    err = float(np.abs(phi - exact).max())
    tol = SAFETY * estimate + ROUNDOFF * max(1.0, np.abs(exact).max())
    assert err <= tol, f"Φ against the variational one: {err:.3g} > {tol:.3g}"


#: the contract, in order (name, function)
CONTRACT = (("declares", declares), ("options", options), ("simulate", simulate), ("bad starts", bad_starts),
            ("wall clock", wall_clock), ("advance", advance), ("flow", flow), ("tangent", tangent))
