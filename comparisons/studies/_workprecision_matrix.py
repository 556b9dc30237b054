"""The configuration matrix of the work-precision study: engine × integrator × step or tolerance ×
contact setting, as one table (:data:`LINES`) and the scenarios it runs on (:data:`PLANS`).

A :class:`Line` is one curve of a work-precision diagram: an engine with some options held
fixed (``fixed``) and one setting refined (``param``, the engine's option of today's name)
over ``values``; ``quick`` marks the values that ``--quick`` runs.  ``axis`` names the refined
quantity as the diagrams and the fitted orders report it (``h`` for a fixed step, also when
the option is ``steps_per_period``: h = 2π/(ω1 N)), ``expected`` is the convergence order
theory gives for the slope of log error against log axis value on the line's
``order_scenario`` (None: no theory, only the measured slope is reported).

To change what the study runs, edit :data:`LINES` (and :data:`PLANS` for the spans and
what is measured); nothing else holds a setting.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from mbxval.engines.reference import CONVERGED, CONVERGED_CHECK

__all__ = ["Line", "Plan", "LINES", "PLANS", "SCENARIO_GROUPS", "Configuration", "configurations",
           "YARDSTICK", "CHECK", "HUGE_TOL"]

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
    timed run of the up-front time estimate (past the first impacts, into resting contact).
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

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "t_end": self.t_end, "t_state": self.t_state,
                "n_impacts": self.n_impacts, "dt_energy": self.dt_energy, "contacts": self.contacts,
                "statistics_from": self.statistics_from, "spectrum": self.spectrum,
                "full_only": self.full_only, "primary": self.primary,
                "probe": self.probe}


#: the scenarios: smooth flight (orders), the blue periodic orbit (4 impacts per period), an
#: inelastic collapse into resting contact and lift-off, the hyperchaotic attractor
PLANS = {
    "smooth": Plan("smooth", t_end=20.0, t_state=20.0, primary="state"),
    "paper-q07885-blue": Plan("paper-q07885-blue", t_end=25.0, t_state=25.0, n_impacts=10),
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


def _n(*ns):
    return tuple(int(n) for n in ns)


def _h(*ns):  # fixed DOPRI5 steps 2π/N (ω1 = 1 on the paper's scenarios)
    return tuple(2.0 * math.pi / n for n in ns)


_DECADES = tuple(10.0 ** -k for k in range(4, 13))  # 1e-4 ... 1e-12
_MJ_T = (1e-2, 3e-3, 1e-3)  # MuJoCo contact durations T (soft-wall stiffness ∝ 1/T²)

#: every configuration of the study (see :class:`Line`); edit here
LINES: tuple[Line, ...] = (
    # ---- reference (the compiled hand-derived model) --------------------------------------
    Line("reference", "rk4", "steps_per_period", _n(125, 250, 500, 1000, 2000, 4000, 8000, 16000),
         quick=_n(250, 500, 1000, 2000), fixed={"integrator": "rk4"}, expected=4.0,
         hyperchaotic=_n(250, 1000, 4000), spectrum=_n(250, 1000, 4000)),
    Line("reference", "dopri5", "rtol", _DECADES, quick=(1e-5, 1e-8, 1e-11),
         fixed={"integrator": "dopri5"}, cost="tol5", hyperchaotic=(1e-6, 1e-10),
         spectrum=(1e-6, 1e-10)),
    # fixed steps from 2π/200: coarser ones are pre-asymptotic (local slopes 8-9 at 2π/50..2π/200)
    Line("reference", "dopri5-fixed", "h", _h(200, 280, 400, 560, 800, 1120),
         quick=_h(200, 400, 800), fixed={"integrator": "dopri5"}, expected=5.0),
    # ---- pinocchio (ABA + scipy integrators, event-driven rigid wall) ----------------------
    Line("pinocchio", "dop853", "rtol", _DECADES, quick=(1e-5, 1e-8, 1e-11),
         fixed={"integrator": "dop853"}, cost="tol8", hyperchaotic=(1e-10,), spectrum=(1e-10,)),
    Line("pinocchio", "rk45", "rtol", _DECADES[:7], quick=(1e-5, 1e-7),
         fixed={"integrator": "rk45"}, cost="tol5"),
    Line("pinocchio", "radau", "rtol", _DECADES[:7], quick=(1e-5, 1e-7),
         fixed={"integrator": "radau"}, cost="tol5"),
    # ---- Exudyn (minimal: KinematicTree; redundant: index-2 trapezoidal; the penalty wall) ----
    Line("exudyn-minimal", "rk4", "steps_per_period", _n(250, 500, 1000, 2000, 4000, 8000),
         quick=_n(250, 500, 1000), fixed={"integrator": "rk4"}, expected=4.0,
         hyperchaotic=_n(1000,), spectrum=_n(1000,)),
    # Exudyn's DOPRI5 steps at most the lattice step 2π/(ω1 steps_per_period): 32 per period
    # lets the tolerance decide (at the scenarios' 1000 every rtol above 1e-10 gives ~1e-11)
    Line("exudyn-minimal", "dopri5", "rtol", _DECADES, quick=(1e-5, 1e-8, 1e-11),
         fixed={"integrator": "dopri5", "steps_per_period": 32}, cost="tol5"),
    Line("exudyn-redundant", "trapezoidal", "steps_per_period", _n(250, 500, 1000, 2000, 4000, 8000),
         quick=_n(250, 500, 1000), fixed={"integrator": "trapezoidal"}, expected=2.0,
         hyperchaotic=_n(2000,)),
    # through the collapse and rest too (the penalty wall's resting contact: seconds per run)
    Line("exudyn-penalty", "dopri5", "stiffness", (1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11),
         quick=(1e4, 1e5, 1e6, 1e7), scenarios=("impacting",), expected=-0.5,
         order_scenario="paper-q07885-blue", hyperchaotic=(1e6, 1e8), spectrum=(1e6,), cost="sqrtk",
         per_scenario={"unequal-rods-collapse": ((1e4, 1e5, 1e6, 1e7, 1e8, 1e9), (1e4, 1e6))}),
    Line("exudyn-penalty", "dopri5 k=1e8", "rtol", (1e-6, 1e-8, 1e-10, 1e-12),
         fixed={"stiffness": 1e8}, scenarios=("paper-q07885-blue",), cost="tol5"),
    # ---- MuJoCo (fixed steps, soft contact from e and a contact duration T) ----------------
    *(Line("mujoco", integ, "timestep", _h(250, 500, 1000, 2000, 4000, 8000),
           quick=_h(500, 1000, 2000), fixed={"integrator": integ}, scenarios=("smooth",),
           expected=4.0 if integ == "rk4" else 1.0)
      for integ in ("rk4", "euler", "implicit", "implicitfast")),
    *(Line("mujoco", f"{integ} T={T:g}", "steps_per_contact", _n(5, 10, 20, 40),
           quick=_n(10, 20) if (integ == "rk4" and T == 3e-3) else (), scenarios=("impacting",),
           fixed={"integrator": integ, "contact_time": T}, hyperchaotic=_n(20) if (
               integ == "rk4" and T == 3e-3) else (), spectrum=_n(10) if (integ == "rk4" and T == 1e-2) else ())
      for integ in ("rk4", "euler", "implicit", "implicitfast") for T in _MJ_T),
    # how the forcing reaches MuJoCo: a zero-order hold of the control limits RK4 to order 1
    Line("mujoco", "rk4 forcing=hold", "timestep", _h(250, 500, 1000, 2000, 4000),
         fixed={"integrator": "rk4", "forcing": "hold"}, scenarios=("smooth",), expected=1.0),
    Line("mujoco", "rk4 20 steps/contact", "contact_time", (3e-2, 1e-2, 3e-3, 1e-3, 3e-4),
         quick=(1e-2, 3e-3), fixed={"integrator": "rk4", "steps_per_contact": 20},
         scenarios=("impacting",), expected=1.0, order_scenario="paper-q07885-blue", cost="step"),
    # ---- Drake (compliant point contact: continuous error-controlled, or discrete) --------
    # resting contact costs explicit schemes steps ∝ the contact's period: fewer values there
    Line("drake", "runge_kutta3 k=1e6", "accuracy", (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9),
         quick=(1e-4, 1e-6, 1e-8), fixed={"integrator": "runge_kutta3", "stiffness": 1e6}, cost="tol3",
         hyperchaotic=(1e-4, 1e-6), spectrum=(1e-4,), per_scenario={"unequal-rods-collapse": ((1e-3, 1e-4, 1e-5, 1e-6), (1e-4,))}),
    Line("drake", "runge_kutta5 k=1e6", "accuracy", (1e-4, 1e-6, 1e-8, 1e-10),
         fixed={"integrator": "runge_kutta5", "stiffness": 1e6}, cost="tol5",
         per_scenario={"unequal-rods-collapse": ((1e-4, 1e-6), ())}),
    # Drake's other error-controlled schemes, on smooth flight (error ∝ accuracy)
    *(Line("drake", f"{integ} k=1e6", "accuracy", (1e-4, 1e-6, 1e-8), fixed={"integrator": integ, "stiffness": 1e6},
           scenarios=("smooth",), cost="tol3")
      for integ in ("bogacki_shampine3", "radau3", "implicit_euler")),
    Line("drake", "runge_kutta3 accuracy=1e-8", "stiffness", (1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10),
         quick=(1e4, 1e6, 1e8), fixed={"integrator": "runge_kutta3", "accuracy": 1e-8},
         scenarios=("paper-q07885-blue",), expected=-0.5, order_scenario="paper-q07885-blue",
         cost="flat"),
    Line("drake", "runge_kutta3 accuracy=1e-5", "stiffness", (1e4, 1e5, 1e6, 1e7, 1e8),
         quick=(1e4, 1e6), fixed={"integrator": "runge_kutta3", "accuracy": 1e-5},
         scenarios=("unequal-rods-collapse",), cost="sqrtk"),
    # ---- Siconos (event-driven LSODAR over rtol; Moreau-Jean time-stepping over the step) ----
    Line("siconos-event-driven", "lsodar", "rtol", _DECADES[:7], quick=(1e-6, 1e-9),
         fixed={"integrator": "lsodar"}, cost="tol5"),
    Line("siconos-moreau-jean", "moreau-jean", "steps_per_period", _n(250, 500, 1000, 2000, 4000, 8000),
         quick=_n(500, 1000, 2000), fixed={"integrator": "moreau-jean"}, expected=1.0),
    # ---- PyBullet (semi-implicit Euler, velocity-level contact: defaults and corrected) ------
    Line("pybullet-corrected", "corrected", "time_step", _h(250, 500, 1000, 2000, 4000, 8000),
         quick=_h(500, 1000, 2000), expected=1.0),
    Line("pybullet", "defaults", "time_step", _h(500, 1000, 2000, 4000), quick=_h(1000,),
         scenarios=("impacting",)),
    Line("drake-discrete", "k=1e6", "time_step", _h(250, 500, 1000, 2000, 4000, 8000),
         quick=_h(500, 1000, 2000), fixed={"stiffness": 1e6}, expected=1.0, hyperchaotic=_h(2000)),
    Line("drake-discrete", "k=1e4", "time_step", _h(500, 1000, 2000, 4000, 8000, 16000),
         quick=_h(1000, 4000), fixed={"stiffness": 1e4}, scenarios=("impacting",)),
)


@dataclass(frozen=True)
class Configuration:
    """One run of the matrix: a line's value on one scenario (``kind`` 'run' or 'spectrum')."""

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


def configurations(*, quick: bool, engines=None, scenarios=None, lines=LINES,
                   plans=None) -> list[Configuration]:
    """The configurations of the quick or the full study, optionally only some engines/scenarios
    (and only scenarios of ``plans``, default :data:`PLANS`)."""
    plans = PLANS if plans is None else plans
    out = []
    for line in lines:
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
    return out
