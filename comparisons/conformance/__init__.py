"""The conformance suite: the contract of an engine as checks anyone runs on theirs.

``mbxval conformance ENGINE`` (and ``tests/engines/test_conformance.py``, parametrized over the
registry) runs, on any registered engine -- a built-in one or a plug-in from another package:

* the protocol's contract (:mod:`.contract`): what it declares (name, capabilities, version,
  error laws, contact duration), option errors, a run's Result, bad starts, the wall-clock
  limit, ``advance``, ``flow`` and ``tangent`` against one run and the reference's variational Φ;
* its model against the reference's (:func:`model_probe`: its probe family of
  ``mbxval crosscheck``);
* for a rigid wall, the contact rule (:mod:`.contact`): one impact, simultaneous impacts, rest
  and lift-off, accumulation;
* for a compliant or time-stepping wall, its declared law (:func:`declared_law`): the error of
  its first impact time against the converged reference follows the declared order over the
  law's ladder.

:func:`run_conformance` returns a :class:`ConformanceReport`: one :class:`Outcome` per check
(passed, failed with the reason, or skipped with why it does not apply).
"""
from __future__ import annotations

import math
import time
import traceback
from dataclasses import dataclass, field

import numpy as np

from .contact import CONTACT_RULE
from .contract import CONTRACT, Context, Skip

__all__ = ["Outcome", "ConformanceReport", "run_conformance", "CHECKS", "check_names"]


@dataclass(frozen=True)
class Outcome:
    """One check: ``passed`` True, False (``detail`` says why) or None (skipped, ``detail`` why);
    ``finding``: the engine's own stated finding for this check (:attr:`Engine.findings`), which
    makes a failure a KNOWN one (and a pass a failure: the finding no longer holds)."""

    check: str
    passed: bool | None
    detail: str = ""
    seconds: float = 0.0
    finding: str = ""

    @property
    def verdict(self) -> str:
        if self.finding and self.passed is not None:
            return "KNOWN" if not self.passed else "FAIL"
        return {True: "PASS", False: "FAIL", None: "SKIP"}[self.passed]

    @property
    def conforms(self) -> bool:
        return self.verdict in ("PASS", "SKIP", "KNOWN")

    def to_dict(self) -> dict:
        return {"check": self.check, "verdict": self.verdict, "detail": self.detail, "seconds": self.seconds,
                "finding": self.finding or None}


@dataclass
class ConformanceReport:
    engine: str
    outcomes: list = field(default_factory=list)
    unavailable: str | None = None

    @property
    def passed(self) -> bool:
        return self.unavailable is None and all(o.conforms for o in self.outcomes)

    def to_dict(self) -> dict:
        return {"engine": self.engine, "passed": self.passed, "unavailable": self.unavailable,
                "checks": [o.to_dict() for o in self.outcomes]}


def model_probe(ctx: Context) -> None:
    """Its model (mass matrix, forces, kinematics, gaps, impact map) against the reference's, as
    `mbxval crosscheck` checks it, on the paper's rods and a chain of unequal rods."""
    from ..analysis.crosscheck import check_probe, parameter_sets, random_states
    family = ctx.cls.probe_family
    if not family:
        raise Skip("offers no model probe (the reference is the model the probes are checked against)"
                   if ctx.engine == "reference" else "offers no model probe")
    rng = np.random.default_rng(0)
    failures = []
    for set_name, rods, physical in parameter_sets()[:2]:
        states = random_states(rng, 5, 2 * np.pi)
        for probe in ctx.cls.model_probes(physical):
            for rec in check_probe(probe, physical, set_name, rods, states, engine=family):
                if not rec.passed:
                    failures.append(f"{rec.name}: {rec.max_rel_error:.3g} > {rec.tolerance:.3g}")
    assert not failures, "; ".join(failures[:3])


def declared_law(ctx: Context) -> None:
    """A compliant or time-stepping wall: its state after the first contact converges to the rigid
    wall's at the declared order over five settings of the law's ladder (its own setting, one
    coarser and three finer): the fitted order's 95% interval is sharp (below SHARP_BAND: it can
    tell an order from the next) and holds the declared order, or comes within ORDER_SLACK of
    it (a stepped wall's errors scatter with where the impact falls in a step; the interval
    holds that scatter, and a slope within a quarter order is told from p ± 1/2).
    The state is compared half way to the rigid run's second impact (at most one unit after the
    first), when every contact of the first has ended (an onset alone is free flight's error)."""
    caps = ctx.cls.capabilities
    if "rigid" in caps.contact and caps.impacts == "located":
        raise Skip("an event-driven rigid wall: held to the contact rule instead")
    from mbxval.engines import make_engine
    from mbxval.engines.reference import CONVERGED

    from ..analysis.calibration import SHARP_BAND, fit_order
    sc = ctx.wall
    ref = make_engine("reference", sc, **CONVERGED).simulate(t_end=sc.t0 + 6.0, dt_out=0.0)
    assert len(ref.impacts) >= 2, "construction: fewer than two impacts before t = 6"
    t1, t2 = ref.impacts[0].t, ref.impacts[1].t
    t_c = t1 + min(0.5 * (t2 - t1), 1.0)
    x_ref = make_engine("reference", sc, **CONVERGED).advance(sc.x0, sc.t0, t_c)
    law = ctx.build(sc).error_law()
    values, errors = [], []
    coarse, mid, fine = law.ladder_values()
    r = fine / mid
    for v in (coarse, mid, fine, fine * r, fine * r * r):  # five points: a fit with a sharp interval
        res = ctx.build(sc, **law.options_at(v)).run(sc.x0, sc.t0, [t_c], t_c)
        assert res.status.ok, f"{law.setting} = {v:.3g}: {res.status.name} {res.message}"
        values.append(law.value_of(law.options_at(v)))
        errors.append(float(np.abs(res.x_final - x_ref).max()))
    fit = fit_order(values, errors)
    ci = fit["order_ci95"]
    ok = math.isfinite(ci) and ci < SHARP_BAND and abs(fit["order"] - law.order) <= max(ci, ORDER_SLACK)
    assert ok, (f"state after the first contact: order {fit['order']:.3g} ± {ci:.2g}, declared {law.order:g} "
                f"({law.setting} = {', '.join(f'{v:.3g}' for v in values)}; errors "
                f"{', '.join(f'{e:.3g}' for e in errors)})")


#: the declared-law check accepts a fitted order this close to the declared one (see declared_law)
ORDER_SLACK = 0.25

#: every check, in order (name, function)
CHECKS = (*CONTRACT, ("model probe", model_probe), *CONTACT_RULE, ("declared law", declared_law))


def check_names() -> list[str]:
    return [name for name, _ in CHECKS]


def run_conformance(engine: str, *, only=None, progress=None, cls=None) -> ConformanceReport:
    """Every check of :data:`CHECKS` (``only``: these names) on ``engine``; never raises for a
    failing check (its outcome says why), but a name that is no engine is a ValueError.
    cls: check this engine class instead of the one registered under ``engine``."""
    from mbxval.engines import ENGINES, get_engine, unavailable_reason
    from mbxval.reference import load_scenario
    if cls is None and engine not in ENGINES:
        raise ValueError(f"engine {engine!r}: unknown (known: {', '.join(ENGINES)})")
    names = check_names()
    for name in only or ():
        if name not in names:
            raise ValueError(f"check {name!r}: unknown (known: {', '.join(names)})")
    report = ConformanceReport(engine=engine)
    why = unavailable_reason(engine) if cls is None else None
    if why:
        report.unavailable = why
        return report
    ctx = Context(engine=engine, cls=cls or get_engine(engine), smooth=load_scenario("smooth"),
                  wall=load_scenario("impacting-periodic"))
    for name, fn in CHECKS:
        if only and name not in only:
            continue
        start = time.perf_counter()
        try:
            fn(ctx)
            out = Outcome(name, True)
        except Skip as exc:
            out = Outcome(name, None, str(exc))
        except AssertionError as exc:
            out = Outcome(name, False, " ".join(str(exc).split()) or "assertion failed")
        except Exception as exc:  # noqa: BLE001 - an engine raising is a failed check, with its cause
            tb = traceback.extract_tb(exc.__traceback__)[-1]
            out = Outcome(name, False, f"{type(exc).__name__}: {' '.join(str(exc).split())} "
                                       f"({tb.filename.rsplit('/', 1)[-1]}:{tb.lineno})")
        finding = (getattr(ctx.cls, "findings", None) or {}).get(name, "")
        if finding and out.passed:
            out = Outcome(name, True, f"passes although the engine states a finding for it ({finding}): "
                                      "remove that entry")
        out = Outcome(out.check, out.passed, out.detail, time.perf_counter() - start, finding)
        report.outcomes.append(out)
        if progress:
            progress(out)
    return report
