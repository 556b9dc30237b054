"""mbxval's Python API: every name a notebook needs, from one place (``import mbxval``).

Importing ``mbxval`` is cheap: each name below is imported from its module on first use
(the engine libraries -- MuJoCo, Drake, Exudyn, Pinocchio -- only when an engine is built).
Times are non-dimensional (t = α1 τ, Eq. 16), states x = (ψ1, ψ2, ψ3, ψ̇1, ψ̇2, ψ̇3).

Scenarios (:mod:`mbxval.reference.scenario`)
    ``scenario_names()`` -- the built-in scenarios; ``load_scenario(name_or_path_or_dict,
    ["run.t_end=10", "nondimensional.q1=0.7885"])`` -- a :class:`Scenario` with ``--set``-style
    edits (any key of the TOML); ``Scenario.with_params(q1=...)``, ``.with_initial(x0)``,
    ``.with_run(t_end=...)`` (its fields only: for the engines you build, not ``compare``),
    ``.to_toml()``; ``scenario_from_params(params, x0)``;
    ``paper_parameters(q1)``, ``NondimParams``, ``PhysicalParams``; ``ScenarioError``.

Engines (:mod:`mbxval.engines`)
    ``engine_names()``, ``available_engines()`` (those whose library imports here),
    ``make_engine(name, scenario, **options)`` -> an :class:`Engine` with its
    :class:`Capabilities`; ``engine.simulate(t_end=..., dt_out=...)`` -> a :class:`Result`
    (``.t``, ``.x``, ``.impacts`` of :class:`Impact`, ``.contacts`` of :class:`ContactPhase`,
    ``.status`` a :class:`Status`, ``.to_xarray()``; component names :data:`STATE_NAMES`);
    ``SimulationError``, ``EngineError``.

Comparisons (:mod:`mbxval.comparisons`)
    ``compare(scenario, engines=[...], reference="reference", options={engine: {...}})`` --
    ``mbxval compare``: every engine against the reference at derived tolerances ->
    :class:`ScenarioOutcome` (``.passed``, ``.pairs`` of :class:`PairComparison`, ``.results``,
    ``.to_xarray()``: error and tolerance per engine and check); ``compare_pair(ref, other,
    scenario, tolerances)`` -- two results you have, under given :class:`Tolerances`;
    ``derive(case, engine_side, reference_side, calibration)`` -- the one derivation of the
    tolerances (:class:`Side`, :class:`DerivedTolerances`, ``load_calibration()``).

Physics audit (:mod:`mbxval.comparisons.analysis.audit`)
    ``audit(result, scenario)`` -> :class:`Audit` (penetration, restitution and the Newton
    rule's residuals, the energy balance; ``.summary()``); ``audit_run(engine)`` -> (result,
    audit, plan), the run sampled as densely as the audit needs (``mbxval audit``).

Lyapunov spectra (:mod:`mbxval.comparisons.analysis.lyapunov`)
    ``lyapunov_spectrum(engine, t_transient=..., t_end=...)`` -> :class:`Spectrum`
    (``.exponents`` in nats per unit time, ``.stderr``, ``.kaplan_yorke``, ``.exponent_sum``
    against ``.contraction_rate``); ``kaplan_yorke(exponents)``.

Studies (:mod:`mbxval.comparisons.studies`; all of it as ``mbxval.studies``)
    ``poincare`` (:class:`PoincareResult`), ``bifurcation`` (:class:`BifurcationSettings`,
    :class:`BifurcationResult`), ``basins`` (:class:`BasinSettings`, :class:`BasinsResult`),
    ``parameter_map`` (:class:`MapSettings`, :class:`ParameterMapResult`: a two-parameter
    plane, ``.to_xarray()``, ``.to_netcdf(path)``),
    ``continuation`` (:class:`ContinuationSettings`, :class:`ContinuationResult`),
    ``curves`` (:class:`CurvesResult`: a located fold, period doubling, Neimark-Sacker point or
    grazing continued in a second parameter, with its codimension-two points),
    ``dynamics`` (:class:`DynamicsSettings`, :class:`DynamicsResult`: Section 5's transitions
    per engine as one engine x transition matrix, ``.to_dict()``, ``.to_xarray()``),
    ``workprecision`` (:class:`WorkPrecisionSettings`, :class:`WorkPrecisionResult`), where
    sweeps run: :class:`SweepOptions`.

``mbxval.__version__``: the installed distribution's version.
"""
from __future__ import annotations

import importlib

#: name -> "module:attribute" (or "module" for a module itself), by the sections above
_EXPORTS = {
    # scenarios
    "load_scenario": "mbxval.reference.scenario:load_scenario",
    "Scenario": "mbxval.reference.scenario:Scenario",
    "ScenarioError": "mbxval.reference.scenario:ScenarioError",
    "scenario_from_params": "mbxval.reference.scenario:scenario_from_params",
    "paper_parameters": "mbxval.reference.params:paper_parameters",
    "NondimParams": "mbxval.reference.params:NondimParams",
    "PhysicalParams": "mbxval.reference.params:PhysicalParams",
    # engines and their results
    "make_engine": "mbxval.engines:make_engine",
    "engine_names": "mbxval.engines:engine_names",
    "available_engines": "mbxval.engines:available_engines",
    "Engine": "mbxval.engines:Engine",
    "Capabilities": "mbxval.engines:Capabilities",
    "Result": "mbxval.reference.results:Result",
    "Impact": "mbxval.reference.results:Impact",
    "ContactPhase": "mbxval.reference.results:ContactPhase",
    "Status": "mbxval.reference.results:Status",
    "STATE_NAMES": "mbxval.reference.results:STATE_NAMES",
    "SimulationError": "mbxval.reference.results:SimulationError",
    "EngineError": "mbxval.reference.results:EngineError",
    # comparisons and their tolerances
    "compare": "mbxval.comparisons.runs.compare:compare",
    "ScenarioOutcome": "mbxval.comparisons.runs.compare:ScenarioOutcome",
    "compare_pair": "mbxval.comparisons.analysis.compare:compare_pair",
    "PairComparison": "mbxval.comparisons.analysis.compare:PairComparison",
    "Tolerances": "mbxval.comparisons.analysis.tolerances:Tolerances",
    "derive": "mbxval.comparisons.analysis.derivation:derive",
    "Side": "mbxval.comparisons.analysis.derivation:Side",
    "DerivedTolerances": "mbxval.comparisons.analysis.derivation:DerivedTolerances",
    "load_calibration": "mbxval.comparisons.analysis.calibration:load_calibration",
    # the physics audit
    "audit": "mbxval.comparisons.analysis.audit:audit_result",
    "audit_run": "mbxval.comparisons.runs.audit:audit_run",
    "Audit": "mbxval.comparisons.analysis.audit:Audit",
    # Lyapunov spectra
    "lyapunov_spectrum": "mbxval.comparisons.analysis.lyapunov:lyapunov_spectrum",
    "Spectrum": "mbxval.comparisons.analysis.lyapunov:Spectrum",
    "kaplan_yorke": "mbxval.comparisons.analysis.lyapunov:kaplan_yorke",
    # the studies
    "studies": "mbxval.comparisons.studies",
    "poincare": "mbxval.comparisons.studies:poincare",
    "PoincareResult": "mbxval.comparisons.studies:PoincareResult",
    "bifurcation": "mbxval.comparisons.studies:bifurcation",
    "BifurcationSettings": "mbxval.comparisons.studies:BifurcationSettings",
    "BifurcationResult": "mbxval.comparisons.studies:BifurcationResult",
    "basins": "mbxval.comparisons.studies:basins",
    "BasinSettings": "mbxval.comparisons.studies:BasinSettings",
    "BasinsResult": "mbxval.comparisons.studies:BasinsResult",
    "parameter_map": "mbxval.comparisons.studies:parameter_map",
    "MapSettings": "mbxval.comparisons.studies:MapSettings",
    "ParameterMapResult": "mbxval.comparisons.studies:ParameterMapResult",
    "continuation": "mbxval.comparisons.studies:continuation",
    "ContinuationSettings": "mbxval.comparisons.studies:ContinuationSettings",
    "ContinuationResult": "mbxval.comparisons.studies:ContinuationResult",
    "curves": "mbxval.comparisons.studies:curves",
    "CurvesResult": "mbxval.comparisons.studies:CurvesResult",
    "dynamics": "mbxval.comparisons.studies.dynamics:dynamics",
    "DynamicsSettings": "mbxval.comparisons.studies.dynamics:DynamicsSettings",
    "DynamicsResult": "mbxval.comparisons.studies.dynamics:DynamicsResult",
    "workprecision": "mbxval.comparisons.studies:workprecision",
    "WorkPrecisionSettings": "mbxval.comparisons.studies:WorkPrecisionSettings",
    "WorkPrecisionResult": "mbxval.comparisons.studies:WorkPrecisionResult",
    "SweepOptions": "mbxval.comparisons.studies:SweepOptions",
}

__all__ = ["scenario_names", *_EXPORTS]


def scenario_names() -> list[str]:
    """The built-in scenarios' names (what ``load_scenario`` and ``mbxval scenarios`` take)."""
    from mbxval.reference.scenario import builtin_scenarios
    return list(builtin_scenarios())


def __getattr__(name: str):
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version
        try:
            value = version("mbxval")
        except PackageNotFoundError:  # a source tree on sys.path, not installed
            value = "0+unknown"
    elif name in _EXPORTS:
        module, _, attr = _EXPORTS[name].partition(":")
        value = importlib.import_module(module)
        value = getattr(value, attr) if attr else value
    else:
        raise AttributeError(f"module 'mbxval' has no attribute {name!r}")
    globals()[name] = value  # resolved once
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__, "__version__"})
