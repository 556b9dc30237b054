"""Recognising known attractors on the Poincaré section as a run goes (recurrences).

The idea of recurrence-based attractor mapping (Datseris & Wagemakers 2022,
Attractors.jl's ``AttractorsViaRecurrences``): once some attractors are known,
a trajectory whose section points fall into a known attractor's neighbourhood
for a few consecutive periods is labelled with it at once, instead of being
run until its own classification (:mod:`.classify`) confirms it.  Here:

* a known attractor is a record of an earlier classification
  (:class:`KnownAttractor`): a periodic one by its cycle (p section points, in
  phase order), a non-periodic one by a net of its section points (points at
  least ``radius / 2`` apart, so every sampled point is within ``radius / 2``
  of the net);
* a section point x_k is *at* attractor A when its nearest known point
  (max-norm, angles modulo 2π, :func:`~mbxval.reference.geometry.state_distance`)
  is one of A's and closer than ``radius``; for a periodic A the phase must
  advance by one cycle point per period;
* a run is *recognised* as A after ``consecutive`` section points in a row at
  A (at least one whole cycle of a periodic A) whose impacts agree with A's:
  the same number per cycle for a periodic A (counted over whole cycles),
  impacts or none as A has for a non-periodic one.

``radius`` defaults to the merging tolerance ``match_tol`` of
:func:`~mbxval.comparisons.studies.sections.classify.merge_attractors`: a recognised cell carries A's cycle,
which the final merge then puts with A.  :class:`Recogniser` does the
streaming test; :func:`known_attractors` builds the list from finished cells.
Pure NumPy; no engine is run here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mbxval.reference.geometry import state_distance

from .._records import BasinCell, states
from .classify import ClassifySettings, merge_attractors

__all__ = ["RecurrenceSettings", "KnownAttractor", "Recogniser", "point_net",
           "known_attractors", "seed_waves"]


@dataclass(frozen=True)
class RecurrenceSettings:
    """How known attractors are recognised (see the module docstring).

    radius: neighbourhood of a known attractor's section points (max-norm,
    angles modulo 2π); consecutive: section points in a row that must be at
    the attractor; span: forcing periods per engine call while watching (a
    call costs about a quarter of a period; fewer are taken when fewer are
    needed to complete a run); seed_stride: basins run in waves, first the
    cells whose grid indices are both multiples of ``seed_stride`` (current
    rules only, nothing known yet), then of ``seed_stride / 2``, ..., then all
    others, each wave knowing the attractors of the waves before it (a power
    of 2; 1: one wave, nothing recognised); net_points: most points kept per
    non-periodic attractor.
    """

    radius: float = 0.1
    consecutive: int = 5
    span: int = 5
    seed_stride: int = 8
    net_points: int = 2000

    def __post_init__(self):
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"radius: must be a positive number, got {self.radius}")
        if self.consecutive < 2:
            raise ValueError(f"consecutive: must be at least 2, got {self.consecutive}")
        if self.span < 1:
            raise ValueError(f"span: must be at least 1, got {self.span}")
        s = self.seed_stride
        if s < 1 or s & (s - 1):
            raise ValueError(f"seed_stride: must be a power of 2, got {s}")
        if self.net_points < 1:
            raise ValueError(f"net_points: must be at least 1, got {self.net_points}")

    def to_dict(self) -> dict:
        return {"radius": float(self.radius), "consecutive": int(self.consecutive),
                "span": int(self.span), "seed_stride": int(self.seed_stride),
                "net_points": int(self.net_points)}


@dataclass(frozen=True)
class KnownAttractor:
    """An attractor identified earlier, as a run recognises it (picklable: tasks carry it).

    kind: 'periodic' or 'non-periodic'; points: the cycle (p, 6) in phase
    order (the row after the last is the first) or the net of a non-periodic
    attractor's section points; period, residual: of the periodic cycle;
    impacts_per_period: the attractor's impact rate.
    """

    kind: str
    points: tuple
    impacts_per_period: float
    period: int | None = None
    residual: float = 0.0

    @property
    def periodic(self) -> bool:
        return self.kind == "periodic"

    def needed(self, consecutive: int) -> int:
        """Section points in a row that recognise it: ``consecutive``, and at least one whole
        cycle between the first and the last."""
        return max(consecutive, int(self.period) + 1) if self.periodic else consecutive

    def impacts_agree(self, count: int, periods: int) -> bool:
        """Whether ``count`` impacts in the last ``periods`` periods are this attractor's."""
        if self.periodic:
            p = int(self.period)
            cycles = periods // p
            return cycles >= 1 and count == round(self.impacts_per_period * p) * cycles
        return (count > 0) == (self.impacts_per_period > 0)

    def impact_window(self, run: int) -> int:
        """Periods over which :meth:`impacts_agree` counts after ``run`` points in a row at it:
        those between the first point and the last (whole cycles of a periodic attractor)."""
        p = int(self.period) if self.periodic else 1
        return ((run - 1) // p) * p


def point_net(points, spacing: float, limit: int | None = None) -> np.ndarray:
    """A net of ``points`` (n, 6): points kept in order when farther than ``spacing`` from
    every point kept before (at most ``limit``); every point is within ``spacing`` of it."""
    pts = np.asarray(points, float).reshape(-1, 6)
    if not len(pts):
        return pts
    kept = [pts[0]]
    for x in pts[1:]:
        if limit is not None and len(kept) >= limit:
            break
        if state_distance(x, np.asarray(kept)).min() >= spacing:
            kept.append(x)
    return np.asarray(kept)


class Recogniser:
    """The streaming test of the module docstring over a list of known attractors.

    :meth:`feed` takes the section points one by one, with the impact count of
    the period that ends at each; it returns the index of the attractor once
    recognised (and keeps returning it).  ``phase`` is then the cycle row of
    the last point fed.
    """

    def __init__(self, known, settings: RecurrenceSettings = RecurrenceSettings()):
        self.known = tuple(known)
        self.settings = settings
        rows, owner, phase = [], [], []
        for a, att in enumerate(self.known):
            pts = np.asarray(att.points, float).reshape(-1, 6)
            rows.append(pts)
            owner += [a] * len(pts)
            phase += list(range(len(pts))) if att.periodic else [-1] * len(pts)
        self._pts = np.vstack(rows) if rows else np.zeros((0, 6))
        self._owner = np.asarray(owner, int)
        self._phase = np.asarray(phase, int)
        self._impacts: list[int] = []  # per period of the current run
        self.current: int | None = None
        self.phase = -1
        self.run = 0
        self.recognised: int | None = None

    def __bool__(self) -> bool:
        return len(self._pts) > 0

    def wanted(self) -> int:
        """Periods worth running before the next look: ``span``, or what completes a run."""
        span = self.settings.span
        if self.current is None or not self.run:
            return span
        need = self.known[self.current].needed(self.settings.consecutive) - self.run
        return max(1, min(span, need))

    def feed(self, x, impacts: int = 0) -> int | None:
        """One section point and the impacts of the period that ends at it."""
        if self.recognised is not None or not self:
            return self.recognised
        d = state_distance(np.asarray(x, float), self._pts)
        i = int(np.argmin(d))
        if not d[i] < self.settings.radius:
            self.current, self.run, self._impacts = None, 0, []
            return None
        a, ph = int(self._owner[i]), int(self._phase[i])
        att = self.known[a]
        follows = (a == self.current and self.run > 0
                   and (ph < 0 or ph == (self.phase + 1) % len(att.points)))
        if follows:
            self.run += 1
            self._impacts.append(int(impacts))
        else:
            self.current, self.run, self._impacts = a, 1, [int(impacts)]
        self.phase = ph
        if self.run >= att.needed(self.settings.consecutive):
            # counted between the run's first point and its last (the period that ends at
            # the first point came from outside)
            w = att.impact_window(self.run)
            if att.impacts_agree(sum(self._impacts[len(self._impacts) - w:]), w):
                self.recognised = a
        return self.recognised

    def cycle_at(self, steps_after: int = 0) -> tuple | None:
        """The recognised periodic cycle, rolled so that its last row is the phase of the
        point ``steps_after`` periods after the last one fed (the convention of
        :func:`~mbxval.comparisons.studies.sections.classify.detect_period`: the cycle is the last p section points)."""
        if self.recognised is None or not self.known[self.recognised].periodic:
            return None
        att = self.known[self.recognised]
        p = len(att.points)
        last = (self.phase + steps_after) % p
        return states(np.roll(np.asarray(att.points, float), p - 1 - last, axis=0))


def known_attractors(cells: list[BasinCell | None], classify: ClassifySettings,
                     settings: RecurrenceSettings) -> tuple[KnownAttractor, ...]:
    """The attractors of the finished ``cells`` (grid order; None: not run yet).

    Grouped as the final merge groups them (:func:`~mbxval.comparisons.studies.sections.classify.merge_attractors`),
    so the list depends only on which cells have finished, not in which order.
    A periodic attractor is its first cell's cycle; a non-periodic one the net
    of the section points its cells ran under the current rules carry
    (:attr:`BasinCell.points`), none if they carry none.
    """
    done = [c for c in cells if c is not None]
    ids, groups = merge_attractors(done, classify)
    out = []
    for g in groups:
        if g.kind == "periodic":
            if g.cycle:
                out.append(KnownAttractor("periodic", g.cycle, float(g.impacts_per_period),
                                          int(g.period), float(g.residual or 0.0)))
            continue
        pts = [np.asarray(c.points, float) for c, i in zip(done, ids)
               if i == g.id and c.points]
        if pts:
            net = point_net(np.vstack(pts), settings.radius / 2, settings.net_points)
            out.append(KnownAttractor("non-periodic", states(net), float(g.impacts_per_period)))
    return tuple(out)


def seed_waves(shape: tuple[int, int], stride: int) -> list[list[int]]:
    """Flat cell indices (row-major) in waves: both grid indices multiples of ``stride``, then
    of stride/2 (not before), ..., then the rest; each wave in grid order, none empty."""
    n0, n1 = shape
    level = {}
    for i in range(n0):
        for j in range(n1):
            s = stride
            while s > 1 and (i % s or j % s):
                s //= 2
            level[i * n1 + j] = s
    waves = []
    s = stride
    while s >= 1:
        w = [k for k in range(n0 * n1) if level[k] == s]
        if w:
            waves.append(w)
        s //= 2
    return waves
