"""Free flight in chunks: Exudyn takes many lattice steps per ``SolveSteps`` call and records,
after every step, what the event loop needs to see -- the contact points' positions and the
coordinates -- in sensors stored internally (``storeInternal``, read back with
``GetSensorStoredData``); the loop looks at a whole chunk at once and rewinds only to the
lattice node before the first step that needs a closer look (:mod:`.events`).

What is recorded (:func:`add_recorders`, before ``Assemble``): a ``SensorMarker``
(Position) on each contact point O2, O3, O4 that can reach the wall -- the same markers
whose ``GetMarkerOutput`` gives the gaps of Eq. 36 step by step; a point whose chain hanging
straight down stays above the wall (the depth exceeds the sum of the rod lengths down to it
by more than 1e-3 l1: the triangle inequality) never comes near it and is not recorded, its
gap bounded below by that excess -- and ``SensorNode`` s of the coordinates, their rates
and, for an implicit solver whose step starts from the previous accelerations, their
accelerations.  A stored row is an exact copy of the solver's state after a step, so
restoring a row (the stepper's ``restore_row``) puts the solver where it was at that
lattice node, bit for bit.  Recording is switched on only for the chunk
(``solution.sensors.active``, every step: ``writePeriod`` 0); ``InitializeSolver`` before
each chunk empties the stores (a few µs) and the state is put back after it.

Which steps need a closer look (:func:`first_step_to_check`; all points free, none just
released, every gap positive at the start):

* a gap negative at the step's end (below a margin, for a chunk that is not quite the
  step-by-step trajectory: exudyn-redundant's), a crossing located by the step-by-step
  path; a non-finite state;
* a possible grazing touch: positive gaps at both ends that could dip below zero inside the
  step.  If h_i < 0 somewhere inside a step of length h, at a minimum with ḣ_i = 0, then both
  ends are within A h²/2 of it (A: the largest |ḧ_i| over the step), so a step whose
  larger end gap is below A h²/2 is looked at, with A four times the largest second
  difference |Δ²h|/h² of the chunk plus 10 (units of l1 α1²).  The step-by-step path then
  applies its own test (the Hermite minimum of :func:`~mbxval.engines.plumbing.hermite_min`
  with Exudyn's gap rates) and, if need be, minimises the gap over the step -- this filter
  only has to keep every step that test could act on.

The length of the next chunk (:func:`chunk_length`) aims just past the earliest time a gap
could close, extrapolated with its rate and last second difference, so that little is
computed beyond an event and discarded; a touch predicted within MIN_CHUNK steps is met step
by step.  It changes only the cost, never the result.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import exudyn as exu
import numpy as np
from exudyn.itemInterface import SensorMarker, SensorNode

from mbxval.reference.results import EngineError

__all__ = ["Recorders", "Record", "RecordedSteps", "add_recorders", "finish_recorders", "read_record",
           "first_step_to_check", "chunk_length", "MIN_CHUNK", "MAX_CHUNK", "STALE_CHUNK"]

#: fewest and most lattice steps per chunk; at most STALE_CHUNK when the gaps' accelerations
#: are not known from a chunk that ended where the next one starts (after an event)
MIN_CHUNK, MAX_CHUNK, STALE_CHUNK = 8, 256, 48
#: steps a chunk reaches beyond the predicted earliest touch
_BEYOND = 3
#: the grazing filter's acceleration bound: factor on the chunk's largest |Δ²h|/h², floor
_A_FACTOR, _A_FLOOR = 4.0, 10.0

_KINDS = (exu.OutputVariableType.Coordinates, exu.OutputVariableType.Coordinates_t,
          exu.OutputVariableType.Coordinates_tt)


@dataclass
class Recorders:
    """The sensors of one system (see the module docstring).

    Attributes:
        points: (k, ``SensorMarker`` (Position)) of the points O_{k+2} that can reach the wall.
        bounds: (3,) for the others, the least gap they can have (units of l1): the wall's
            depth less the length of the chain down to them (they are never recorded).
        coordinates: (sensor, order, ODE2 indices) per node and order (0: q, 1: q', 2: q'').
        size: the number of ODE2 coordinates; orders: the recorded orders (0, 1[, 2]);
        single: one node holds all coordinates (its sensors' columns are the system's).
    """

    points: list
    bounds: np.ndarray
    coordinates: list
    size: int
    orders: tuple
    single: bool = False


@dataclass
class Record:
    """One chunk as Exudyn recorded it: row j is the lattice node ``t[j]`` (row 0: the start).

    Attributes:
        t: (n+1,) lattice times (non-dimensional); gaps: (n+1, 3) h_i (Eq. 36, units of l1;
        an unrecorded point's column is its bound); q, qd, qdd: (n+1, size) coordinates,
        rates, accelerations (physical; qdd None if not recorded); state: row -> the scenario
        state x (6,) (the stepper's conversion).
    """

    t: np.ndarray
    gaps: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray | None
    state: object = None


def add_recorders(mbs, points, nodes, lengths, depth: float, *, accelerations: bool = False) -> Recorders:
    """Add the recording sensors to ``mbs`` (before ``Assemble``): positions of the markers
    ``points`` (O2, O3, O4) that can reach the wall at ``depth`` below O1 -- a point
    further than the wall by more than 1e-3 l1 when the chain down to it (``lengths``) hangs
    straight down never touches it -- and the coordinates (rates, and accelerations if asked)
    of ``nodes``."""
    reach = np.cumsum(np.asarray(lengths, float))
    l1 = float(lengths[0])
    bounds = (float(depth) - reach) / l1
    pts = [(k, mbs.AddSensor(SensorMarker(markerNumber=m, outputVariableType=exu.OutputVariableType.Position,
                                          writeToFile=False, storeInternal=True)))
           for k, m in enumerate(points) if not bounds[k] > 1e-3]
    orders = (0, 1, 2) if accelerations else (0, 1)
    coords = [(mbs.AddSensor(SensorNode(nodeNumber=n, outputVariableType=_KINDS[o], writeToFile=False,
                                        storeInternal=True)), o, n) for n in nodes for o in orders]
    return Recorders(points=pts, bounds=bounds, coordinates=coords, size=0, orders=orders)


def finish_recorders(rec: Recorders, mbs) -> Recorders:
    """After ``Assemble``: the nodes' ODE2 indices."""
    out, size = [], 0
    for sensor, order, node in rec.coordinates:
        n = len(mbs.GetNodeOutput(node, exu.OutputVariableType.Coordinates))
        first = mbs.GetNodeODE2Index(node)
        out.append((sensor, order, np.arange(first, first + n)))
        size = max(size, first + n)
    single = len(out) == len(rec.orders) and len(out[0][2]) == size
    return Recorders(points=rec.points, bounds=rec.bounds, coordinates=out, size=size, orders=rec.orders,
                     single=single)


def read_record(mbs, rec: Recorders, t: np.ndarray, depth: float, l1: float, engine: str) -> Record:
    """The chunk ending now, whose lattice nodes are ``t`` (n+1 rows expected)."""
    rows = len(t)
    get = mbs.GetSensorStoredData
    points = [get(s) for _, s in rec.points]
    coords = [get(c[0]) for c in rec.coordinates]
    for d in points + coords:
        if d.shape[0] != rows:
            raise EngineError(f"{engine}: Exudyn recorded {d.shape[0]} rows for a chunk of {rows - 1} steps")
    gaps = np.empty((rows, 3))
    gaps[:] = rec.bounds
    for (k, _), d in zip(rec.points, points):
        gaps[:, k] = (d[:, 2] + depth) / l1
    if rec.single:  # one node: its coordinates are the system's
        arrays = [d[:, 1:] for d in coords] + [None]
    else:
        arrays = [np.empty((rows, rec.size)) for _ in rec.orders] + [None]
        for (_, order, idx), d in zip(rec.coordinates, coords):
            arrays[order][:, idx] = d[:, 1:]
    return Record(t=t, gaps=gaps, q=arrays[0], qd=arrays[1], qdd=arrays[2])


def first_step_to_check(rec: Record, h: float, points, margin: float = 0.0):
    """The first step j (1..n, from row j-1 to row j) the step-by-step path must look at, or
    None (see the module docstring): with a wall, ``points`` are the recorded ones (the
    others never come near it); ``margin``: a gap below it at a step's end counts as a
    crossing, for a chunk whose rows are not quite the step-by-step trajectory."""
    g = rec.gaps[:, points] if points else None
    first = None  # rows 0 .. first-1 are finite
    if not math.isfinite(float(rec.q.sum()) + float(rec.qd.sum()) + (0.0 if g is None else float(g.sum()))):
        finite = np.isfinite(rec.q).all(axis=1) & np.isfinite(rec.qd).all(axis=1)
        if g is not None:
            finite &= np.isfinite(g).all(axis=1)
        first = max(int(np.flatnonzero(~finite)[0]), 1)
        if g is not None:
            g = g[:first]
    if g is not None:
        A = _A_FACTOR * float(np.abs(np.diff(g, 2, axis=0)).max()) / (h * h) + _A_FLOOR if len(g) >= 3 else _A_FLOOR
        g0, g1 = g[:-1], g[1:]
        flags = (g1 < margin) | ((g0 > 0.0) & (np.maximum(g0, g1) < 0.5 * A * h * h))
        if flags.any():
            return int(np.flatnonzero(flags.any(axis=1))[0]) + 1
    return first


def chunk_length(g, rate, accel, h: float, available: int, fresh: bool = True) -> int:
    """Lattice steps for the next chunk: just past the earliest predicted touch (g + ṙ τ +
    a τ²/2 = 0, per point, from its gap g, rate ``rate`` and acceleration ``accel``), at
    most MAX_CHUNK (STALE_CHUNK unless ``fresh``: accelerations from the chunk that ended
    here) or the ``available`` steps; 0 (step by step) when that is fewer than MIN_CHUNK:
    a touch a few steps ahead (impacts in quick succession) is cheaper to meet step by step
    than with a chunk that would be discarded from its first rows."""
    tau = math.inf
    reach = 0.5 * (_A_FACTOR * max((abs(float(a)) for a in accel), default=0.0) + _A_FLOOR) * h * h
    for gi, ri, ai in zip(g, rate, accel):
        if max(gi, gi + ri * h) < reach:  # its first step would be looked at anyway
            return 0
        tau = min(tau, _first_root(float(gi), float(ri), float(ai)))
    cap = MAX_CHUNK if fresh else STALE_CHUNK
    n = cap if not math.isfinite(tau) else int(min(cap, math.ceil(tau / h) + _BEYOND))
    n = min(available, n)
    return n if n >= MIN_CHUNK else 0


def _first_root(g: float, r: float, a: float) -> float:
    """The first τ > 0 with g + r τ + a τ²/2 = 0 (g > 0), or inf."""
    if not (math.isfinite(g) and math.isfinite(r) and math.isfinite(a)):
        return 0.0
    if g <= 0.0:
        return 0.0
    if abs(a) < 1e-12:
        return g / -r if r < 0.0 else math.inf
    disc = r * r - 2.0 * a * g
    if disc < 0.0:
        return math.inf  # never reaches the wall on this parabola
    sq = math.sqrt(disc)
    roots = sorted(((-r - sq) / a, (-r + sq) / a))
    pos = [x for x in roots if x > 0.0]
    return pos[0] if pos else math.inf


class RecordedSteps:
    """The chunks of the event loop (mixed into :class:`.events._Run`, whose ``s`` (the
    stepper), ``opt``, ``fresh``, ``samples_*``, :meth:`sample`, :meth:`penetrating` and
    ``end_rates`` it uses): where a chunk may start and how long it is, and the kept steps'
    bookkeeping (output samples, the gaps the loop continues from)."""

    chunk_gaps = None  # the gaps where the last chunk left the solver
    chunk_accel = np.zeros(3)  # their second differences there (chunk lengths; replaced, never changed)
    chunk_accel_t = None  # the time they belong to
    chunk_points = None  # the points a chunk records

    def chunk_size(self, t, t0, k, t_end, tiny, g0) -> int:
        """Lattice steps for a recorded chunk from here, or 0 (step by step): only on a lattice
        node, with every point free, none just released and every gap positive, and only
        over nodes before t_end."""
        s = self.s
        if not s.can_record or self.fresh or t != t0 + k * s.h:
            return 0
        if self.opt.has_wall and not np.all(g0 > 0.0):
            return 0
        avail = int(math.floor((t_end - tiny - t0) / s.h)) - k
        while avail > 0 and t0 + (k + avail) * s.h > t_end - tiny:
            avail -= 1
        while t0 + (k + avail + 1) * s.h <= t_end - tiny:
            avail += 1
        if avail < 2:
            return 0
        pts = self.chunk_points
        if pts is None:
            pts = self.chunk_points = [i for i, _ in s.recorders.points]  # those that can reach the wall
        if not self.opt.has_wall or not pts:
            return chunk_length((), (), (), s.h, avail)
        return chunk_length(g0[pts], [s.gap_rate(i) for i in pts], self.chunk_accel[pts], s.h, avail,
                            fresh=self.chunk_accel_t == t)

    def recorded_steps(self, t0, k, n, grid, gi, tiny):
        """Advance n lattice steps from node k in one recorded chunk and keep the quiet ones.

        Returns (m, gi, pending): m steps kept (the solver is at node k + m), the grid index,
        and whether step m + 1 needs the step-by-step path (:func:`.chunks.first_step_to_check`,
        or an output sample inside it that finds a point in the wall, as in :meth:`sample_between`).
        Output samples at the kept nodes come from the record, those inside a kept step from a
        partial step from the node before it."""
        s, opt = self.s, self.opt
        times = t0 + (k + np.arange(n + 1)) * s.h
        rec = s.record(times)
        j = first_step_to_check(rec, s.h, self.chunk_points if opt.has_wall else (), s.chunk_margin)
        m = n if j is None else j - 1
        pending = j is not None
        moved = m < n  # the solver is not at row m
        if gi < len(grid) and grid[gi] <= times[m] + tiny:
            upper = times + tiny
            while gi < len(grid) and grid[gi] <= times[m] + tiny:
                r = int(np.searchsorted(upper, grid[gi]))
                if grid[gi] >= times[r] - tiny:  # at node r
                    self.sample(grid[gi], rec.state(r))
                    gi += 1
                    continue
                first, n_samples, missed, moved = gi, len(self.samples_t), False, True
                while gi < len(grid) and grid[gi] < times[r] - tiny:  # inside step r
                    s.restore_row(rec, r - 1)
                    s.advance(grid[gi])
                    self.sample(grid[gi], s.state())
                    gi += 1
                    if opt.has_wall and self.penetrating(s.gap_values(), ()):
                        missed = True
                        break
                if missed:  # step r goes through the step-by-step path, which locates the touch
                    del self.samples_t[n_samples:], self.samples_x[n_samples:], self.samples_f[n_samples:]
                    gi, m, pending = first, r - 1, True
                    break
        if moved:
            s.restore_row(rec, m)
        s.after_chunk(not pending)
        self.end_rates = None
        if opt.has_wall:
            self.chunk_gaps = s.gap_values()
            if m >= 2:
                g = rec.gaps
                self.chunk_accel = (g[m] - 2.0 * g[m - 1] + g[m - 2]) / (s.h * s.h)
                self.chunk_accel_t = float(times[m])
        return m, gi, pending
