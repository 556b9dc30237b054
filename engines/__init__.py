"""Engines: adapters that run a scenario on a real multibody engine.

Every engine implements :class:`Engine` (:mod:`.protocol`: build from a scenario;
``simulate`` to a :class:`~mbxval.reference.results.Result`, ``advance`` from a
state, ``flow`` span by span, ``tangent`` for spectra) and declares
:class:`Capabilities`.  One subpackage per engine family (``reference``,
``exudyn``, ``pinocchio``, ...), each with its own integration and event loop;
:mod:`.plumbing` holds what they share that is not under test.  Engines are
registered by name and imported lazily, so a missing optional library only
disables its engine.
"""
from __future__ import annotations

import importlib

from .laws import ErrorLaw
from .protocol import (
    PROBE_QUANTITIES,
    Capabilities,
    Engine,
    Flow,
    ModelProbe,
    PerturbationTangent,
    RawRun,
    RestartFlow,
    TangentFlow,
    TangentStep,
    output_grid,
    spectrum_method,
)

__all__ = ["ErrorLaw", "Capabilities", "Engine", "Flow", "RawRun", "RestartFlow", "TangentFlow", "TangentStep",
           "PerturbationTangent", "output_grid", "spectrum_method", "ENGINES", "get_engine",
           "engine_names", "make_engine", "available_engines", "unavailable_reason", "model_probes", "PROBES", "ModelProbe", "PROBE_QUANTITIES"]

#: name -> "module:Class"
ENGINES = {
    "reference": "mbxval.engines.reference:ReferenceEngine",
    "exudyn-minimal": "mbxval.engines.exudyn:ExudynMinimalEngine",
    "exudyn-redundant": "mbxval.engines.exudyn:ExudynRedundantEngine",
    "exudyn-penalty": "mbxval.engines.exudyn:ExudynPenaltyEngine",
    "pinocchio": "mbxval.engines.pinocchio:PinocchioEngine",
    "mujoco": "mbxval.engines.mujoco:MuJoCoEngine",
    "drake": "mbxval.engines.drake:DrakeEngine",
    "drake-discrete": "mbxval.engines.drake:DrakeDiscreteEngine",
    "siconos-event-driven": "mbxval.engines.siconos:SiconosEventDrivenEngine",
    "siconos-moreau-jean": "mbxval.engines.siconos:SiconosMoreauJeanEngine",
    "pybullet": "mbxval.engines.pybullet:PyBulletEngine",
    "pybullet-corrected": "mbxval.engines.pybullet:PyBulletCorrectedEngine",
}

#: engine family -> "module:function" returning its model probes for a PhysicalParams
#: (what ``mbxval crosscheck`` compares with the reference model)
PROBES = {
    "pinocchio": "mbxval.engines.pinocchio.probe:probes",
    "exudyn": "mbxval.engines.exudyn.probe:probes",
    "mujoco": "mbxval.engines.mujoco.probe:probes",
    "drake": "mbxval.engines.drake.probe:probes",
    "siconos": "mbxval.engines.siconos.probe:probes",
    "pybullet": "mbxval.engines.pybullet.probe:probes",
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


def unavailable_reason(name: str) -> str | None:
    """None if engine ``name`` can be used here, else why not (its library is missing).

    An engine whose library lives outside this Python (Siconos, under the system Python) is
    importable here but unavailable when its ``version()`` cannot find the library."""
    from mbxval.reference.results import EngineError
    try:
        get_engine(name).version()
    except (ImportError, EngineError) as exc:
        return f"{type(exc).__name__}: {exc}"
    return None


def available_engines() -> list[str]:
    """The registered engines whose libraries import here."""
    return [n for n in ENGINES if unavailable_reason(n) is None]


def make_engine(name: str, scenario, **options) -> Engine:
    """Build engine ``name`` for ``scenario``."""
    return get_engine(name)(scenario, **options)


def model_probes(family: str, physical) -> list:
    """The model probes of an engine family (see :data:`PROBES`) for ``physical`` parameters."""
    module, fn = PROBES[family].split(":")
    return getattr(importlib.import_module(module), fn)(physical)
