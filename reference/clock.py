"""A command's wall-clock limit: one deadline for everything run within a block.

An engine run has its own ``wall_clock_limit`` (Status.TIME_LIMIT), but a command is made of
many runs (a spectrum's periods, a continuation's shootings, a crosscheck's states), so each
command runs its work inside :func:`deadline`: every engine run started within the block stops
at the deadline (the engines' wall clocks, :class:`mbxval.engines.plumbing.WallClock`, and the
reference driver take the earlier of their own limit and the deadline) and the block's work
ends with :class:`WallClockExpired` -- like ``KeyboardInterrupt`` a ``BaseException``, so that
no ``except Exception`` of a study turns the expired command into a failed point; commands
report it as a run stopped with Status.TIME_LIMIT (exit 1).

Deadlines nest (the earlier one binds) and are per thread and task (a ``ContextVar``); worker
processes do not inherit them (a sweep's main process keeps its own, the workers' runs their
own limits).
"""
from __future__ import annotations

import contextlib
import contextvars
import math
import time
from dataclasses import dataclass

__all__ = ["deadline", "remaining", "expired", "check", "current", "WallClockExpired", "Deadline"]


@dataclass(frozen=True)
class Deadline:
    """A deadline: ``at`` (``time.perf_counter()`` seconds), its ``limit`` [s] and what it is."""

    at: float
    limit: float
    what: str


class WallClockExpired(BaseException):
    """A block's deadline passed; ``deadline`` says which (raised where the work noticed it)."""

    def __init__(self, message: str, deadline: Deadline | None = None, t: float | None = None):
        super().__init__(message)
        self.message, self.deadline, self.t = message, deadline, t


_DEADLINE: contextvars.ContextVar = contextvars.ContextVar("mbxval_deadline", default=None)


@contextlib.contextmanager
def deadline(seconds: float | None, what: str = "the command's wall-clock limit"):
    """Within this block every run ends by ``seconds`` from now (None or inf: no new limit; an
    enclosing earlier deadline still binds).  Yields the binding :class:`Deadline` (or None)."""
    outer = _DEADLINE.get()
    mine = None
    if seconds is not None and math.isfinite(seconds):
        if not seconds > 0:
            raise ValueError(f"deadline: expected a positive number of seconds, got {seconds!r}")
        mine = Deadline(time.perf_counter() + float(seconds), float(seconds), what)
        if outer is not None and outer.at <= mine.at:
            mine = outer
    else:
        mine = outer
    token = _DEADLINE.set(mine)
    try:
        yield mine
    finally:
        _DEADLINE.reset(token)


def current() -> Deadline | None:
    """The deadline binding here, if any."""
    return _DEADLINE.get()


def remaining() -> float:
    """Seconds left before the binding deadline (inf without one; <= 0 once passed)."""
    d = _DEADLINE.get()
    return math.inf if d is None else d.at - time.perf_counter()


def expired() -> bool:
    return remaining() <= 0.0


def check(where: str = "", t: float | None = None) -> None:
    """Raise :class:`WallClockExpired` if the binding deadline has passed (``t``: the
    non-dimensional time the work had reached, if it is a run)."""
    d = _DEADLINE.get()
    if d is not None and time.perf_counter() >= d.at:
        raise WallClockExpired(f"{d.what} of {d.limit:g} s reached{' ' + where if where else ''}", d, t)
