"""The paper's studies (Section 5): Poincaré sections, bifurcation diagrams, basins, Fig. 8.

Import from here (``from mbxval.comparisons import studies``): this module is
the public API, re-exported from private modules of one concern each (their
names start with ``_`` so that no module shadows the study it implements):

* :mod:`.sections.sections`: runs on the Poincaré section through the engine protocol
  (section samples, span-by-span runs with early stop, exponents, observables);
* :mod:`.sections.classify`: attractor identification (period detection, extrapolated
  cycles, settled non-periodic tails, kinds from exponents, merging cells);
* :mod:`.sweeps.bifurcation`: continuation diagrams (Fig. 4), seeds, bisection of
  transitions; :mod:`.sections.transitions`: transitions and windows read off them;
* :mod:`.sweeps.basins`: basins of attraction (Figs. 5a, 6a); :mod:`.sections.recurrence`:
  recognising attractors found earlier (early labels, continuation);
* :mod:`.sweeps.parameter_map`: the brute-force map of a two-parameter plane (the
  attractor, impacts per period, period and λ1 at every grid point; :mod:`.sweeps.map_point`);
* :mod:`.sweeps.poincare`: one solution's section and trajectory (Figs. 5-7), Fig. 8;
* :mod:`.continuation.continuation`: numerical continuation of periodic orbits (shooting in
  :mod:`.continuation.orbits`, pseudo-arclength steps in :mod:`.continuation.arclength`, folds, period
  doublings, Neimark-Sacker points and grazings in :mod:`.continuation.located`,
  records in :mod:`.continuation.records`), and Section 5's transitions compared
  in :mod:`.continuation.transition_table`;
* :mod:`.workprecision.study`: the engine-choice study (work-precision of every engine,
  integrator and contact model against a converged reference; the configuration matrix in
  :mod:`.workprecision.matrix`, the measurements in :mod:`.workprecision.errors`, its
  tables in :mod:`.workprecision.text`);
* :mod:`._records`: the typed records they return (``to_dict()``: the JSON
  that stores, figures and ``--json`` read); :mod:`._execution`: how sweeps run
  (:class:`SweepOptions`); :mod:`._summaries`: text accounts; :mod:`._paper`:
  the paper's values.

Each study takes its numbers as one frozen settings object
(:class:`BifurcationSettings`, :class:`BasinSettings`, both holding the
:class:`ClassifySettings`) and where it runs as :class:`SweepOptions`.
"""
from ._execution import SweepOptions
from ._paper import PAPER_TRANSITIONS, PAPER_WINDOWS
from ._records import (
    FAILED,
    INFEASIBLE,
    Attractor,
    AttractorGroup,
    BasinCell,
    BifurcationPoint,
    Seed,
    StepRun,
    StepStudy,
    Transition,
    Window,
)
from ._summaries import basins_summary, bifurcation_summary, exponent_vs_step_summary, poincare_summary
from .continuation.continuation import (
    ContinuationSettings,
    continuation,
    continuation_summary,
    scenario_seed,
    sweep_seeds,
)
from .continuation.curve_records import Codim2Point, Curve, CurvePoint, CurvesResult
from .continuation.curves import CurveSettings, curves, curves_summary
from .continuation.orbits import (
    OrbitMeasures,
    OrbitSettings,
    PeriodMaps,
    Shooting,
    map_noise,
    multipliers,
    newton_orbit,
    noise_settings,
    orbit_measures,
    period_map,
    probed_settings,
)
from .continuation.records import (
    KINDS,
    Branch,
    BranchSeed,
    ContinuationResult,
    LocatedBifurcation,
    OrbitPoint,
)
from .continuation.transition_table import (
    COMMITTED_SWEEP,
    TRANSITION_ROLES,
    measure_transitions,
    transition_table,
    transition_table_text,
)
from .sections.classify import (
    Classification,
    ClassifySettings,
    FixedPoint,
    PeriodFit,
    classify_section,
    cycle_distance,
    detect_period,
    kind_from_exponents,
    linear_fixed_point,
    merge_attractors,
    same_attractor,
    set_distance,
    settled_nonperiodic,
)
from .sections.recurrence import KnownAttractor, Recogniser, RecurrenceSettings, known_attractors, seed_waves
from .sections.sections import (
    OBSERVABLES,
    STATE_NAMES,
    SectionRun,
    exponents,
    make_study_engine,
    observable,
    run_section,
    sample_section,
)
from .sections.transitions import find_transitions, find_windows
from .sweeps.basins import BasinSettings, BasinsResult, CellTask, basin_cell, basins
from .sweeps.bifurcation import (
    BifurcationResult,
    BifurcationSettings,
    PointTask,
    bifurcation,
    bifurcation_point,
    discover_seeds,
    refine_transitions,
)
from .sweeps.parameter_map import MapSettings, ParameterMapResult, parameter_map
from .sweeps.poincare import PoincareResult, exponent_vs_step, poincare
from .workprecision.matrix import PLANS as WORKPRECISION_PLANS
from .workprecision.matrix import Line, Plan
from .workprecision.matrix import study_lines as workprecision_lines
from .workprecision.study import (
    EPSILONS,
    FULL_BUDGET,
    QUICK_BUDGET,
    WorkPrecisionResult,
    WorkPrecisionSettings,
    estimate_time,
    fit_order,
    fit_orders,
    pareto_front,
    recommend,
    study_checks,
    workprecision,
)
from .workprecision.study import plan_tasks as plan_workprecision
from .workprecision.text import (
    order_findings,
    orders_table,
    recommendation_cell,
    recommendation_table,
    refined,
    workprecision_summary,
)

__all__ = [
    # sections
    "STATE_NAMES", "OBSERVABLES", "SectionRun", "make_study_engine", "sample_section",
    "run_section", "exponents", "observable",
    # classification
    "INFEASIBLE", "FAILED", "ClassifySettings", "Classification", "FixedPoint", "PeriodFit",
    "linear_fixed_point", "detect_period", "settled_nonperiodic", "kind_from_exponents",
    "classify_section", "cycle_distance", "set_distance", "merge_attractors", "same_attractor",
    # recognising known attractors
    "RecurrenceSettings", "KnownAttractor", "Recogniser", "known_attractors", "seed_waves",
    # studies and their settings
    "SweepOptions", "BifurcationSettings", "PointTask", "bifurcation", "bifurcation_point",
    "discover_seeds", "refine_transitions", "find_transitions", "find_windows",
    "BasinSettings", "CellTask", "basins", "basin_cell", "poincare", "exponent_vs_step",
    "MapSettings", "ParameterMapResult", "parameter_map",
    # records
    "BifurcationPoint", "Seed", "Transition", "Window", "BifurcationResult", "BasinCell",
    "AttractorGroup", "Attractor", "BasinsResult", "PoincareResult", "StepRun", "StepStudy",
    # continuation of periodic orbits
    "OrbitSettings", "PeriodMaps", "Shooting", "OrbitMeasures", "period_map", "newton_orbit", "orbit_measures",
    "multipliers", "map_noise", "noise_settings", "probed_settings", "ContinuationSettings", "continuation", "scenario_seed", "sweep_seeds",
    "KINDS", "OrbitPoint", "LocatedBifurcation", "BranchSeed", "Branch", "ContinuationResult",
    "continuation_summary", "transition_table", "measure_transitions", "transition_table_text",
    "COMMITTED_SWEEP", "TRANSITION_ROLES",
    # two-parameter curves of codimension-one points
    "CurveSettings", "curves", "curves_summary", "CurvesResult", "Curve", "CurvePoint", "Codim2Point",
    # text, the paper
    "bifurcation_summary", "basins_summary", "poincare_summary", "exponent_vs_step_summary",
    "PAPER_TRANSITIONS", "PAPER_WINDOWS",
    # the engine-choice study (work-precision)
    "WorkPrecisionSettings", "WorkPrecisionResult", "workprecision", "estimate_time", "fit_order",
    "fit_orders", "pareto_front", "recommend", "plan_workprecision", "study_checks", "EPSILONS", "QUICK_BUDGET", "FULL_BUDGET",
    "workprecision_lines", "WORKPRECISION_PLANS", "Line", "Plan", "recommendation_table",
    "orders_table", "workprecision_summary", "refined", "recommendation_cell", "order_findings",
]
