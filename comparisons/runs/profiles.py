"""Check profiles: which scenarios run on which engines, at which settings.

The built-in profiles are ``profiles/*.toml`` beside this module: ``ci`` (the
CI gate, about two minutes on two cores), ``full`` (long chaotic runs,
statistics beyond the predictability horizon, Lyapunov spectra) and ``paper``
(the scenarios of the committed verification report).  A profile file of
one's own works the same way.  A profile names checks and engine settings;
it holds no accuracy tolerance: those are derived from the engines' error laws
(:mod:`mbxval.comparisons.analysis.derivation`), the same for every command.
What a profile still sets by hand (``by_hand``) carries its reason, which the
report prints.

The file format, every key documented, is :data:`PROFILE_FORMAT` (printed by
`mbxval check --help`).
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..analysis.tolerances import Tolerances

__all__ = ["PROFILE_DIR", "PROFILE_FORMAT", "Profile", "CheckSpec", "load_profile", "select_engines",
           "capabilities_match", "method_tolerances", "parse_by_hand"]

PROFILE_DIR = Path(__file__).with_name("profiles")

PROFILE_FORMAT = """Profile file (TOML), every key documented::

    description = "..."            # one line, shown in the report
    workers = 2                    # optional: processes (default: the CPU count)
    timeout = 120                  # optional: wall-clock limit per engine run [s]

    [tolerances]                   # optional: the comparison method's parameters (horizon_safety,
    alpha = 0.01                   # initial_periods, lambda_chaos, delta_floor, alpha,
                                   # min_section_points, energy_batches, spectrum_sigma,
                                   # spectrum_floor); the accuracy tolerances and the matching
                                   # windows are derived (`mbxval tolerances`), never set here

    [options]                      # optional: engine options of every check (a check's own
    drake = { stiffness = 1e8 }    # options table adds to them)

    [[check]]
    name = "smooth"                # unique; the testcases are CHECK/ENGINE
    scenario = "smooth"            # built-in name, or a TOML file relative to the profile
    set = ["run.t_end=20"]         # optional: --set overrides of the scenario
    engines = ["pinocchio"]        # engines compared with the reference, or "all"
    when = { persistent_contact = true }   # optional: keep only engines declaring these
                                   # capabilities (a tuple capability: contains one of them)
    reference = "reference"        # optional
    tolerances = { ... }           # optional: this check's method parameters
    by_hand = { contact_time_tol = { value = 1e-6, why = "..." } }   # optional: a tolerance
                                   # set by hand instead of derived, with the reason the
                                   # report prints (a requirement, not a measured law)
    lambda1 = 0.06                 # optional: largest exponent for the horizon, or "auto"
                                   # (default: the reference's finite-time exponent along
                                   # the run) or "none" (no horizon: the whole run pointwise)
    spectra = false                # optional: also compare Lyapunov spectra (true: of every
                                   # engine; or a list of engines)
    spectrum = { t_transient = 100.0, t_end = 1000.0 }    # optional: spectrum options (default:
                                   # the scenario's [lyapunov] window; also stop_stderr, blocks)
    spectrum_perturbation = { t_end = 300.0 }   # optional: changes for engines whose spectrum
                                   # is by perturbation (7 runs per period: a shorter window)
    options = { pinocchio = { integrator = "rk45" } }     # optional: engine options
    expect = { exudyn-penalty = { kind = "divergence", growth_rate = [0.1, 0.5],
               window = [2.6, 7.9], reason = "..." } }  # optional: stated findings (kind
                                   # "limitation" or "divergence", with its optional time window:
                                   # shown as KNOWN LIMITATION / EXPECTED DIVERGENCE, never PASS;
                                   # see mbxval.comparisons.analysis.expectations)
    timeout = 60                   # optional: this check's limit per engine run [s]
    table1 = "5b/c"                # optional: the paper's Table 1 column shown by `mbxval report`
                                   # (a key of mbxval.comparisons.analysis.table1.PAPER_TABLE1)
"""

_PROFILE_KEYS = {"description", "workers", "timeout", "tolerances", "options", "check"}
_CHECK_KEYS = {"name", "scenario", "set", "engines", "when", "reference", "tolerances", "by_hand", "expect",
               "lambda1", "spectra", "spectrum", "spectrum_perturbation", "options", "timeout", "table1"}


@dataclass
class CheckSpec:
    """One [[check]] of a profile, validated."""

    name: str
    scenario: str
    overrides: list
    engines: list
    reference: str
    tolerances: Tolerances
    lambda1: float | None
    spectra: object
    spectrum: dict
    options: dict
    timeout: float | None
    table1: str | None = None
    spectrum_perturbation: dict = field(default_factory=dict)
    #: engine -> Expectation (a known limitation or an expected divergence)
    expect: dict = field(default_factory=dict)
    #: tolerance -> (value, why): set by hand instead of derived
    by_hand: dict = field(default_factory=dict)


@dataclass
class Profile:
    """A profile: its checks plus the profile-wide method parameters and options (what `compare` uses)."""

    name: str
    description: str
    workers: int | None
    checks: list = field(default_factory=list)
    path: Path | None = None
    tolerances: Tolerances = field(default_factory=Tolerances)
    timeout: float | None = None
    options: dict = field(default_factory=dict)


def _profile_path(profile: str) -> Path:
    path = PROFILE_DIR / f"{profile}.toml"
    if path.is_file():
        return path
    path = Path(profile)
    if path.is_dir():
        raise ValueError(f"--profile {profile!r}: is a directory, not a profile file (TOML)")
    if path.is_file():
        return path
    known = ", ".join(sorted(p.stem for p in PROFILE_DIR.glob("*.toml")))
    raise ValueError(f"--profile {profile!r}: not a built-in profile ({known}) and no such file")


def _unknown(where: str, table: dict, allowed: set):
    if not isinstance(table, dict):
        raise ValueError(f"{where}: expected a table, got {table!r}")
    extra = sorted(set(table) - allowed)
    if extra:
        raise ValueError(f"{where}.{extra[0]}: unknown key (allowed: {', '.join(sorted(allowed))})")


def method_tolerances(table, where: str = "tolerances") -> Tolerances:
    """The comparison method's parameters of ``table`` on the defaults; an accuracy tolerance or a
    matching window is refused (they are derived: :mod:`mbxval.comparisons.analysis.derivation`)."""
    from ..analysis.derivation import ACCURACY_FIELDS
    if not isinstance(table, dict):
        raise ValueError(f"{where}: expected a table of tolerances")
    for key in table:
        if key in ACCURACY_FIELDS or key in ("match_window", "impact_exclusion", "impact_speed_floor"):
            raise ValueError(f"{where}.{key}: derived from the engines' error laws (see `mbxval tolerances`), "
                             "not set in a profile; a requirement set by hand goes in the check's "
                             "by_hand table with its reason")
    return Tolerances().updated(table, where=where)


def parse_by_hand(table, where: str = "by_hand") -> dict:
    """``{tolerance: {value, why}}`` -> {tolerance: (value, why)}, validated (the reason is required)."""
    if not isinstance(table, dict):
        raise ValueError(f"{where}: expected a table of {{value, why}} tables")
    out = {}
    for key, spec in table.items():
        if key not in Tolerances.keys():
            raise ValueError(f"{where}.{key}: unknown tolerance (known: {', '.join(Tolerances.keys())})")
        _unknown(f"{where}.{key}", spec, {"value", "why"})
        why = spec.get("why")
        if not isinstance(why, str) or not why.strip():
            raise ValueError(f"{where}.{key}.why: state why it is set by hand (the report prints it)")
        value = spec.get("value")
        Tolerances().updated({key: value}, where=f"{where}.{key}")
        out[key] = (float(value), why.strip())
    return out


def _timeout(where: str, v):
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
        raise ValueError(f"{where}: expected a positive number of seconds, got {v!r}")
    return float(v)


def load_profile(profile: str) -> Profile:
    """A profile by built-in name (``ci``, ``full``) or path, validated (errors name the key)."""
    from mbxval.engines import ENGINES
    from mbxval.reference.scenario import builtin_scenarios
    path = _profile_path(profile)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"--profile {profile}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise ValueError(f"--profile {profile}: cannot be read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"--profile {profile}: invalid TOML: {exc}") from None
    _unknown("profile", data, _PROFILE_KEYS)
    base_options = data.get("options", {})
    _unknown("options", base_options, set(ENGINES))
    for engine, opts in base_options.items():
        _unknown(f"options.{engine}", opts, set(opts))  # a table
    base = method_tolerances(data.get("tolerances", {}), where="tolerances")
    timeout = _timeout("timeout", data.get("timeout"))
    workers = data.get("workers")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers: expected a positive integer, got {workers!r}")
    checks = data.get("check", [])
    if not isinstance(checks, list) or not checks:
        raise ValueError("check: a profile needs at least one [[check]]")
    out = Profile(name=path.stem, description=str(data.get("description", "")), workers=workers, path=path,
                  tolerances=base, timeout=timeout, options=base_options)
    seen = set()
    for i, c in enumerate(checks):
        where = f"check[{i}]"
        _unknown(where, c, _CHECK_KEYS)
        for key in ("name", "scenario", "engines"):
            if key not in c:
                raise ValueError(f"{where}.{key}: missing")
        name = str(c["name"])
        if name in seen or "/" in name or "|" in name:
            raise ValueError(f"{where}.name: {name!r} is repeated or contains '/' or '|'")
        seen.add(name)
        scen = str(c["scenario"])
        if scen not in builtin_scenarios():
            rel = (path.parent / scen)
            if not rel.is_file():
                raise ValueError(f"{where}.scenario: {scen!r} is not a built-in scenario "
                                 f"({', '.join(builtin_scenarios())}) and no such file")
            scen = str(rel)
        engines = c["engines"]
        if engines == "all":  # every engine available here
            from mbxval.engines import available_engines
            engines = available_engines()
        if not isinstance(engines, list) or not all(isinstance(e, str) for e in engines):
            raise ValueError(f"{where}.engines: expected a list of engine names or \"all\"")
        reference = str(c.get("reference", "reference"))
        for e in engines + [reference]:
            if e not in ENGINES:
                raise ValueError(f"{where}.engines: unknown engine {e!r} (known: {', '.join(ENGINES)})")
        if "when" in c:
            engines = select_engines(engines, c["when"], f"{where}.when")
        sets = c.get("set", [])
        if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
            raise ValueError(f"{where}.set: expected a list of \"KEY=VALUE\" strings")
        lam = c.get("lambda1", "auto")
        if isinstance(lam, str) and lam in ("auto", "none"):
            lam = None if lam == "none" else "auto"
        elif isinstance(lam, bool) or not isinstance(lam, (int, float)):
            raise ValueError(f"{where}.lambda1: expected a number, \"auto\" or \"none\", got {lam!r}")
        else:
            lam = float(lam)
        table1 = c.get("table1")
        if table1 is not None:
            from ..analysis.table1 import PAPER_TABLE1
            if table1 not in PAPER_TABLE1:
                raise ValueError(f"{where}.table1: {table1!r} is not a column of Table 1 "
                                 f"({', '.join(PAPER_TABLE1)})")
        expect = _expectations(f"{where}.expect", c.get("expect", {}), engines)
        options = c.get("options", {})
        _unknown(f"{where}.options", options, set(ENGINES))
        options = {e: {**base_options.get(e, {}), **options.get(e, {})}
                   for e in set(base_options) | set(options)}
        spectrum = c.get("spectrum", {})
        sp_pert = c.get("spectrum_perturbation", {})
        for key, val in (("spectrum", spectrum), ("spectrum_perturbation", sp_pert)):
            if not isinstance(val, dict):
                raise ValueError(f"{where}.{key}: expected a table of spectrum options")
        spectra = c.get("spectra", False)
        if isinstance(spectra, list):
            bad = [e for e in spectra if e not in engines + [reference]]
            if bad:
                raise ValueError(f"{where}.spectra: {bad[0]!r} is not an engine of this check")
        elif not isinstance(spectra, bool):
            raise ValueError(f"{where}.spectra: expected true, false or a list of engines")
        out.checks.append(CheckSpec(
            name=name, scenario=scen, overrides=sets, engines=engines, reference=reference,
            tolerances=_check_tolerances(base, c.get("tolerances", {}), f"{where}.tolerances"),
            by_hand=parse_by_hand(c.get("by_hand", {}), f"{where}.by_hand"),
            lambda1=lam, spectra=spectra, spectrum=spectrum, spectrum_perturbation=sp_pert, options=options,
            timeout=_timeout(f"{where}.timeout", c.get("timeout", timeout)), table1=table1,
            expect=expect))
    return out


def _check_tolerances(base: Tolerances, table, where: str) -> Tolerances:
    method_tolerances(table, where)  # refuses the derived ones
    return base.updated(table, where=where)


def _expectations(where: str, table, engines) -> dict:
    from ..analysis.expectations import Expectation
    _unknown(where, table, set(engines))
    out = {}
    for engine, spec in table.items():
        _unknown(f"{where}.{engine}", spec, {"kind", "reason", "growth_rate", "window"})
        g, w = spec.get("growth_rate"), spec.get("window")
        try:
            out[engine] = Expectation(engine=engine, kind=str(spec.get("kind", "")),
                                      reason=str(spec.get("reason", "")),
                                      growth_rate=tuple(float(v) for v in g) if g is not None else None,
                                      window=tuple(float(v) for v in w) if w is not None else None)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None
    return out


def select_engines(engines: list, when: dict, where: str = "when") -> list:
    """The engines among ``engines`` whose capabilities match ``when`` (see :func:`capabilities_match`)."""
    from mbxval.engines import get_engine

    if not isinstance(when, dict) or not when:
        raise ValueError(f"{where}: expected a table of capability = value")
    keep = []
    for e in engines:
        try:
            caps = get_engine(e).capabilities
        except ImportError:
            keep.append(e)  # cannot tell: run it, and let the run report the missing library
            continue
        if capabilities_match(caps, when, where.rsplit(".when", 1)[0]):
            keep.append(e)
    return keep


def capabilities_match(caps, when: dict, where: str) -> bool:
    """Whether ``caps`` has every capability = value of ``when`` (tuple capabilities: contains it)."""
    for key, want in when.items():
        if not hasattr(caps, key):
            raise ValueError(f"{where}.when.{key}: not a capability (known: "
                             f"{', '.join(caps.to_dict())})")
        have = getattr(caps, key)
        wants = want if isinstance(want, list) else [want]
        values = have if isinstance(have, tuple) else (have,)
        if not any(w in values for w in wants):
            return False
    return True
