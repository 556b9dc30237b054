"""What the engines' event loops share and that is not under test: options, stop signal,
grazing check, rattle guard, wall-clock limit.

Each engine's integration and event loop stays its own (independence is the
point of a cross-check); what is here decides nothing about the physics:

* :func:`parse_options` -- one set of option names, meanings and defaults
  (:data:`COMMON_OPTIONS`: the run options of a scenario, the rattling rule, the
  penetration tolerance, the wall-clock limit) plus an engine's own
  :class:`Option` s, validated once, errors naming the engine and the option
  (:class:`EngineOptionError`, a ``ValueError``: bad input);
* :class:`Stop` -- raised inside a loop to end a run with a named
  :class:`~mbxval.reference.results.Status` and a message;
* :func:`hermite_min` -- the minimum of the cubic Hermite interpolant of a gap
  over a step (the grazing test: a gap positive at both ends may dip inside);
* :class:`RattleGuard` -- ends a run of ever faster impacts of one point (an
  e = 1 rattle under damping has no finite accumulation point);
* :class:`WallClock` -- the run's wall-clock limit (and a count of the events of the
  last second, for its message).
"""
from __future__ import annotations

import contextlib
import contextvars
import math
import os
import shutil
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mbxval.reference import clock
from mbxval.reference.results import EngineError, Status
from mbxval.reference.scenario import RTOL_MIN

__all__ = ["EngineOptionError", "Option", "COMMON_OPTIONS", "MAX_STIFFNESS", "STIFFNESS_BOUNDS", "parse_options", "check_rk4_step", "Stop",
           "hermite_min", "RattleGuard", "WallClock", "GAP_TOL", "reporting", "cache_dir", "find_compiler",
           "CompilerNotFound", "steps", "step_sizes", "DECADES"]

#: the stiffest compliant wall (non-dimensional k): its contact lasts π/√k >= 3e-10 time units,
#: still resolved by steps at the times a run reaches (a double spaces them 2e-11 apart at
#: t = 1e5); stiffer, the integrators' steps underflow the clock and a run never ends
MAX_STIFFNESS = 1e20
STIFFNESS_BOUNDS = (0.0, MAX_STIFFNESS, "a wall stiffer than 1e20 makes contacts (π/√k) shorter than a "
                    "double resolves at the run's times")

#: a gap below -GAP_TOL (units of l1) is a penetration: an initial state that penetrates is an
#: error, and no engine leaves a gap below it (the default of the ``gap_tol`` option)
GAP_TOL = 1e-9


class EngineOptionError(ValueError):
    """An engine option is unknown or has a bad value; the message names the engine and option."""


@dataclass(frozen=True)
class Option:
    """One engine option: its kind, default and meaning.

    kind: 'positive' (finite number > 0), 'tolerance' (a relative tolerance: at least
    :data:`~mbxval.reference.scenario.RTOL_MIN`), 'nonnegative', 'count' (integer >= minimum),
    'bool', 'choice' (one of ``choices``), 'number' (any finite number);
    default: a value, or ``"run"`` to take the scenario's ``[run]`` field of that name.
    """

    kind: str
    default: Any = None
    doc: str = ""
    choices: tuple = ()
    minimum: int = 0
    #: (lo, hi): a number's range, with why (for its message), e.g. (0, 1e20, "...")
    bounds: tuple = ()


#: options every engine understands (engines add their own, and may change a default)
COMMON_OPTIONS = {
    "integrator": Option("choice", "run", "the integrator (see the engine's capabilities)"),
    "steps_per_period": Option("count", "run", "fixed steps per forcing period 2π/ω1", minimum=4),
    "rtol": Option("tolerance", "run", "relative tolerance of adaptive integrators (at least "
                   "100 ε = 2.2e-14)"),
    "atol": Option("positive", "run", "absolute tolerance (non-dimensional states)"),
    "event_tol": Option("positive", "run", "precision of event times (non-dimensional)"),
    "v_stick": Option("positive", 1e-6, "rattling rule: an impact slower than this (|ḣ⁻|, "
                      "non-dimensional) while the free motion presses into the wall holds the "
                      "point on the wall (or stops the run where the engine cannot)"),
    "persistent_contact": Option("bool", True, "hold resting points on the wall (False: stop "
                                 "with IMPACT_ACCUMULATION instead)"),
    "max_events_per_step": Option("count", 1000, "events allowed within one step 2π/(ω1 N) "
                                  "before Status.MAX_EVENTS", minimum=1,
                                  bounds=(1, 1e6, "the event buffers are sized by it")),
    "max_rattle_impacts": Option("count", 20000, "a run of this many consecutive impacts of one "
                                 "point, each slower and sooner than the last, stops the run "
                                 "(0: never)", minimum=0),
    "gap_tol": Option("positive", GAP_TOL, "penetration tolerance on h_i (units of l1)"),
    "wall_clock_limit": Option("positive", 3600.0, "seconds of wall time after which a run "
                               "stops with Status.TIME_LIMIT"),
}


def _check(engine: str, name: str, spec: Option, value):
    where = f"{engine}: option {name}"
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise EngineOptionError(f"{where}: expected true or false, got {value!r}")
        return value
    if spec.kind == "choice":
        if spec.choices and value not in spec.choices:
            raise EngineOptionError(f"{where}: expected one of {', '.join(map(str, spec.choices))}, "
                                    f"got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise EngineOptionError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise EngineOptionError(f"{where}: must be finite, got {value!r}")
    if spec.kind == "count":
        if v != int(v) or v < spec.minimum:
            raise EngineOptionError(f"{where}: expected an integer >= {spec.minimum}, got {value!r}")
        _bounded(where, spec, v)
        return int(v)
    if spec.kind in ("positive", "tolerance") and v <= 0:
        raise EngineOptionError(f"{where}: must be positive, got {value!r}")
    if spec.kind == "tolerance" and v < RTOL_MIN:
        raise EngineOptionError(f"{where}: {v:g} is below 100 ε = {RTOL_MIN:.2g} (double precision): "
                                "no integrator can meet it; give at least that")
    if spec.kind == "nonnegative" and v < 0:
        raise EngineOptionError(f"{where}: must be non-negative, got {value!r}")
    _bounded(where, spec, v)
    return v


def _bounded(where: str, spec: Option, v: float) -> None:
    if spec.bounds and not spec.bounds[0] <= v <= spec.bounds[1]:
        lo, hi, why = spec.bounds
        raise EngineOptionError(f"{where}: {v:g} is outside [{lo:g}, {hi:g}]: {why}")


def parse_options(engine: str, options: dict, run, own: dict | None = None, *,
                  integrators: tuple = (), defaults: dict | None = None) -> dict:
    """The engine's options, complete and validated: {name: value}.

    engine: its name (for messages); options: as given; run: the scenario's
    ``RunOptions`` (defaults marked ``"run"``); own: the engine's own
    :class:`Option` s (override common ones of the same name); integrators: the
    accepted ``integrator`` values (the first is the default if the scenario's is not
    among them); defaults: changed defaults of common options.  Unknown names are an
    error listing the known ones.
    """
    specs = {**COMMON_OPTIONS, **(own or {})}
    if integrators:
        specs["integrator"] = Option("choice", specs["integrator"].default,
                                     specs["integrator"].doc, choices=tuple(integrators))
    unknown = sorted(set(options) - set(specs))
    if unknown:
        raise EngineOptionError(f"{engine}: option {unknown[0]}: unknown "
                                f"(known: {', '.join(sorted(specs))})")
    out = {}
    for name, spec in specs.items():
        if name in options and options[name] is not None:
            out[name] = _check(engine, name, spec, options[name])
            continue
        default = (defaults or {}).get(name, spec.default)
        if default == "run":
            default = getattr(run, name, None)
            if name == "integrator" and integrators and default not in integrators:
                default = integrators[0]
        out[name] = default
    return out


def check_rk4_step(engine: str, scenario, steps_per_period: int) -> None:
    """Refuse (:class:`EngineOptionError`) a fixed RK4 step T/N (T = 2π/ω1) beyond RK4's
    stability limit on the pendulum's linearisation at rest
    (:func:`mbxval.reference.params.rk4_step_limit`): such a step blows up, or, longer than the
    motion's own time scales (very slow forcing), returns a 'successful' run of nonsense."""
    import math

    from mbxval.reference.params import rk4_step_limit
    period = scenario.period
    h = period / steps_per_period
    limit = rk4_step_limit(scenario.params)
    if h > limit:
        need = math.ceil(period / limit)
        raise EngineOptionError(
            f"{engine}: option steps_per_period (run.steps_per_period): {steps_per_period} steps per "
            f"forcing period 2π/ω1 = {period:.4g} give a fixed RK4 step of {h:.4g}, above RK4's "
            f"stability limit {limit:.3g} on this pendulum's fastest mode; give at least {need:.4g} "
            "steps per period, or integrator = dopri5")


class Stop(Exception):
    """Ends an engine's run early with ``status`` and ``message`` (caught by its own loop)."""

    def __init__(self, status: Status, message: str):
        super().__init__(message)
        self.status, self.message = status, message


def hermite_min(y0: float, d0: float, y1: float, d1: float) -> float:
    """Minimum over s in [0, 1] of the cubic with values y0, y1 and slopes d0, d1 (per unit s).

    A gap known at both ends of a step of length T, with rates r0, r1, has
    d0 = r0 T and d1 = r1 T.
    """
    # p(s) = a s^3 + b s^2 + d0 s + y0
    a = 2 * y0 - 2 * y1 + d0 + d1
    b = -3 * y0 + 3 * y1 - 2 * d0 - d1
    cands = [0.0, 1.0]
    if abs(a) > 1e-300:
        disc = b * b - 3 * a * d0
        if disc >= 0:
            r = math.sqrt(disc)
            cands += [(-b + r) / (3 * a), (-b - r) / (3 * a)]
    elif abs(b) > 1e-300:
        cands.append(-d0 / (2 * b))
    return min(((a * s + b) * s + d0) * s + y0 for s in cands if 0.0 <= s <= 1.0)


class RattleGuard:
    """Counts runs of impacts of one point, each slower and sooner than the one before.

    ``update(constraint, t, speed)`` after every impact (speed = |ḣ⁻|); it returns True
    when a run reaches ``max_impacts`` (0: never).  Any other event (an impact of
    another point, a contact phase) should call :meth:`reset`.  This is the
    reference engine's rule (its C driver has its own copy): an e < 1 accumulation
    reaches v_stick within log(v_stick)/log(e) impacts; an e = 1 rattle under viscous
    damping never does in reasonable time, and this ends it with a message instead.
    """

    def __init__(self, max_impacts: int):
        self.max_impacts = int(max_impacts)
        self.reset()

    def reset(self):
        self.constraint, self.count = None, 0
        self.t = self.dt = self.speed = math.inf

    def update(self, constraint: int, t: float, speed: float) -> bool:
        dt = t - self.t if self.count else math.inf
        if self.count and constraint == self.constraint and speed < self.speed and dt < self.dt:
            self.count += 1
        else:
            self.constraint, self.count, dt = constraint, 1, math.inf
        self.t, self.dt, self.speed = t, dt, speed
        return self.max_impacts > 0 and self.count >= self.max_impacts

    def message(self, engine: str, point: str) -> str:
        return (f"{engine}: impacts accumulate on constraint {self.constraint} (point {point}) at "
                f"t = {self.t:.12g}: {self.count} consecutive impacts with shrinking intervals and "
                f"rates (last interval {self.dt:.3g}, |hdot-| = {self.speed:.3g}); raise v_stick "
                "to let the rattling rule hold the point, or max_rattle_impacts")


#: the progress callback of the run in progress (see :func:`reporting`)
_PROGRESS: contextvars.ContextVar = contextvars.ContextVar("mbxval_progress", default=None)


@contextlib.contextmanager
def reporting(callback: Callable[[float], None] | None):
    """Within this block every :class:`WallClock` check reports the run's time t to ``callback``
    (what :meth:`mbxval.engines.Engine.run` uses for progress bars)."""
    token = _PROGRESS.set(callback)
    try:
        yield
    finally:
        _PROGRESS.reset(token)


class WallClock:
    """A run's wall-clock limit: :meth:`check` raises :class:`Stop` (Status.TIME_LIMIT) once
    ``limit`` seconds have passed -- or the command's deadline (:mod:`mbxval.reference.clock`),
    whichever comes first -- naming the engine, the time reached and ``cause()``.

    Engines call :meth:`check` once per step; it also reports the time reached to the
    progress callback of :func:`reporting`, if any (at most ten times a second).
    A loop may note its events (impacts) with :meth:`event`; :meth:`recent` counts those
    of the last second of wall time, for a ``cause`` such as "N impacts in the last second".
    """

    def __init__(self, engine: str, limit: float, cause: Callable[[], str] | None = None):
        self.engine, self.limit = engine, float(limit)
        # the command's deadline (mbxval.reference.clock), when it comes first
        self.deadline = None
        left = clock.remaining()
        if left < self.limit:
            self.limit, self.deadline = max(left, 0.0), clock.current()
        self.cause = cause
        self.start = time.perf_counter()
        self._progress = _PROGRESS.get()
        self._shown = 0.0
        self._events: deque[float] = deque()

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def event(self) -> None:
        """Note one event (an impact) now; only those of the last second are kept."""
        now = time.perf_counter()
        self._events.append(now)
        while self._events[0] < now - 1.0:
            self._events.popleft()

    def recent(self) -> int:
        """How many events :meth:`event` noted in the last second of wall time."""
        now = time.perf_counter()
        while self._events and self._events[0] < now - 1.0:
            self._events.popleft()
        return len(self._events)

    def check(self, t: float, t_end: float) -> None:
        if self._progress is not None:
            now = time.perf_counter()
            if now - self._shown > 0.1:
                self._shown = now
                self._progress(t)
        if self.elapsed > self.limit:
            why = f": {self.cause()}" if self.cause is not None else ""
            d = self.deadline
            limit = f"{d.what} of {d.limit:g} s" if d is not None else f"wall-clock limit of {self.limit:g} s"
            raise Stop(Status.TIME_LIMIT, f"{self.engine}: {limit} reached at t = {t:.6g} of {t_end:.6g}{why}")


# ------------------------------------------------------- compiled code (reference, Siconos) --

class CompilerNotFound(EngineError):
    """No C compiler: install gcc or set CC."""


def cache_dir() -> Path:
    """Per-user cache: $MBXVAL_CACHE, else $XDG_CACHE_HOME/mbxval, else ~/.cache/mbxval."""
    env = os.environ.get("MBXVAL_CACHE")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "mbxval"


def find_compiler() -> str:
    """The C compiler: $CC if set, else gcc, else cc; :class:`CompilerNotFound` otherwise."""
    env = os.environ.get("CC")
    candidates = [env] if env else ["gcc", "cc"]
    for c in candidates:
        exe = shutil.which(c.split()[0]) if c else None
        if exe:
            return c
    raise CompilerNotFound(
        "no C compiler found (looked for "
        + (f"CC={env!r}" if env else "gcc, cc") + "): install gcc or set CC")


# -------------------------------------------------- values of the work-precision lines --

def steps(*ns) -> tuple[int, ...]:
    """Steps per period (or per contact) of a work-precision line."""
    return tuple(int(n) for n in ns)


def step_sizes(*ns) -> tuple[float, ...]:
    """Fixed steps 2π/N (non-dimensional; ω1 = 1 on the study's scenarios)."""
    return tuple(2.0 * math.pi / n for n in ns)


#: tolerances 1e-4 ... 1e-12, a decade apart
DECADES = tuple(10.0 ** -k for k in range(4, 13))
