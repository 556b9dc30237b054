"""Typed records of the studies: what a sweep task returns, what a study returns.

Every record is a frozen dataclass of plain data (numbers, strings, tuples),
and ``to_dict()`` gives its JSON form, with exactly the keys that the stores,
the figures (:mod:`mbxval.comparisons.report.study_figures`), the commands'
``--json`` output and the tests read.  The studies' results (``BifurcationResult``, ``BasinsResult``, ``PoincareResult``) live
beside the settings they hold, in their study's module.  Records that a results store holds
(:class:`BifurcationPoint`, :class:`BasinCell`) also have ``from_dict()``, the
inverse: ``Record.from_dict(r.to_dict()) == r``.

Sections and cycles are tuples of 6-tuples (x = (ψ1, ψ2, ψ3, ψ̇1, ψ̇2, ψ̇3),
non-dimensional); ``np.asarray`` makes them arrays of shape (n, 6).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["INFEASIBLE", "FAILED", "BifurcationPoint", "Seed", "Transition", "Window",
           "BasinCell", "AttractorGroup", "Attractor", "StepRun", "StepStudy", "states", "as_lists",
           "as_list"]


#: label of an initial state that penetrates the wall (Eq. 36)
INFEASIBLE = -1
#: label of a cell whose run failed (engine error, impact accumulation, ...)
FAILED = -2


# ------------------------------------------------------------- helpers ----

def states(rows) -> tuple[tuple[float, ...], ...]:
    """Rows of numbers (a list of lists, an array (n, 6)) as a tuple of float tuples."""
    return tuple(tuple(float(v) for v in r) for r in rows)


def _floats(v) -> tuple[float, ...] | None:
    return None if v is None else tuple(_number(x) for x in v)


def _number(v) -> float | None:
    """A float, also from the strings a store writes for non-finite values ("inf", "-inf")."""
    return None if v is None else float(v)


def as_lists(rows) -> list | None:
    """Tuples of tuples back to lists of lists (the JSON form); None stays None."""
    return None if rows is None else [list(r) for r in rows]


def as_list(v) -> list | None:
    """A tuple back to a list (the JSON form); None stays None."""
    return None if v is None else list(v)


# --------------------------------------------------------- bifurcation ----

@dataclass(frozen=True)
class BifurcationPoint:
    """One parameter value of one continuation branch (:func:`~mbxval.comparisons.studies.sweeps.bifurcation.bifurcation_point`).

    section: the sampled section points (n, 6); carry: the final state (6,)
    on the section phase, the next point's start; kind: 'periodic',
    'quasi-periodic', 'chaotic', 'hyperchaotic', 'non-periodic' or 'failed';
    how, residual: of the period detection (``how`` is None for a point that
    never ran, whose record has neither key); exponents: the two largest
    (nats per unit time) or None; recognised: the point stopped once settled
    on the previous point's cycle (the record has the key only then).
    """

    value: float
    branch: str
    index: int
    status: str = "ok"
    message: str = ""
    section: tuple = ()
    impacts_per_period: float | None = None
    exponents: tuple[float, ...] | None = None
    kind: str = "failed"
    period: int | None = None
    how: str | None = None
    residual: float | None = None
    carry: tuple[float, ...] = ()
    wall_time: float = 0.0
    exponents_error: str | None = None
    recognised: bool = False

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_dict(self) -> dict:
        d = {"value": self.value, "branch": self.branch, "index": self.index,
             "status": self.status, "message": self.message, "section": as_lists(self.section),
             "impacts_per_period": self.impacts_per_period, "exponents": as_list(self.exponents),
             "kind": self.kind, "period": self.period}
        if self.how is not None:
            d.update(how=self.how, residual=self.residual)
        d.update(carry=list(self.carry), wall_time=self.wall_time)
        if self.exponents_error is not None:
            d["exponents_error"] = self.exponents_error
        if self.recognised:
            d["recognised"] = True
        return d

    @classmethod
    def from_dict(cls, d: dict) -> BifurcationPoint:
        return cls(value=float(d["value"]), branch=d["branch"], index=int(d["index"]),
                   status=d.get("status", "ok"), message=d.get("message", ""),
                   section=states(d.get("section") or ()),
                   impacts_per_period=_number(d.get("impacts_per_period")),
                   exponents=_floats(d.get("exponents")), kind=d.get("kind", "failed"),
                   period=d.get("period"), how=d.get("how"), residual=_number(d.get("residual")),
                   carry=tuple(float(v) for v in d.get("carry") or ()),
                   wall_time=float(d.get("wall_time", 0.0)),
                   exponents_error=d.get("exponents_error"),
                   recognised=bool(d.get("recognised", False)))


@dataclass(frozen=True)
class Seed:
    """A continuation seed: ``state`` (6,) and where it came from.

    ``origin`` is ``"given"`` or the initial state (6,) it was found from
    (:func:`~mbxval.comparisons.studies.sweeps.bifurcation.discover_seeds`); a found seed also has the kind,
    period and impact rate of its attractor.
    """

    state: tuple[float, ...]
    origin: str | tuple[float, ...] = "given"
    kind: str | None = None
    period: int | None = None
    impacts_per_period: float | None = None

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"state": list(self.state),
                             "from": self.origin if isinstance(self.origin, str)
                             else list(self.origin)}
        if self.origin != "given":
            d.update(kind=self.kind, period=self.period,
                     impacts_per_period=self.impacts_per_period)
        return d


@dataclass(frozen=True)
class Transition:
    """A change along a branch between ``between`` = (a, b), in the sweep direction.

    kind: e.g. 'period-doubling', 'periodic-to-quasi-periodic', 'impacts-onset',
    'jump'; from_, to: labels of the two sides ('period-1 with impacts', ...);
    jump: the section moved by more than ``jump_tol``; distance: that
    section distance (None between two non-periodic points); value: the
    midpoint.
    """

    kind: str
    value: float
    branch: str
    between: tuple[float, float]
    from_: str
    to: str
    jump: bool
    distance: float | None

    def to_dict(self) -> dict:
        return {"kind": self.kind, "value": self.value, "branch": self.branch,
                "between": list(self.between), "from": self.from_, "to": self.to,
                "jump": self.jump, "distance": self.distance}


@dataclass(frozen=True)
class Window:
    """A periodic window of a branch: periodic points in ``range`` with non-periodic ones outside."""

    branch: str
    range: tuple[float, float]
    period: tuple[int, ...]
    kind: str = "periodic-window"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "branch": self.branch, "range": list(self.range),
                "period": list(self.period)}


# -------------------------------------------------------------- basins ----

@dataclass(frozen=True)
class BasinCell:
    """One classified initial state (:func:`~mbxval.comparisons.studies.sweeps.basins.basin_cell`).

    status: 'ok', 'failed' (the run stopped: ``message``) or 'infeasible'
    (the state penetrates the wall, Eq. 36; not run); kind: 'periodic',
    'non-periodic', 'failed' or 'infeasible'; cycle: the periodic cycle (p, 6);
    periods_run: forcing periods integrated; x_final: the last section state.
    """

    status: str
    kind: str
    feasible: bool = True
    period: int | None = None
    how: str = ""
    residual: float | None = None
    impacts_per_period: float = 0.0
    cycle: tuple | None = None
    periods_run: int = 0
    x_final: tuple[float, ...] | None = None
    wall_time: float = 0.0
    message: str = ""
    points: tuple | None = None

    def to_dict(self) -> dict:
        if self.status == "infeasible":
            return {"feasible": False, "kind": self.kind, "status": self.status}
        if self.status == "failed":
            return {"feasible": True, "kind": self.kind, "status": self.status,
                    "message": self.message, "periods_run": self.periods_run}
        d = {"feasible": True, "kind": self.kind, "period": self.period, "how": self.how,
             "residual": self.residual, "impacts_per_period": self.impacts_per_period,
             "cycle": as_lists(self.cycle), "periods_run": self.periods_run,
             "x_final": as_list(self.x_final), "status": self.status,
             "wall_time": self.wall_time}
        if self.points is not None:
            d["points"] = as_lists(self.points)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> BasinCell:
        cyc, xf, pts = d.get("cycle"), d.get("x_final"), d.get("points")
        return cls(status=d.get("status", "ok"), kind=d["kind"],
                   feasible=bool(d.get("feasible", True)), period=d.get("period"),
                   how=d.get("how", ""), residual=_number(d.get("residual")),
                   impacts_per_period=_number(d.get("impacts_per_period", 0.0)),
                   cycle=None if cyc is None else states(cyc),
                   periods_run=int(d.get("periods_run", 0)),
                   x_final=None if xf is None else tuple(float(v) for v in xf),
                   wall_time=float(d.get("wall_time", 0.0)), message=d.get("message", ""),
                   points=None if pts is None else states(pts))


@dataclass(frozen=True)
class AttractorGroup:
    """Cells merged into one attractor (:func:`~mbxval.comparisons.studies.sections.classify.merge_attractors`).

    kind, period, impacts_per_period, cycle, residual, x_final: of the
    example cell, the first one in grid order; cells: how many joined.
    """

    id: int
    kind: str
    period: int | None
    impacts_per_period: float
    cycle: tuple | None
    residual: float | None
    cells: int
    example_cell: int
    x_final: tuple[float, ...] | None


@dataclass(frozen=True)
class Attractor:
    """An attractor of a basins study: its kind, basin fraction (of feasible cells), example.

    exponents: the two largest (nats per unit time) of a non-periodic
    attractor, when computed; kind is then named from them.
    """

    id: int
    kind: str
    impacts_per_period: float
    period: int | None
    fraction: float
    cells: int
    example_initial_state: tuple[float, ...]
    cycle: tuple | None
    exponents: tuple[float, ...] | None = None
    exponents_error: str | None = None

    def to_dict(self) -> dict:
        d = {"id": self.id, "kind": self.kind, "impacts_per_period": self.impacts_per_period,
             "period": self.period, "fraction": self.fraction, "cells": self.cells,
             "example_initial_state": list(self.example_initial_state),
             "cycle": as_lists(self.cycle), "exponents": as_list(self.exponents)}
        if self.exponents_error is not None:
            d["exponents_error"] = self.exponents_error
        return d


# ------------------------------------------------------------ poincaré ----

@dataclass(frozen=True)
class StepRun:
    """One run of Fig. 8: the spectrum with RK4 at ``steps_per_period`` (None: adaptive).

    history_t, history_lambda1: the running estimate of λ1 (None if the
    spectrum has none); exponents: all six, descending (nats per unit time).
    """

    label: str
    integrator: str
    step: float | None
    steps_per_period: int | None
    lambda1: float
    exponents: tuple[float, ...]
    history_t: tuple[float, ...] | None
    history_lambda1: tuple[float, ...] | None
    wall_time: float

    def to_dict(self) -> dict:
        hist = (None if self.history_t is None else
                {"t": list(self.history_t), "lambda1": list(self.history_lambda1)})
        return {"label": self.label, "integrator": self.integrator, "step": self.step,
                "steps_per_period": self.steps_per_period, "lambda1": self.lambda1,
                "exponents": list(self.exponents), "history": hist, "wall_time": self.wall_time}


@dataclass(frozen=True)
class StepStudy:
    """Fig. 8 (:func:`~mbxval.comparisons.studies.sweeps.poincare.exponent_vs_step`): one :class:`StepRun` per step size."""

    scenario: str
    engine: str
    q1: float
    t_transient: float
    t_end: float
    runs: tuple[StepRun, ...]
    unit: str = "nats per unit time"

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "engine": self.engine, "q1": self.q1,
                "t_transient": self.t_transient, "t_end": self.t_end, "unit": self.unit,
                "runs": [r.to_dict() for r in self.runs]}
