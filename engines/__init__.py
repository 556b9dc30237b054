"""Engines: adapters that run a scenario on a real multibody engine.

Every engine implements :class:`Engine` (build from a scenario, ``simulate``
to a :class:`~mbxval.reference.results.Result`, ``advance`` from a state) and
declares :class:`Capabilities`.  Engines are registered by name and imported
lazily, so a missing optional library only disables its engine.
"""
from __future__ import annotations

import importlib

from ._protocol import Capabilities, Engine, RawRun, output_grid

__all__ = ["Capabilities", "Engine", "RawRun", "output_grid", "ENGINES", "get_engine",
           "engine_names", "make_engine"]

#: name -> "module:Class"
ENGINES = {
    "reference": "mbxval.engines.reference:ReferenceEngine",
    "exudyn-minimal": "mbxval.engines.exudyn_engines:ExudynMinimalEngine",
    "exudyn-redundant": "mbxval.engines.exudyn_engines:ExudynRedundantEngine",
    "exudyn-penalty": "mbxval.engines.exudyn_engines:ExudynPenaltyEngine",
    "pinocchio": "mbxval.engines.pinocchio_engine:PinocchioEngine",
}


def engine_names() -> list[str]:
    return list(ENGINES)


def get_engine(name: str) -> type[Engine]:
    """The engine class registered under ``name``."""
    try:
        target = ENGINES[name]
    except KeyError:
        raise ValueError(f"engine {name!r}: unknown (known: {', '.join(ENGINES)})") from None
    module, cls = target.split(":")
    return getattr(importlib.import_module(module), cls)


def make_engine(name: str, scenario, **options) -> Engine:
    """Build engine ``name`` for ``scenario``."""
    return get_engine(name)(scenario, **options)
