"""What a comparison is checked for before any engine runs: something to compare, perturbations
that name engines that run, and every engine buildable with its options on its scenario.

The engine runs of ``compare``, ``check`` and ``report`` happen in worker processes, where a
bad engine option (a profile's ``options = { mujoco = { timestep = -1 } }``) or a scenario an
engine cannot take (e = 0 on MuJoCo's soft wall) would only surface after the other runs, as
a failed job.  :func:`check_engines` builds each engine in this process first (milliseconds
each, the libraries once loaded), so such a case is bad input, named, before any work.
"""
from __future__ import annotations

__all__ = ["require_comparison", "check_perturbations", "check_engines", "preflight_checks"]


def require_comparison(engines, reference: str, where: str) -> list[str]:
    """The engines other than the reference; a ValueError naming ``where`` if there are none."""
    others = [e for e in dict.fromkeys(engines) if e != reference]
    if not others:
        given = ", ".join(dict.fromkeys(engines)) or "none"
        raise ValueError(f"{where}: nothing to compare: no engine besides the reference {reference!r} "
                         f"(engines: {given})")
    return others


def check_perturbations(perturb: dict, engines, reference: str, flag: str = "--perturb") -> None:
    """Every perturbed engine runs (is among ``engines`` or is the reference)."""
    run = set(engines) | {reference}
    for engine, assignments in (perturb or {}).items():
        if engine not in run:
            raise ValueError(f"{flag} {engine}:{assignments[0]}: engine {engine!r} is not run here "
                             f"(engines: {', '.join(dict.fromkeys([reference, *engines]))})")


def check_engines(scenario, engines, options: dict | None, where: str) -> None:
    """Build every engine on ``scenario`` with its ``options`` ({engine: {...}}): an option or a
    scenario it refuses is a ValueError naming ``where`` (and the engine's own message)."""
    from mbxval.engines import make_engine, unavailable_reason
    from mbxval.reference.results import EngineError
    for name in dict.fromkeys(engines):
        if unavailable_reason(name):
            continue  # reported by the run as a missing library
        opts = (options or {}).get(name, {})
        try:
            make_engine(name, scenario, **opts)
        except (ValueError, EngineError) as exc:
            raise ValueError(f"{where}: {' '.join(str(exc).split())}") from None


def preflight_checks(checks, perturb: dict | None = None) -> None:
    """A profile's checks (:class:`~.profiles.CheckSpec`) before any run: each compares
    something, each engine builds with the check's options on its scenario (as perturbed)."""
    from mbxval.reference import load_scenario

    from .compare import perturb_scenario
    for c in checks:
        where = f"check {c.name}"
        require_comparison(c.engines, c.reference, f"{where}.engines")
        sc = load_scenario(c.scenario, list(c.overrides))
        for engine in dict.fromkeys([c.reference, *c.engines]):
            target = sc
            if perturb and engine in perturb:
                target = perturb_scenario(sc, perturb[engine], strict=False) or sc
            check_engines(target, [engine], c.options, f"{where}, engine {engine}")
