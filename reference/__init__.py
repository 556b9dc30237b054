"""The hand-derived reference model of the impacting triple pendulum.

Public API: parameters (:class:`PhysicalParams`, :class:`NondimParams`,
:func:`to_nondim`, :func:`realize`, :func:`paper_parameters`), the symbolic
model (:func:`model`), scenarios (:func:`load_scenario`) and result types.
"""
from .model import EQ24_ORDER, Model, model
from .params import (
                     NONDIM_FIELDS,
                     NondimParams,
                     ParameterError,
                     PhysicalParams,
                     Scaling,
                     identical_rods,
                     paper_parameters,
                     realize,
                     scaling,
                     to_nondim,
)
from .results import ContactPhase, EngineError, Impact, Result, SimulationError, Status
from .scenario import Scenario, ScenarioError, builtin_scenarios, load_scenario

__all__ = [
    "NONDIM_FIELDS", "NondimParams", "ParameterError", "PhysicalParams", "Scaling",
    "identical_rods", "paper_parameters", "realize", "scaling", "to_nondim",
    "EQ24_ORDER", "Model", "model",
    "ContactPhase", "EngineError", "Impact", "Result", "SimulationError", "Status",
    "Scenario", "ScenarioError", "builtin_scenarios", "load_scenario",
]
