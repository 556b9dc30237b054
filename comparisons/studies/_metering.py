"""The forcing periods a study's work integrates, and their cost, counted where the work runs.

A period map, a tangent map, an orbit's measures or a sweep point counts its periods here
(:func:`metered`, :func:`count`) into every open :func:`counted_periods` tally of its process.
A study reads a block's work in periods (e.g. a dynamics cell's, whose estimate for another
engine is that work at the engine's cost per period) and its measured seconds per period, and
may watch the tally as it grows (a cell that projects its own time and stops past its budget).
Nothing counted changes a result.
"""
from __future__ import annotations

import time
from contextlib import contextmanager

__all__ = ["counted_periods", "metered", "count", "uncounted"]

#: the open :func:`counted_periods` tallies
_TALLIES: list[dict] = []


@contextmanager
def counted_periods(watch=None):
    """Count the forcing periods integrated within the block, as ``tally["periods"]``.

    A period map counts k periods, its perturbation tangent k × (1 + 12) central (1 + 6
    forward) -- the nominal run and the perturbed copies --, a variational tangent k (one run
    carrying the tangent), an orbit's measures k, a sweep point its transient and sampled
    periods.  By kind, ``tally["flow"]`` (runs without the tangent) and ``tally["tangent"]``
    (tangent maps): ``done``, the periods of their calls, ``runs``, the runs per period of the
    last call (None before one), ``first``, (periods, seconds) of the first call (whose time may hold an engine's
    construction), and ``periods``, ``seconds`` of the calls after it, from which a cost per
    period is measured.  ``watch(tally)`` is called after every counted call (a
    study's projection of its cost; what it raises ends the block's work)."""
    tally = {"periods": 0.0, "watch": watch,
             "flow": {"calls": 0, "done": 0.0, "periods": 0.0, "seconds": 0.0, "runs": None},
             "tangent": {"calls": 0, "done": 0.0, "periods": 0.0, "seconds": 0.0, "runs": None}}
    _TALLIES.append(tally)
    try:
        yield tally
    finally:
        _TALLIES.remove(tally)


def count(kind: str, k: float, seconds: float, runs: int = 1) -> None:
    """Count a finished call of ``kind`` ('flow' or 'tangent') over k periods (``runs`` runs
    of them), which took ``seconds``."""
    for tally in list(_TALLIES):
        if tally.get("paused"):
            continue
        tally["periods"] += k * runs
        m = tally[kind]
        m["calls"] += 1
        m["done"] += k
        m["runs"] = runs
        if m["calls"] == 1:
            m["first"] = (k, seconds)
        else:
            m["periods"] += k
            m["seconds"] += seconds
    for tally in list(_TALLIES):
        if tally["watch"] is not None and not tally.get("paused"):
            tally["watch"](tally)


@contextmanager
def uncounted():
    """Within the block nothing is counted (work done for a block's bookkeeping, not its own:
    e.g. the reference's maps beside an engine's)."""
    paused = [t for t in _TALLIES if not t.get("paused")]
    for t in paused:
        t["paused"] = True
    try:
        yield
    finally:
        for t in paused:
            t["paused"] = False


@contextmanager
def metered(kind: str, k: float, runs: int = 1):
    """:func:`count` the call of ``kind`` over k periods that completes in the block."""
    if not _TALLIES:
        yield
        return
    t0 = time.perf_counter()
    yield
    count(kind, k, time.perf_counter() - t0, runs)
