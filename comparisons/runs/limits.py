"""Up-front estimates of memory and time, so that nothing runs unbounded.

Before a long run or a large sweep starts, :func:`check_memory` refuses one whose
results would not fit in memory, and :func:`check_time` one whose estimated
wall time exceeds its limit; both raise a ``ValueError`` (bad input, exit 2)
that says what the estimate is, how it was made and which setting to change.
The time estimate comes from :func:`measure_cost`, a short run of the engine
itself (two forcing periods, or what it reaches in :data:`PROBE_SECONDS`), so it
holds for any engine and setting and is never long itself.  Each command's budget,
with every knob it has, is in :mod:`mbxval.comparisons.cli._budget`.

Limits: :data:`MEMORY_LIMIT` bytes (``$MBXVAL_MEMORY_LIMIT`` overrides it, in
GiB) and the run's own wall-clock limit (the engines' ``wall_clock_limit``
option, default one hour), which also ends a run -- and, as a deadline
(:mod:`mbxval.reference.clock`), a whole command -- that takes longer than
estimated (Status.TIME_LIMIT).
"""
from __future__ import annotations

import math
import os
import time

__all__ = ["MEMORY_LIMIT", "memory_limit", "sample_count", "check_memory", "measure_cost",
           "check_time", "format_seconds", "format_bytes", "PROBE_SECONDS", "TANGENT_FACTOR",
           "RUN_LIMIT", "per_time_unit"]

#: a run's (and a command's) wall-clock limit by default: the engines' wall_clock_limit option
RUN_LIMIT = 3600.0

#: default memory a single command may plan to hold in results (4 GiB)
MEMORY_LIMIT = 4 * 2**30
#: bytes per output sample of a run: t (8) and x (48), twice (engine buffers and the Result)
BYTES_PER_SAMPLE = 2 * 56


def memory_limit() -> int:
    env = os.environ.get("MBXVAL_MEMORY_LIMIT")
    if env is not None:
        try:
            gib = float(env)
        except ValueError:
            gib = math.nan
        if not (math.isfinite(gib) and 0 < gib <= 2**30):
            raise ValueError(f"MBXVAL_MEMORY_LIMIT: expected a positive number of GiB, got {env[:40]!r}")
        return int(gib * 2**30)
    return MEMORY_LIMIT


def format_bytes(n: float) -> str:
    if not math.isfinite(n):
        return "unbounded memory"
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def format_seconds(s: float) -> str:
    if not math.isfinite(s):
        return "for ever"
    if s >= 86400:
        return f"{s / 86400:.3g} days"
    if s >= 3600:
        return f"{s / 3600:.3g} h"
    if s >= 60:
        return f"{s / 60:.3g} min"
    return f"{s:.3g} s"


def sample_count(t0: float, t_end: float, dt_out: float) -> float:
    """Samples of the output grid t0, t0 + dt_out, ..., t_end (2 when dt_out is 0)."""
    if dt_out <= 0:
        return 2.0
    n = (t_end - t0) / dt_out
    return math.floor(n) + 2.0 if math.isfinite(n) else math.inf


def check_memory(nbytes: float, what: str, advice: str) -> None:
    """Refuse (ValueError) a plan that would hold more than :func:`memory_limit` bytes."""
    limit = memory_limit()
    if nbytes > limit:
        raise ValueError(f"{what} would need about {format_bytes(nbytes)} of memory (limit "
                         f"{format_bytes(limit)}, $MBXVAL_MEMORY_LIMIT in GiB); {advice}")


#: wall seconds a cost probe may take (:func:`measure_cost`): a setting that makes the engine
#: slow (steps_per_period = 1e9) is measured on the part of the probe span reached by then
PROBE_SECONDS = 0.5
#: cost of a run with its tangent map relative to the state alone: the state and its six
#: columns (variational: Eq. 26-27; perturbation, forward differences: seven runs)
TANGENT_FACTOR = 7.0


def measure_cost(engine, x0=None, t0: float | None = None, span: float | None = None,
                 seconds: float = PROBE_SECONDS) -> float:
    """Wall seconds per unit of non-dimensional time of ``engine`` here, from a short run.

    The run covers ``span`` (default two forcing periods) from (x0, t0) (default the
    scenario's start), after a short warm-up run (library loading, first calls); its cost
    includes the impacts it meets (a run that stops early, e.g. with impacts accumulating, is
    counted over its whole span: it stops there too).  Each run is bounded by ``seconds`` (a deadline,
    :mod:`mbxval.reference.clock`): a probe that does not finish is measured on the time it
    reached (inf if it reached none), so no setting makes the probe itself long.
    """
    from mbxval.reference import clock
    sc = engine.scenario
    t0 = sc.t0 if t0 is None else float(t0)
    span = 2.0 * sc.period if span is None else float(span)
    x0 = sc.x0 if x0 is None else x0
    cost = math.inf
    for fraction in (0.01, 1.0):  # the warm-up, then the measured run
        start = time.perf_counter()
        t1 = t0 + fraction * span
        with clock.deadline(seconds, "the cost probe's limit") as mine:
            try:
                res = engine.run(x0, t0, [t1], t1)
                # a run that stops early with a named status (impacts accumulate, ...) stops
                # there whatever its span: it is as dear as it was here
                reached = float(res.t_final) if res.status.name == "TIME_LIMIT" else t1
            except clock.WallClockExpired as exc:
                if exc.deadline is not mine or mine is None or mine.what != "the cost probe's limit":
                    raise
                reached = exc.t if exc.t is not None else t0
        elapsed = max(time.perf_counter() - start, 1e-6)
        cost = elapsed / (reached - t0) if reached > t0 else math.inf
    return cost


def per_time_unit(cost: float) -> str:
    return "no progress in the probe" if not math.isfinite(cost) else f"{cost:.3g} s per time unit"


def check_time(seconds: float, limit: float, what: str, how: str, advice: str) -> None:
    """Refuse (ValueError) a plan estimated to run longer than ``limit`` seconds."""
    if seconds > limit:
        raise ValueError(f"{what} is estimated to take {format_seconds(seconds)} ({how}), over its "
                         f"wall-clock limit of {format_seconds(limit)}; {advice}")
