"""Engines: adapters that run a scenario on a real multibody engine.

Every engine implements :class:`Engine` (:mod:`.protocol`: build from a scenario;
``simulate`` to a :class:`~mbxval.reference.results.Result`, ``advance`` from a
state, ``flow`` span by span, ``tangent`` for spectra) and declares
:class:`Capabilities`.  One subpackage per engine family (``reference``,
``exudyn``, ``pinocchio``, ...), each with its own integration and event loop;
:mod:`.plumbing` holds what they share that is not under test.  Engines are
registered by name through the entry-point group :data:`GROUP` (the built-ins as any
plug-in) and imported lazily, so a missing library only disables its engine; an engine class
carries all that the rest of mbxval knows of it (label, colour, library, install command,
error law, work-precision lines, model probes).
"""
from __future__ import annotations

from importlib import metadata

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
           "engine_names", "make_engine", "available_engines", "unavailable_reason", "model_probes", "probe_families",
           "engine_classes", "install_hint", "provided_by", "GROUP", "ModelProbe", "PROBE_QUANTITIES"]

#: the entry-point group engines register in (the built-ins too: pyproject.toml's
#: ``[project.entry-points."mbxval.engines"]``); an engine in a separately installed package
#: declares ``<name> = "<module>:<EngineClass>"`` there and appears in every command
GROUP = "mbxval.engines"


def _entry_points() -> dict[str, metadata.EntryPoint]:
    """name -> entry point: the reference first, mbxval's other engines by name, then plug-ins
    by name; a name registered twice keeps mbxval's (or the first plug-in's)."""
    eps = list(metadata.entry_points(group=GROUP))
    own = sorted((ep for ep in eps if ep.dist is not None and ep.dist.name == "mbxval"),
                 key=lambda ep: (ep.name != "reference", ep.name))
    others = sorted((ep for ep in eps if ep not in own), key=lambda ep: ep.name)
    out: dict[str, metadata.EntryPoint] = {}
    for ep in own + others:
        out.setdefault(ep.name, ep)
    return out


_EPS = _entry_points()

#: name -> "module:Class" of every registered engine (see :data:`GROUP`)
ENGINES = {name: ep.value for name, ep in _EPS.items()}


def engine_names() -> list[str]:
    return list(ENGINES)


def provided_by(name: str) -> str | None:
    """The distribution that registers engine ``name`` ("mbxval" for the built-ins)."""
    ep = _EPS.get(name)
    return ep.dist.name if ep is not None and ep.dist is not None else None


def get_engine(name: str) -> type[Engine]:
    """The engine class registered under ``name`` (ImportError if its module cannot be imported)."""
    try:
        ep = _EPS[name]
    except KeyError:
        raise ValueError(f"engine {name!r}: unknown (known: {', '.join(ENGINES)})") from None
    cls = ep.load()
    if not (isinstance(cls, type) and issubclass(cls, Engine)):
        raise TypeError(f"engine {name!r}: entry point {ep.value} (from {provided_by(name)}) is not "
                        "a subclass of mbxval.engines.Engine")
    if cls.name != name:
        raise TypeError(f"engine {name!r}: entry point {ep.value} names its class {cls.name!r}; "
                        "the registered name and the class's ``name`` must agree")
    return cls


def install_hint(name: str) -> str:
    """How to install the library of engine ``name`` (its class's ``install``, else its package)."""
    try:
        hint = get_engine(name).install
    except ImportError:
        hint = ""
    dist = provided_by(name)
    return hint or (f"pip install {dist}" if dist else "")


def unavailable_reason(name: str) -> str | None:
    """None if engine ``name`` can be used here, else why not (its library is missing) and how to
    install it.

    An engine whose library lives outside this Python (Siconos, under the system Python) is
    importable here but unavailable when its ``version()`` cannot find the library."""
    from mbxval.reference.results import EngineError
    try:
        get_engine(name).version()
    except (ImportError, EngineError) as exc:
        hint = install_hint(name)
        return f"{type(exc).__name__}: {exc}" + (f" (install: {hint})" if hint else "")
    return None


def available_engines() -> list[str]:
    """The registered engines whose libraries import here."""
    return [n for n in ENGINES if unavailable_reason(n) is None]


def engine_classes(*, available: bool = False) -> dict[str, type[Engine]]:
    """name -> class of the registered engines whose modules import (only the usable ones with
    ``available``)."""
    out = {}
    for name in ENGINES:
        try:
            cls = get_engine(name)
        except ImportError:
            continue
        if not available or unavailable_reason(name) is None:
            out[name] = cls
    return out


def make_engine(name: str, scenario, **options) -> Engine:
    """Build engine ``name`` for ``scenario``."""
    return get_engine(name)(scenario, **options)


def probe_families() -> dict[str, type[Engine]]:
    """family -> the first engine class declaring it (:attr:`Engine.probe_family`): what
    ``mbxval crosscheck`` compares with the reference model."""
    out: dict[str, type[Engine]] = {}
    for cls in engine_classes().values():
        if cls.probe_family:
            out.setdefault(cls.probe_family, cls)
    return out


def model_probes(family: str, physical) -> list:
    """The model probes of an engine family (see :func:`probe_families`) for ``physical``."""
    families = probe_families()
    if family not in families:
        raise ValueError(f"engine family {family!r}: unknown (known: {', '.join(families)})")
    return families[family].model_probes(physical)
