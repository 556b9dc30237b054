"""Scenarios: a frozen problem description (model, initial state, run options).

A scenario is a TOML file.  The model is given either physically::

    [[rods]]                      # three tables, rod 1 first (SI units)
    mass = 1.0                    # kg
    length = 1.0                  # m, joint to joint (rod 3: joint to tip)
    com = 0.5                     # m, upper joint to centre of mass
    inertia = 0.0833              # kg m^2, central, about z
    gravity = 9.81                # (top level) m/s^2
    joint_damping = [0.1, 0.1, 0.1]   # (top level) N m s / rad
    [forcing]
    amplitude = 1.0               # N m
    frequency = 3.0               # rad/s
    [wall]
    depth = 2.5                   # m below the fixed joint (omit the table: no wall)
    restitution = 1.0

or non-dimensionally (``[nondimensional]`` with beta2 beta3 mu2 mu3 nu12 nu13
nu23 c1 c2 c3 q1 omega1 eta lambda2 lambda3 e; ``eta = "inf"`` for no wall),
plus ``[initial] psi, dpsi, t0`` and ``[run] t_end, dt_out, integrator,
steps_per_period, rtol, atol, event_tol`` and optional ``[lyapunov]
t_transient, t_end``.  Times and rates are in seconds and rad/s in a physical
scenario and non-dimensional in a non-dimensional one; :class:`Scenario`
stores everything non-dimensionally (one clock for every engine).
"""
from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .geometry import gaps, penetrating
from .params import NONDIM_FIELDS, NondimParams, ParameterError, PhysicalParams, Scaling, realize, scaling, to_nondim

__all__ = ["Scenario", "ScenarioError", "load_scenario", "builtin_scenarios", "scenario_toml",
           "scenario_from_params",
           "BUILTIN_DIR", "RunOptions", "LyapunovOptions", "RTOL_MIN", "MAX_TIME", "MAX_ANGLE", "MAX_RATE"]

BUILTIN_DIR = Path(__file__).with_name("scenarios")
INTEGRATORS = ("rk4", "dopri5")


class ScenarioError(ValueError):
    """A scenario is malformed or infeasible; the message names the field."""


#: the smallest relative tolerance an integrator can meet: 100 ε (ε = 2.2e-16, double
#: precision); below it error control chases round-off and the steps shrink without end
RTOL_MIN = 100.0 * float(np.finfo(float).eps)
#: times (non-dimensional) within ±MAX_TIME: there a double still resolves 1.2e-7, 5e-5 of the
#: default step 2π/1000; farther out steps and impact times lose their digits (and t + h
#: overflows or stops moving long before 1e308)
MAX_TIME = 1e9
#: angles within ±MAX_ANGLE rad: there a double resolves 1.2e-10 rad, under the penetration
#: tolerance 1e-9 (an angle of 1e300 rad has no digits left for its motion)
MAX_ANGLE = 1e6
#: rates within ±MAX_RATE (non-dimensional): a million radians per unit time, far beyond any
#: step a scenario's integrator takes
MAX_RATE = 1e6


@dataclass(frozen=True)
class RunOptions:
    """Integration options, non-dimensional time.

    t_end: end time; dt_out: output spacing (0: only the final state);
    integrator: 'rk4' (fixed step 2π/(ω1 N), N = steps_per_period) or
    'dopri5' (adaptive, rtol/atol); event_tol: precision of impact times.
    """

    t_end: float = 100.0
    dt_out: float = 0.1
    integrator: str = "rk4"
    steps_per_period: int = 1000
    rtol: float = 1e-10
    atol: float = 1e-12
    event_tol: float = 1e-12


@dataclass(frozen=True)
class LyapunovOptions:
    t_transient: float = 1000.0
    t_end: float = 10000.0


@dataclass(frozen=True)
class Scenario:
    """A frozen problem: parameters, initial state and run options.

    Attributes:
        name: scenario name.
        params: non-dimensional parameters (what the reference integrates).
        physical: physical parameters engines build from (given, or realized
            from ``params`` with mid-length centres of mass).
        units: 'physical' or 'nondimensional' -- how the file gave times/rates.
        x0: initial state (ψ, ψ̇), shape (6,), ψ̇ = dψ/dt non-dimensional.
        t0: initial non-dimensional time.
        run, lyapunov: options (non-dimensional times).
    """

    name: str
    params: NondimParams
    physical: PhysicalParams
    units: str
    x0: np.ndarray
    t0: float
    run: RunOptions
    lyapunov: LyapunovOptions
    description: str = ""
    data: dict = dataclasses.field(default_factory=dict, compare=False, repr=False)

    @property
    def scaling(self) -> Scaling:
        return scaling(self.physical)

    @property
    def time_scale(self) -> float:
        """Non-dimensional time per unit of the scenario's own time (α1 for a physical one, else 1)."""
        return self.scaling.alpha1 if self.units == "physical" else 1.0

    @property
    def period(self) -> float:
        """Forcing period 2π/ω1 (non-dimensional)."""
        return 2.0 * math.pi / self.params.omega1

    @property
    def step(self) -> float:
        """RK4 step 2π/(ω1 N)."""
        return self.period / self.run.steps_per_period

    def with_params(self, **changes) -> Scenario:
        """A copy with some non-dimensional parameters changed (for sweeps)."""
        if self.units == "physical":
            raise ScenarioError("with_params: change a physical scenario through its physical fields")
        nd = self.params.replace(**changes)
        try:
            ph = realize(nd)
        except ParameterError:
            ph = _UNREALIZABLE
        data = copy.deepcopy(self.data)
        data.setdefault("nondimensional", {}).update(changes)
        return dataclasses.replace(self, params=nd, physical=ph, data=data)

    def with_initial(self, x0, t0: float | None = None) -> Scenario:
        x0 = np.asarray(x0, dtype=float).copy()
        _check_feasible(self.params, x0, "initial")
        t0 = self.t0 if t0 is None else float(t0)
        data = copy.deepcopy(self.data)
        k = self.time_scale  # the file's rates and times are per unit of its own time
        data["initial"] = {"psi": x0[:3].tolist(), "dpsi": (x0[3:] * k).tolist(), "t0": t0 / k}
        return dataclasses.replace(self, x0=x0, t0=t0, data=data)

    def with_run(self, **changes) -> Scenario:
        """A copy with some run options changed (non-dimensional times), its ``data`` (what a
        worker process rebuilds the scenario from) changed alike, in the file's own units."""
        k = self.time_scale
        data = copy.deepcopy(self.data)
        data.setdefault("run", {}).update(
            {key: (v / k if key in ("t_end", "dt_out") else v) for key, v in changes.items()})
        return dataclasses.replace(self, run=dataclasses.replace(self.run, **changes), data=data)

    def to_toml(self) -> str:
        return _dump_toml(self.data)


# ------------------------------------------------------------------ parsing --

_TOP = {"name", "description", "rods", "gravity", "joint_damping", "forcing", "wall",
        "nondimensional", "initial", "run", "lyapunov"}
_ROD = {"mass", "length", "com", "inertia"}
_SUB = {
    "forcing": {"amplitude", "frequency"},
    "wall": {"depth", "restitution"},
    "nondimensional": set(NONDIM_FIELDS),
    "initial": {"psi", "dpsi", "t0"},
    "run": {f.name for f in dataclasses.fields(RunOptions)},
    "lyapunov": {f.name for f in dataclasses.fields(LyapunovOptions)},
}


def _num(where: str, v, *, allow_inf=False) -> float:
    if isinstance(v, str) and allow_inf and v.strip().lower() in ("inf", "infinity", "none"):
        return math.inf
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"{where}: expected a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ScenarioError(f"{where}: must be finite, got {v}")
    return v


def _time(where: str, given: float, time_scale: float) -> float:
    """A time given in the scenario's units, non-dimensional, within ±:data:`MAX_TIME`."""
    t = given * time_scale
    if not abs(t) <= MAX_TIME:
        bound = f"±{MAX_TIME:g}" if time_scale == 1.0 else \
            f"±{MAX_TIME / time_scale:g} s (±{MAX_TIME:g} non-dimensional)"
        raise ScenarioError(f"{where}: {given:g}{' s' if time_scale != 1.0 else ''} is beyond {bound}, "
                            "where a double no longer resolves the integration steps and impact times")
    return t


def _vec3(where: str, v) -> list[float]:
    if not isinstance(v, (list, tuple)) or len(v) != 3:
        raise ScenarioError(f"{where}: expected a list of 3 numbers, got {v!r}")
    return [_num(f"{where}[{i}]", x) for i, x in enumerate(v)]


def _check_keys(where: str, table, allowed: set):
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: expected a table, got {table!r}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ScenarioError(f"{where + '.' if where else ''}{unknown[0]}: unknown key "
                            f"(allowed: {', '.join(sorted(allowed))})")


def _check_feasible(nd: NondimParams, x0: np.ndarray, where: str):
    if not np.all(np.isfinite(x0)):
        raise ScenarioError(f"{where}: initial state must be finite, got {x0.tolist()}")
    inside = penetrating(nd, x0)
    if inside:
        i = inside[0]
        raise ScenarioError(f"{where}.psi: the initial state penetrates the wall: "
                            f"h{i+1} = {gaps(nd, x0)[i]:.6g} < 0 (Eq. 36)")


def parse_scenario(data: dict, name: str = "scenario") -> Scenario:
    """Validate a scenario table (as read from TOML) into a :class:`Scenario`."""
    data = copy.deepcopy(data)
    _check_keys("", data, _TOP)
    for key, allowed in _SUB.items():
        if key in data:
            _check_keys(key, data[key], allowed)
    name = str(data.get("name", name))
    has_nd = "nondimensional" in data
    has_ph = "rods" in data
    if has_nd == has_ph:
        raise ScenarioError("model: give exactly one of [nondimensional] or [[rods]]")
    try:
        if has_nd:
            nd_in = data["nondimensional"]
            missing = [k for k in ("beta2", "beta3", "mu2", "mu3", "nu12", "nu13", "nu23")
                       if k not in nd_in]
            if missing:
                raise ScenarioError(f"nondimensional.{missing[0]}: missing")
            vals = {k: _num(f"nondimensional.{k}", v, allow_inf=(k == "eta"))
                    for k, v in nd_in.items()}
            nd = NondimParams(**vals)
            try:
                ph = realize(nd)
            except ParameterError:
                ph = None
            units = "nondimensional"
        else:
            rods = data["rods"]
            if not isinstance(rods, list) or len(rods) != 3:
                raise ScenarioError("rods: expected three [[rods]] tables")
            for i, r in enumerate(rods):
                _check_keys(f"rods[{i}]", r, _ROD)
                for k in sorted(_ROD):
                    if k not in r:
                        raise ScenarioError(f"rods[{i}].{k}: missing")
            get = lambda k: [_num(f"rods[{i}].{k}", r[k]) for i, r in enumerate(rods)]  # noqa: E731
            forcing = data.get("forcing", {})
            wall = data.get("wall", None)
            ph = PhysicalParams(
                mass=get("mass"), length=get("length"), com=get("com"), inertia=get("inertia"),
                gravity=_num("gravity", data.get("gravity", 9.81)),
                joint_damping=_vec3("joint_damping", data.get("joint_damping", [0.0, 0.0, 0.0])),
                forcing_amplitude=_num("forcing.amplitude", forcing.get("amplitude", 0.0)),
                forcing_frequency=_num("forcing.frequency", forcing.get("frequency", 1.0)),
                wall_depth=(math.inf if wall is None else _num("wall.depth", wall.get("depth", math.inf), allow_inf=True)),
                restitution=(1.0 if wall is None else _num("wall.restitution", wall.get("restitution", 1.0))),
            )
            nd = to_nondim(ph)
            units = "physical"
    except ParameterError as exc:
        raise ScenarioError(str(exc)) from None
    if ph is None:
        # a non-dimensional set that is no rod chain: the reference can run it, engines cannot
        ph = _UNREALIZABLE
    sc = scaling(ph) if ph is not _UNREALIZABLE else None
    time_scale = sc.alpha1 if (units == "physical") else 1.0  # t = alpha1 tau

    init = data.get("initial", {})
    if "psi" not in init:
        raise ScenarioError("initial.psi: missing")
    psi0 = _vec3("initial.psi", init["psi"])
    dpsi0 = _vec3("initial.dpsi", init.get("dpsi", [0.0, 0.0, 0.0]))
    x0 = np.array(psi0 + [v / time_scale for v in dpsi0])
    for i, v in enumerate(x0):
        bound, field, unit = ((MAX_ANGLE, f"initial.psi[{i}]", "rad") if i < 3 else
                              (MAX_RATE, f"initial.dpsi[{i - 3}]", "per unit of non-dimensional time"))
        if abs(v) > bound:
            raise ScenarioError(f"{field}: {v:g} is beyond ±{bound:g} {unit}: a double has no digits "
                                "left there for the motion (see mbxval.reference.scenario.MAX_ANGLE)")
    t0 = _time("initial.t0", _num("initial.t0", init.get("t0", 0.0)), time_scale)
    _check_feasible(nd, x0, "initial")

    # times are checked as given (seconds in a physical scenario), then converted
    unit = " s" if units == "physical" else ""
    t0_given = t0 / time_scale
    run_in = dict(data.get("run", {}))
    run_kw = {}
    for k, v in run_in.items():
        if k == "integrator":
            if v not in INTEGRATORS:
                raise ScenarioError(f"run.integrator: expected one of {', '.join(INTEGRATORS)}, got {v!r}")
            run_kw[k] = v
        elif k == "steps_per_period":
            if isinstance(v, bool) or not isinstance(v, int) or v < 4:
                raise ScenarioError(f"run.steps_per_period: expected an integer >= 4, got {v!r}")
            run_kw[k] = v
        else:
            val = _num(f"run.{k}", v)
            if k in ("rtol", "atol", "event_tol") and val <= 0:
                raise ScenarioError(f"run.{k}: must be positive, got {v!r}")
            if k == "rtol" and val < RTOL_MIN:
                raise ScenarioError(f"run.rtol: {val:g} is below 100 ε = {RTOL_MIN:.2g} (double precision): "
                                    "no integrator can meet it; give at least that")
            if k in ("t_end", "dt_out"):
                _time(f"run.{k}", val, time_scale)
            if k == "dt_out" and val < 0:
                raise ScenarioError(f"run.dt_out: must be non-negative (0: only the final state), "
                                    f"got {v!r}{unit}")
            if k == "t_end" and val <= t0_given:
                raise ScenarioError(f"run.t_end: must exceed initial.t0 = {t0_given:g}{unit}, "
                                    f"got {v!r}{unit}")
            if k in ("t_end", "dt_out"):
                val *= time_scale
            run_kw[k] = val
    run = RunOptions(**run_kw)
    if run.t_end <= t0:
        raise ScenarioError(f"run.t_end: must exceed initial.t0 = {t0_given:g}{unit}, got "
                            f"{run.t_end / time_scale:g}{unit} (the default; set run.t_end)")
    ly_in = data.get("lyapunov", {})
    ly_kw = {k: _time(f"lyapunov.{k}", _num(f"lyapunov.{k}", v), time_scale) for k, v in ly_in.items()}
    ly = LyapunovOptions(**ly_kw)
    if ly.t_transient < t0:
        raise ScenarioError(f"lyapunov.t_transient: must be at least initial.t0 = {t0_given:g}{unit}, "
                            f"got {ly.t_transient / time_scale:g}{unit}")
    if ly.t_end <= ly.t_transient:
        raise ScenarioError(f"lyapunov.t_end: must exceed lyapunov.t_transient = "
                            f"{ly.t_transient / time_scale:g}{unit}, got {ly.t_end / time_scale:g}{unit}")
    return Scenario(name=name, params=nd, physical=ph, units=units, x0=x0, t0=t0, run=run,
                    lyapunov=ly, description=str(data.get("description", "")), data=data)


class _Unrealizable:
    """Placeholder for a non-dimensional set with no rod-chain realization."""

    def __getattr__(self, item):
        raise ScenarioError("physical: this non-dimensional set has no realization as a rod "
                            "chain (see mbxval.reference.params.realize); engines other than "
                            "the reference need a physical model")


_UNREALIZABLE = _Unrealizable()


def _apply_override(data: dict, assignment: str):
    if "=" not in assignment:
        raise ScenarioError(f"--set {assignment!r}: expected key=value, e.g. run.t_end=50")
    key, raw = assignment.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    parts = key.split(".")
    node = data
    for i, part in enumerate(parts[:-1]):
        if part.startswith("rods[") and part.endswith("]"):
            try:
                node = node["rods"][int(part[5:-1])]
            except (KeyError, IndexError, ValueError):
                raise ScenarioError(f"--set {key}: no such rod") from None
            continue
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ScenarioError(f"--set {key}: {'.'.join(parts[:i+1])} is not a table")
    node[parts[-1]] = value


def builtin_scenarios() -> dict[str, Path]:
    return {p.stem: p for p in sorted(BUILTIN_DIR.glob("*.toml"))}


def load_scenario(source, overrides=()) -> Scenario:
    """A scenario from a built-in name, a TOML path, a dict, or a Scenario.

    ``overrides`` are ``key=value`` strings (``run.t_end=50``,
    ``nondimensional.q1=0.7885``, ``rods[0].mass=2``) applied before validation.
    """
    if isinstance(source, Scenario) and not overrides:
        return source
    if isinstance(source, Scenario):
        data, name = copy.deepcopy(source.data), source.name
    elif isinstance(source, dict):
        data, name = copy.deepcopy(source), str(source.get("name", "scenario"))
    else:
        src = str(source)
        builtins = builtin_scenarios()
        path = builtins.get(src, Path(src))
        if path.is_dir():
            raise ScenarioError(f"scenario {src!r}: is a directory, not a scenario file (TOML) or "
                                f"a built-in ({', '.join(builtins)})")
        if not path.is_file():
            raise ScenarioError(f"scenario {src!r}: not a built-in ({', '.join(builtins)}) "
                                "and no such file")
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except UnicodeDecodeError as exc:
            raise ScenarioError(f"scenario {src}: not UTF-8 text (byte {exc.start}): a scenario is a "
                                "TOML file") from None
        except OSError as exc:
            raise ScenarioError(f"scenario {src}: cannot be read: {exc.strerror}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"scenario {src}: invalid TOML: {exc}") from None
        name = path.stem
    data.setdefault("name", name)
    for o in overrides:
        _apply_override(data, o)
    return parse_scenario(data, name)


def scenario_from_params(params: NondimParams, x0, *, t0: float = 0.0, run: dict | None = None,
                         lyapunov: dict | None = None, name: str = "scenario") -> Scenario:
    """A non-dimensional scenario from parameters and an initial state x0 (shape (6,))."""
    d = params.as_dict()
    if not params.has_wall:
        d["eta"] = "inf"
    x0 = [float(v) for v in x0]
    data = {"name": name, "nondimensional": d,
            "initial": {"psi": x0[:3], "dpsi": x0[3:], "t0": float(t0)}}
    if run:
        data["run"] = dict(run)
    if lyapunov:
        data["lyapunov"] = dict(lyapunov)
    return parse_scenario(data, name)


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else '"inf"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _dump_toml(data: dict) -> str:
    lines = []
    scalars = {k: v for k, v in data.items() if not isinstance(v, (dict, list)) or
               (isinstance(v, list) and not (v and isinstance(v[0], dict)))}
    for k, v in scalars.items():
        lines.append(f"{k} = {_fmt(v)}")
    for k, v in data.items():
        if isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines.append(f"\n[[{k}]]")
                lines.extend(f"{kk} = {_fmt(vv)}" for kk, vv in item.items())
        elif isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines.extend(f"{kk} = {_fmt(vv)}" for kk, vv in v.items())
    return "\n".join(lines) + "\n"


def scenario_toml(name: str) -> str:
    """The TOML text of a built-in scenario (for ``mbxval scenarios show``)."""
    return builtin_scenarios()[name].read_text()
