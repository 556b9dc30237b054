"""The configuration matrix of the work-precision study: engine × integrator × step or tolerance ×
contact setting, as one table (:func:`study_lines`) and the scenarios it runs on (:data:`PLANS`).

A :class:`Line` is one curve of a work-precision diagram: an engine with some options held
fixed (``fixed``) and one setting refined (``param``, the engine's option of today's name)
over ``values``; ``quick`` marks the values that ``--quick`` runs.  ``axis`` names the refined
quantity as the diagrams and the fitted orders report it (``h`` for a fixed step, also when
the option is ``steps_per_period``: h = 2π/(ω1 N)), ``expected`` is the convergence order
theory gives for the slope of log error against log axis value on the line's
``order_scenario`` (None: no theory, only the measured slope is reported).

An engine declares its lines (``work_precision`` in its package, keyword arguments of
:class:`Line`); :func:`study_lines` collects them from the registry.  :data:`PLANS` holds the spans
and what is measured on each scenario.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from mbxval.engines.reference import CONVERGED, CONVERGED_CHECK

__all__ = ["Line", "Plan", "study_lines", "PLANS", "SCENARIO_GROUPS", "Configuration", "configurations",
           "YARDSTICK", "CHECK", "HUGE_TOL", "KINDS"]

#: the kinds of configuration: a timed run, a Lyapunov spectrum, a located transition
KINDS = ("run", "spectrum", "dynamics")
#: rtol = atol = HUGE_TOL accepts every step: with h0 = hmax = h the reference's DOPRI5 is a
#: fixed-step fifth-order scheme (as tests/reference/test_reference_engine.py uses it)
HUGE_TOL = 1e10

#: the converged reference (the yardstick every error is measured against) and the run that
#: shows it converged: the same integrator one decade looser; their difference is the
#: yardstick's own error floor (reported per scenario and metric)
YARDSTICK = CONVERGED
CHECK = CONVERGED_CHECK


@dataclass(frozen=True)
class Plan:
    """What is run and measured on one scenario (non-dimensional times from the scenario's t0).

    t_end: span of every run; t_state: the time of the state error (inside the predictability
    horizon); n_impacts: impact-time and restitution errors over the first N impacts of the
    yardstick; dt_energy: output spacing of the energy balance's run (its quadrature points;
    the timed run samples only t_state, t_end and the Poincaré section); contacts:
    measure contact-phase start and end errors; statistics_from: the attractor statistics
    over [t0 + statistics_from, t0 + t_end] (None: not measured); spectrum: (t_transient,
    periods) of the Lyapunov spectra (None: none); full_only: only the full study runs it;
    primary: the error of the scenario's orders and Pareto front; probe: the span of the short
    timed run of the up-front time estimate (past the first impacts, into resting contact);
    transition: a transition of Section 5 (a key of the dynamics study's
    :data:`~mbxval.comparisons.studies.dynamics.TRANSITIONS`) whose value each line's
    ``dynamics`` values locate in the full study: the ``dynamics`` metric (None: none).
    """

    scenario: str
    t_end: float
    t_state: float
    n_impacts: int = 0
    dt_energy: float = 0.01
    contacts: bool = False
    statistics_from: float | None = None
    spectrum: tuple | None = None
    full_only: bool = False
    primary: str = "impact_time"
    probe: float = 5.0
    transition: str | None = None

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "t_end": self.t_end, "t_state": self.t_state,
                "n_impacts": self.n_impacts, "dt_energy": self.dt_energy, "contacts": self.contacts,
                "statistics_from": self.statistics_from, "spectrum": self.spectrum,
                "full_only": self.full_only, "primary": self.primary,
                "probe": self.probe, "transition": self.transition}


#: the scenarios: smooth flight (orders), the blue periodic orbit (4 impacts per period), an
#: inelastic collapse into resting contact and lift-off, the hyperchaotic attractor
PLANS = {
    "smooth": Plan("smooth", t_end=20.0, t_state=20.0, primary="state"),
    "paper-q07885-blue": Plan("paper-q07885-blue", t_end=25.0, t_state=25.0, n_impacts=10,
                              transition="blue NS"),
    "unequal-rods-collapse": Plan("unequal-rods-collapse", t_end=12.0, t_state=12.0, n_impacts=10,
                                  dt_energy=0.005, contacts=True, probe=6.5),
    "paper-q0750-hyperchaotic": Plan("paper-q0750-hyperchaotic", t_end=500.0, t_state=20.0,
                                     n_impacts=10, statistics_from=100.0, spectrum=(200.0, 100),
                                     full_only=True),
}

#: scenario groups a line may name instead of scenarios
SCENARIO_GROUPS = {
    "smooth": ("smooth",),
    "impacting": ("paper-q07885-blue", "unequal-rods-collapse"),
    "all": ("smooth", "paper-q07885-blue", "unequal-rods-collapse"),
}


@dataclass(frozen=True)
class Line:
    """One curve: ``engine`` with ``fixed`` options, option ``param`` over ``values``.

    label: the curve's name within its engine (integrator and fixed contact setting);
    axis: the refined quantity reported (``h`` = 2π/(ω1 N) for param ``steps_per_period``,
    ``timestep`` = contact_time / n for param ``steps_per_contact``, else the option itself;
    ``h`` for param ``h``: the reference's DOPRI5 with h0 = hmax = h and tolerances that
    accept every step); quick: the values ``--quick`` runs; scenarios: names or groups
    (:data:`SCENARIO_GROUPS`); per_scenario: {scenario: (values, quick)} where a scenario
    needs other values (resting contact is costly for explicit schemes); hyperchaotic: the values run on the hyperchaotic scenario in
    the full study (statistics), spectrum: of those, the ones whose spectrum is computed;
    dynamics: the values at which the full study locates the transition of every scenario
    whose plan names one (:attr:`Plan.transition`: the ``dynamics`` metric);
    expected: the theoretical slope on ``order_scenario``; cost: the relative work per time
    unit of a value (for the up-front time estimate: "step" ∝ 1/h, "tol5" ∝ tol^(-1/5),
    "tol8" ∝ tol^(-1/8), "tol3" ∝ tol^(-1/3), "sqrtk" ∝ k^(1/4) (steps in contact), "flat").
    """

    engine: str
    label: str
    param: str
    values: tuple
    quick: tuple = ()
    fixed: dict = field(default_factory=dict)
    scenarios: tuple = ("all",)
    axis: str = ""
    expected: float | None = None
    order_scenario: str = "smooth"
    hyperchaotic: tuple = ()
    spectrum: tuple = ()
    dynamics: tuple = ()
    cost: str = "step"
    per_scenario: dict = field(default_factory=dict)
    note: str = ""

    def values_on(self, scenario: str, quick: bool) -> tuple:
        """The values run on ``scenario`` (``per_scenario``: {scenario: (values, quick)} overrides)."""
        values, fast = self.per_scenario.get(scenario, (self.values, self.quick))
        return fast if quick else values

    @property
    def axis_name(self) -> str:
        if self.axis:
            return self.axis
        return {"steps_per_period": "h", "steps_per_contact": "timestep", "stiffness": "k",
                "h": "h"}.get(self.param, self.param)

    def scenario_names(self) -> tuple:
        out = []
        for s in self.scenarios:
            out += list(SCENARIO_GROUPS.get(s, (s,)))
        return tuple(dict.fromkeys(out))

    def options(self, value) -> dict:
        """The engine options of one value of the line."""
        opts = dict(self.fixed)
        if self.param == "h":
            opts.update(rtol=HUGE_TOL, atol=HUGE_TOL, h0=float(value), hmax=float(value))
        elif self.param in ("rtol",):
            opts.update(rtol=float(value), atol=float(value))
        elif self.param in ("steps_per_period", "steps_per_contact"):
            opts[self.param] = int(value)
        else:
            opts[self.param] = float(value)
        return opts

    def axis_value(self, value, period: float) -> float:
        """The value on the reported axis (non-dimensional)."""
        if self.param == "steps_per_period":
            return period / int(value)
        if self.param == "steps_per_contact":
            return float(self.fixed["contact_time"]) / int(value)
        return float(value)

    def work(self, value, period: float) -> float:
        """Relative work per time unit of ``value`` (1 at the line's first value; see ``cost``)."""
        a, a0 = self.axis_value(value, period), self.axis_value(self.values[0], period)
        if self.cost == "step":
            return a0 / a
        if self.cost.startswith("tol"):
            return (a0 / a) ** (1.0 / float(self.cost[3:]))
        if self.cost == "sqrtk":
            return (a / a0) ** 0.25
        return 1.0


def study_lines() -> tuple[Line, ...]:
    """Every configuration of the study: each registered engine's own lines
    (:attr:`mbxval.engines.Engine.work_precision`, declared in the engine's package), in the
    registry's order; an engine whose module does not import contributes none."""
    from mbxval.engines import engine_classes
    return tuple(Line(engine=name, **spec) for name, cls in engine_classes().items()
                 for spec in cls.work_precision)


@dataclass(frozen=True)
class Configuration:
    """One run of the matrix: a line's value on one scenario (``kind`` 'run', 'spectrum' or
    'dynamics': the location of the scenario's :attr:`Plan.transition`)."""

    line: Line
    value: float
    scenario: str
    kind: str = "run"

    @property
    def key(self) -> str:
        v = f"{self.value:.6g}"
        return f"{self.kind}|{self.scenario}|{self.line.engine}|{self.line.label}|{self.line.param}={v}"

    @property
    def options(self) -> dict:
        return self.line.options(self.value)


def configurations(*, quick: bool, engines=None, scenarios=None, lines=None,
                   plans=None, kinds=None) -> list[Configuration]:
    """The configurations of the quick or the full study, optionally only some engines/scenarios
    (and only scenarios of ``plans``, default :data:`PLANS`) and only some ``kinds`` ('run',
    'spectrum', 'dynamics'; None: all)."""
    plans = PLANS if plans is None else plans
    out = []
    for line in (study_lines() if lines is None else lines):
        if engines is not None and line.engine not in engines:
            continue
        for sc in line.scenario_names():
            if (sc in plans and (scenarios is None or sc in scenarios)
                    and not (quick and plans[sc].full_only)):
                out += [Configuration(line, v, sc) for v in line.values_on(sc, quick)]
        hyper = "paper-q0750-hyperchaotic"
        if not quick and hyper in plans and (scenarios is None or hyper in scenarios):
            out += [Configuration(line, v, hyper) for v in line.hyperchaotic]
            out += [Configuration(line, v, hyper, kind="spectrum") for v in line.spectrum]
        if not quick:
            out += [Configuration(line, v, sc, kind="dynamics") for sc in line.scenario_names()
                    if sc in plans and plans[sc].transition and (scenarios is None or sc in scenarios)
                    for v in line.dynamics]
    return [c for c in out if kinds is None or c.kind in kinds]
