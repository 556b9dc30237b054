"""The Drake engines' witness functions on the wall's gaps (:class:`Watch`): the Simulator
isolates each onset and separation, the loops (:mod:`.loops`) find the point."""
from __future__ import annotations

import math
from functools import partial

import numpy as np

from .build import LeafSystem

try:
    from pydrake.systems.framework import EventStatus, PublishEvent, WitnessFunctionDirection
except ImportError:  # pragma: no cover - exercised only without drake
    pass

__all__ = ["Watch"]


class Watch(LeafSystem):
    """Witness functions on the gaps of O2, O3, O4 (input: the plant's state).

    Two witnesses: ``onset``, the smallest gap of the points off the wall (positive, then
    non-positive: a point reaches the wall), and ``separation``, the largest gap of the
    points on it (negative, then non-negative: a point leaves); both are continuous, so
    the Simulator isolates their zeros.  ``in_contact[i]`` (set by the loop) says which
    points are on the wall; a triggered witness appends its kind to ``fired`` and ends the
    Simulator's ``AdvanceTo`` (the loop then finds the point).  The gaps come from
    Drake's kinematics on a scratch context of the plant (``CalcPointsPositions`` of the
    points in their rods' frames), once per distinct state.  Without a wall there are
    no witnesses.
    """

    def __init__(self, plant, bodies, offsets, wall_depth: float):
        super().__init__()
        self.port = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self.plant, self.world = plant, plant.world_frame()
        self.frames = [b.body_frame() for b in bodies]
        self.scratch = plant.CreateDefaultContext()
        self.nq = plant.num_positions()
        self.offsets = [np.asarray(p, float).reshape(3, 1) for p in offsets]
        self.depth = float(wall_depth)
        self.active = math.isfinite(self.depth)
        self.in_contact = [False, False, False]
        self.fired: list[str] = []
        self._key, self._gaps = None, None
        self.onset = self.MakeWitnessFunction(
            "a point reaches the wall", WitnessFunctionDirection.kPositiveThenNonPositive,
            self._onset_value, PublishEvent(partial(self._fire, "onset")))
        self.separation = self.MakeWitnessFunction(
            "a point leaves the wall", WitnessFunctionDirection.kNegativeThenNonNegative,
            self._separation_value, PublishEvent(partial(self._fire, "separation")))

    def gaps(self, q) -> np.ndarray:
        """h_i l1 = y(O_{i+2}) + h [m] at positions q (3,), from the plant's kinematics."""
        key = q.tobytes()
        if key != self._key:
            self.plant.SetPositions(self.scratch, q)
            self._gaps = np.array([
                self.plant.CalcPointsPositions(self.scratch, f, p, self.world)[1, 0] + self.depth
                for f, p in zip(self.frames, self.offsets)])
            self._key = key
        return self._gaps

    def _values(self, context):
        return self.gaps(self.port.Eval(context)[:self.nq])

    def _onset_value(self, context) -> float:
        g = self._values(context)
        return float(min(g[i] for i in range(3) if not self.in_contact[i]))

    def _separation_value(self, context) -> float:
        g = self._values(context)
        return float(max(g[i] for i in range(3) if self.in_contact[i]))

    def _fire(self, kind, context, event):
        self.fired.append(kind)
        return EventStatus.ReachedTermination(self, kind)

    def DoGetWitnessFunctions(self, context):
        if not self.active:
            return []
        out = []
        if not all(self.in_contact):
            out.append(self.onset)
        if any(self.in_contact):
            out.append(self.separation)
        return out
