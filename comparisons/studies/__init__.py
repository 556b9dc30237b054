"""The paper's studies (Section 5): Poincaré sections, bifurcation diagrams, basins, Fig. 8.

Import from here (``from mbxval.comparisons import studies``): this module is
the public API, re-exported from private modules of one concern each (their
names start with ``_`` so that no module shadows the study it implements):

* :mod:`._sections`: runs on the Poincaré section through the engine protocol
  (section samples, span-by-span runs with early stop, exponents, observables);
* :mod:`._classify`: attractor identification (period detection, extrapolated
  cycles, settled non-periodic tails, kinds from exponents, merging cells);
* :mod:`._bifurcation`: continuation diagrams (Fig. 4), seeds, bisection of
  transitions; :mod:`._transitions`: transitions and windows read off them;
* :mod:`._basins`: basins of attraction (Figs. 5a, 6a); :mod:`._recurrence`:
  recognising attractors found earlier (early labels, continuation);
* :mod:`._poincare`: one solution's section and trajectory (Figs. 5-7), Fig. 8;
* :mod:`._continuation`: numerical continuation of periodic orbits (shooting in
  :mod:`._orbits`, pseudo-arclength steps in :mod:`._arclength`, folds, period
  doublings, Neimark-Sacker points and grazings in :mod:`._bifurcations_located`,
  records in :mod:`._continuation_records`), and Section 5's transitions compared
  in :mod:`._transition_table`;
* :mod:`._workprecision`: the engine-choice study (work-precision of every engine,
  integrator and contact model against a converged reference; the configuration matrix in
  :mod:`._workprecision_matrix`, the measurements in :mod:`._workprecision_errors`, its
  tables in :mod:`._workprecision_text`);
* :mod:`._records`: the typed records they return (``to_dict()``: the JSON
  that stores, figures and ``--json`` read); :mod:`._execution`: how sweeps run
  (:class:`SweepOptions`); :mod:`._summaries`: text accounts; :mod:`._paper`:
  the paper's values.

Each study takes its numbers as one frozen settings object
(:class:`BifurcationSettings`, :class:`BasinSettings`, both holding the
:class:`ClassifySettings`) and where it runs as :class:`SweepOptions`.
"""
from ._basins import BasinSettings, BasinsResult, CellTask, basin_cell, basins
from ._bifurcation import (
    BifurcationResult,
    BifurcationSettings,
    PointTask,
    bifurcation,
    bifurcation_point,
    discover_seeds,
    refine_transitions,
)
from ._classify import (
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
from ._continuation import (
    ContinuationSettings,
    continuation,
    continuation_summary,
    scenario_seed,
    sweep_seeds,
)
from ._continuation_records import (
    KINDS,
    Branch,
    BranchSeed,
    ContinuationResult,
    LocatedBifurcation,
    OrbitPoint,
)
from ._execution import SweepOptions
from ._orbits import (
    OrbitMeasures,
    OrbitSettings,
    PeriodMaps,
    Shooting,
    multipliers,
    newton_orbit,
    orbit_measures,
    period_map,
)
from ._paper import PAPER_TRANSITIONS, PAPER_WINDOWS
from ._poincare import PoincareResult, exponent_vs_step, poincare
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
from ._recurrence import KnownAttractor, Recogniser, RecurrenceSettings, known_attractors, seed_waves
from ._sections import (
    OBSERVABLES,
    STATE_NAMES,
    SectionRun,
    exponents,
    make_study_engine,
    observable,
    run_section,
    sample_section,
)
from ._summaries import basins_summary, bifurcation_summary, exponent_vs_step_summary, poincare_summary
from ._transition_table import (
    COMMITTED_SWEEP,
    TRANSITION_ROLES,
    measure_transitions,
    transition_table,
    transition_table_text,
)
from ._transitions import find_transitions, find_windows
from ._workprecision import (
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
from ._workprecision import plan_tasks as plan_workprecision
from ._workprecision_matrix import PLANS as WORKPRECISION_PLANS
from ._workprecision_matrix import Line, Plan
from ._workprecision_matrix import study_lines as workprecision_lines
from ._workprecision_text import (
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
    # records
    "BifurcationPoint", "Seed", "Transition", "Window", "BifurcationResult", "BasinCell",
    "AttractorGroup", "Attractor", "BasinsResult", "PoincareResult", "StepRun", "StepStudy",
    # continuation of periodic orbits
    "OrbitSettings", "PeriodMaps", "Shooting", "OrbitMeasures", "period_map", "newton_orbit", "orbit_measures",
    "multipliers", "ContinuationSettings", "continuation", "scenario_seed", "sweep_seeds",
    "KINDS", "OrbitPoint", "LocatedBifurcation", "BranchSeed", "Branch", "ContinuationResult",
    "continuation_summary", "transition_table", "measure_transitions", "transition_table_text",
    "COMMITTED_SWEEP", "TRANSITION_ROLES",
    # text, the paper
    "bifurcation_summary", "basins_summary", "poincare_summary", "exponent_vs_step_summary",
    "PAPER_TRANSITIONS", "PAPER_WINDOWS",
    # the engine-choice study (work-precision)
    "WorkPrecisionSettings", "WorkPrecisionResult", "workprecision", "estimate_time", "fit_order",
    "fit_orders", "pareto_front", "recommend", "plan_workprecision", "study_checks", "EPSILONS", "QUICK_BUDGET", "FULL_BUDGET",
    "workprecision_lines", "WORKPRECISION_PLANS", "Line", "Plan", "recommendation_table",
    "orders_table", "workprecision_summary", "refined", "recommendation_cell", "order_findings",
]
