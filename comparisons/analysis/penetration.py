"""The audit's penetration and contact-phase measures (:mod:`.audit` combines them with the
impacts' and the energy's).

* :func:`penetration`: the largest −h_i (Eq. 36) of each wall point over a run's samples and
  its impact records' configurations, and per contact phase over the phase's samples, with
  what the sampling could miss: on a rigid wall an excursion between two samples Δt apart
  that are both outside the wall is at most A Δt²/8 deep, A the largest gap acceleration
  |ḧ_i| (estimated at the samples, free motion: ``flight_bound``); on a compliant wall a
  contact is about a half-sine δ sin(π s/T_c), and with n >= 2 samples inside it the peak is
  within T_c/(2(n − 1)) of one of them, so the sampled depth is at least δ cos(π/(2(n − 1)))
  (``underestimate_bound`` = 1 − cos(π/(2(n_min − 1))) over the contacts; 1: a contact
  without two samples inside, unresolved).  The samples counted inside a contact are those in
  the wall between the midpoints to the neighbouring records of the same point;
* :func:`phase_forces`: tension (a negative λ) and λ·h_i at the contact phases' force samples,
  h_i interpolated from the phase's own samples (the nearest beyond them).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mbxval.reference.geometry import POINT_NAMES, gaps

from .energy import TINY

__all__ = ["Penetration", "penetration", "phase_forces"]

_NAN = math.nan


@dataclass(frozen=True)
class Penetration:
    """Depths −h_i > 0 (units of l1) and how densely they were sampled (module docstring)."""

    max: float
    per_point: tuple
    at_records: float
    phases: tuple  # ({"constraint", "t_start", "t_end", "max"}, ...)
    samples: int
    max_step: float
    flight_bound: float
    contacts: int
    min_samples_per_contact: int | None
    underestimate_bound: float

    def to_dict(self) -> dict:
        return {"max": self.max, "per_point": {POINT_NAMES[i + 1]: v for i, v in enumerate(self.per_point)},
                "at_records": self.at_records, "phases": [dict(p) for p in self.phases],
                "sampling": {"samples": self.samples, "max_step": self.max_step,
                             "flight_bound": self.flight_bound, "contacts": self.contacts,
                             "min_samples_per_contact": self.min_samples_per_contact,
                             "underestimate_bound": self.underestimate_bound}}


def _flight_bound(params, t, x) -> float:
    """A Δt²/8 (module docstring): A from the free gap accelerations at the samples."""
    if len(t) < 2 or not params.has_wall:
        return 0.0 if params.has_wall else _NAN
    from mbxval.reference import model
    f = model().gap_acceleration.map(len(t))
    acc = np.array(f(x.T, np.asarray(t, float).reshape(1, -1), params.vector()))
    return float(np.abs(acc).max() * np.diff(t).max() ** 2 / 8.0)


def _samples_per_contact(impacts, t, g) -> list[int]:
    """Samples inside the wall around each record: between the midpoints to the neighbouring
    records of the same point."""
    out = []
    for c in (1, 2, 3):
        ts = sorted(i.t for i in impacts if i.constraint == c)
        for k, tk in enumerate(ts):
            lo = -math.inf if k == 0 else 0.5 * (ts[k - 1] + tk)
            hi = math.inf if k == len(ts) - 1 else 0.5 * (tk + ts[k + 1])
            out.append(int(np.count_nonzero((t > lo) & (t < hi) & (g[:, c - 1] < 0.0))))
    return out


def penetration(params, res, wall: str) -> Penetration:
    """The depths of ``res``'s wall points and how densely they were sampled (module docstring)."""
    t, x = res.t, res.x
    if not params.has_wall:
        return Penetration(0.0, (0.0, 0.0, 0.0), 0.0, (), int(t.size), _max_step(t), _NAN, 0, None, _NAN)
    g = gaps(params, x) if t.size else np.zeros((0, 3))
    rec = gaps(params, np.array([np.r_[i.psi, i.dpsi_minus] for i in res.impacts]).reshape(-1, 6))
    depth = np.maximum(0.0, -np.vstack([g, rec]).min(axis=0)) if (g.size or rec.size) else np.zeros(3)
    at_records = float(max(0.0, -min((rec[k, i.constraint - 1] for k, i in enumerate(res.impacts)),
                                     default=0.0)))
    phases = []
    for ph in res.contacts:
        inside = (t >= ph.t_start - TINY) & (t <= ph.t_end + TINY)
        d = float(max(0.0, -g[inside, ph.constraint - 1].min())) if inside.any() else _NAN
        phases.append({"constraint": ph.constraint, "t_start": float(ph.t_start), "t_end": float(ph.t_end),
                       "max": d, "samples": int(inside.sum())})
    n_min, under = None, _NAN
    bound = _NAN
    if wall == "compliant":
        counts = _samples_per_contact(res.impacts, t, g)
        if counts:
            n_min = min(counts)
            under = 1.0 - math.cos(math.pi / (2 * (n_min - 1))) if n_min >= 2 else 1.0
    else:
        bound = _flight_bound(params, t, x)
    return Penetration(float(depth.max()) + 0.0, tuple(float(v) + 0.0 for v in depth), at_records, tuple(phases),
                       int(t.size), _max_step(t), bound, len(res.impacts), n_min, under)


def _max_step(t) -> float:
    return float(np.diff(t).max()) if len(t) > 1 else _NAN


def phase_forces(params, res) -> tuple[float, float]:
    """(tension, complementarity) over the contact phases' force samples; the gap at a force
    sample is interpolated from the samples inside the phase (the nearest one beyond them)."""
    tension, comp = 0.0, 0.0
    g = gaps(params, res.x) if params.has_wall and res.t.size else None
    for ph in res.contacts:
        lam = np.asarray(ph.force, float)
        if lam.size == 0:
            continue
        tension = max(tension, float(-lam.min()))
        inside = (res.t >= ph.t_start - TINY) & (res.t <= ph.t_end + TINY)
        if g is not None and inside.any():
            h = np.interp(np.asarray(ph.force_t, float), res.t[inside], g[inside, ph.constraint - 1])
            comp = max(comp, float(np.abs(lam * h).max()))
    return max(tension, 0.0), comp
