"""One point of a two-parameter curve solved at fixed p2 (the machinery of :mod:`.curves`).

:class:`Solver` solves for (x, p1) at a given p2: the extended system of a fold, period
doubling or Neimark-Sacker point by Newton, a grazing by secant steps on the vanishing
measure along the orbit family (both described in :mod:`.curves`).  Every period map runs
through :class:`~.orbits.PeriodMaps` (the engine of the study, its run options).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mbxval.reference.params import NondimParams, ParameterError
from mbxval.reference.results import SimulationError

from .curve_records import codim2_tests, critical_indices
from .orbits import (
    PeriodMaps,
    angle_residual,
    multipliers,
    newton_orbit,
    orbit_measures,
    param_derivative,
    period_map,
    with_value,
)

__all__ = ["Solution", "Solver"]


@dataclass(eq=False)
class Solution:
    """A solved curve point: the orbit's section state x at (p1, p2), its multipliers, the
    indices of the critical ones, the residual |P^k(x) - x|, the iterations, impacts over
    the k periods and the orbit's measures (:class:`~.orbits.OrbitMeasures`)."""

    x: np.ndarray
    p1: float
    p2: float
    mu: np.ndarray
    crit: list
    residual: float
    iterations: int
    impacts: int
    measures: object
    quadratic: float | None = None
    _tests: dict | None = field(default=None, repr=False)

    @property
    def crit_values(self) -> tuple | None:
        return tuple(self.mu[i] for i in self.crit) if self.crit else None


class Solver:
    """The curve's problem: kind, base parameters, the two parameter names, the period k,
    the settings (:class:`~.curves.CurveSettings`), the engine's maps and the p1 range."""

    def __init__(self, kind: str, params: NondimParams, param: str, param2: str, k: int, *,
                 settings, maps: PeriodMaps, lo: float, hi: float):
        self.kind, self.params, self.param, self.param2 = kind, params, param, param2
        self.k, self.s, self.maps = int(k), settings, maps
        self.lo, self.hi = float(lo), float(hi)
        # grazing: the impacts (over k periods) on the side the family is followed, the
        # direction of p1 into that side, the vanishing measure, and the last secant slope
        self.impacts: int | None = None
        self.side = 1.0
        self.measure = "gap margin"
        self.slope: float | None = None
        self._v_ref = None   # a fold's first null vector: the orientation of the later ones

    def at(self, p1: float, p2: float) -> NondimParams:
        return with_value(with_value(self.params, self.param, p1), self.param2, p2)

    def tests(self, sol: Solution) -> dict:
        if sol._tests is None:
            sol._tests = codim2_tests(self.kind, sol.mu, sol.crit)
        return sol._tests

    # -- the defining condition -----------------------------------------
    def condition(self, mu: np.ndarray, previous) -> tuple[float, list]:
        """g and the critical indices: μ - 1 (fold), μ + 1 (period doubling), μ_a μ_b - 1
        (the Neimark-Sacker pair: |μ|² - 1 while complex), the critical multipliers tracked
        as those nearest ``previous``."""
        idx = critical_indices(self.kind, mu, previous)
        if self.kind == "fold":
            return float(np.real(mu[idx[0]])) - 1.0, idx
        if self.kind == "period-doubling":
            return float(np.real(mu[idx[0]])) + 1.0, idx
        return float(np.real(mu[idx[0]] * mu[idx[1]])) - 1.0, idx

    def _g_at(self, params, x, crit) -> float | None:
        ev = period_map(params, x, self.k, self.s.orbit, maps=self.maps)
        if not ev.ok or not np.all(np.isfinite(ev.monodromy)):
            return None
        return self.condition(multipliers(ev.monodromy), crit)[0]

    def _jacobian(self, params, x, ev, g, crit, p1, p2) -> np.ndarray | None:
        """[[DP^k - I, ∂P^k/∂p1], [∂g/∂x, ∂g/∂p1]]: forward differences of g (step
        ``fd_state`` in x, ``orbit.fd_step`` in p1, backwards where p1 + step is invalid)."""
        o = self.s.orbit
        J = np.zeros((7, 7))
        J[:6, :6] = ev.monodromy - np.eye(6)
        J[:6, 6] = param_derivative(params, self.param, x, self.k, o, base=ev, maps=self.maps)
        h = self.s.fd_state
        for i in range(6):
            xi = np.array(x, float)
            xi[i] += h
            gi = self._g_at(params, xi, crit)
            if gi is None:
                return None
            J[6, i] = (gi - g) / h
        for hp in (o.fd_step, -o.fd_step):
            try:
                pp = self.at(p1 + hp, p2)
            except ParameterError:
                continue
            gp = self._g_at(pp, x, crit)
            if gp is None:
                return None
            J[6, 6] = (gp - g) / hp
            return J
        return None

    def _solution(self, params, x, p1, p2, mu, idx, r, it, ev) -> Solution:
        meas = orbit_measures(params, x, self.k, self.s.orbit, maps=self.maps)
        quad = self._quadratic(params, x, ev, mu[idx[0]]) if self.kind == "fold" else None
        return Solution(x=np.array(x, float), p1=float(p1), p2=float(p2), mu=mu, crit=idx,
                        residual=r, iterations=it, impacts=ev.n_impacts + ev.n_contacts,
                        measures=meas, quadratic=quad)

    def _quadratic(self, params, x, ev, lam, h: float = 1e-3) -> float | None:
        """The fold's quadratic coefficient a = w·D²P^k(v, v) / 2 (v, w the right and left
        eigenvectors of the multiplier +1, w·v = 1; v oriented along the curve's first v):
        zero at a cusp.  D²P^k(v, v) by central second differences of the period map at
        x ± h v (truncation O(h²), round-off δ/h² with δ the map's error)."""
        M = ev.monodromy
        wr, vr = np.linalg.eig(M)
        v = np.real(vr[:, int(np.argmin(np.abs(wr - lam)))])
        v /= np.linalg.norm(v)
        wl, vl = np.linalg.eig(M.T)
        w = np.real(vl[:, int(np.argmin(np.abs(wl - lam)))])
        if abs(w @ v) < 1e-12:
            return None
        w = w / (w @ v)
        if self._v_ref is None:
            self._v_ref = v
        elif v @ self._v_ref < 0:
            v, w = -v, -w
        try:
            ends = [period_map(params, x + sg * h * v, self.k, self.s.orbit, variational=False,
                               maps=self.maps) for sg in (1.0, -1.0)]
        except (SimulationError, ValueError):
            return None
        if not all(e.ok and e.n_impacts == ev.n_impacts for e in ends):
            return None
        d2 = angle_residual(ends[0].x_end, ev.x_end) + angle_residual(ends[1].x_end, ev.x_end)
        return float(0.5 * (w @ d2) / h ** 2)

    # -- solves -----------------------------------------------------------
    def solve(self, x0, p1: float, p2: float, previous=None) -> Solution | None:
        """The curve point at p2 from the guess (x0, p1); None where Newton fails."""
        if self.kind == "grazing":
            return self._grazing(np.asarray(x0, float), float(p1), float(p2))
        s, o = self.s, self.s.orbit
        x = np.array(x0, float)
        for it in range(s.newton_max):
            try:
                params = self.at(p1, p2)
                ev = period_map(params, x, self.k, o, maps=self.maps)
                if not ev.ok or not np.all(np.isfinite(ev.monodromy)):
                    return None
                mu = multipliers(ev.monodromy)
                g, idx = self.condition(mu, previous)
                crit = tuple(mu[i] for i in idx)
                J = self._jacobian(params, x, ev, g, crit, p1, p2)
            except (SimulationError, ValueError):   # a state in the wall, a bad value
                return None
            if J is None:
                return None
            r = float(np.abs(ev.residual).max())
            try:
                dz = np.linalg.solve(J, -np.r_[ev.residual, g])
            except np.linalg.LinAlgError:
                return None
            if not np.all(np.isfinite(dz)):
                return None
            # converged: every equation of the extended system satisfied (the orbit's to
            # newton_tol, the critical condition g like the state, to 1e3 tol) and the last
            # Newton step within tol in p1 and 1e3 tol in the state
            if r < o.newton_tol and abs(g) < 1e3 * s.tol and abs(dz[6]) < s.tol \
                    and np.abs(dz[:6]).max() < 1e3 * s.tol:
                return self._solution(params, x, p1, p2, mu, idx, r, it, ev)
            # a damped step: at most 0.05 in the state and a quarter of the p1 range
            scale = min(1.0, 0.05 / max(np.abs(dz[:6]).max(), 1e-300),
                        0.25 * (self.hi - self.lo) / max(abs(dz[6]), 1e-300))
            x = x + scale * dz[:6]
            p1 = p1 + scale * float(dz[6])
            previous = crit
        return None

    def _measure(self, m) -> float:
        if self.measure == "gap margin":
            return float(m.gap_margin)
        v = m.min_impact_speed
        return math.inf if v is None else float(v) ** 2

    def _orbit(self, p1: float, p2: float, x0):
        """(p1, shooting, measures, vanishing measure) of the orbit at (p1, p2) with the
        followed side's impacts, or None."""
        try:
            params = self.at(p1, p2)
            sh = newton_orbit(params, x0, self.k, self.s.orbit, maps=self.maps)
            if not sh.converged:
                return None
            m = orbit_measures(params, sh.x, self.k, self.s.orbit, maps=self.maps)
        except (SimulationError, ValueError):
            return None
        v = self._measure(m)
        if m.impacts != self.impacts or not math.isfinite(v):
            return None
        return p1, sh, m, v

    def _grazing(self, x0, p1: float, p2: float) -> Solution | None:
        s = self.s
        a, d = self._orbit(p1, p2, x0), 1e-6
        while a is None and d <= 1e-3:   # the guess beyond the grazing: back into the side
            a = self._orbit(p1 + self.side * d, p2, x0)
            d *= 4.0
        if a is None:
            return None
        pts = [a]
        for it in range(s.newton_max + 10):
            last = pts[-1]
            if len(pts) >= 2 and pts[-1][3] != pts[-2][3]:
                self.slope = (pts[-1][3] - pts[-2][3]) / (pts[-1][0] - pts[-2][0])
                dxdp = (pts[-1][1].x - pts[-2][1].x) / (pts[-1][0] - pts[-2][0])
            else:
                dxdp = np.zeros(6)
            if self.slope is None or self.slope == 0.0:
                nxt = self._orbit(last[0] + self.side * 1e-5, p2, last[1].x)
                if nxt is None:
                    return None
                pts.append(nxt)
                continue
            step = -last[3] / self.slope
            if abs(step) < s.tol:
                return self._graze_point(last, step, dxdp, p2, it)
            for _ in range(30):
                c = self._orbit(last[0] + step, p2, last[1].x + step * dxdp)
                if c is not None:
                    break
                step *= 0.5   # crossed the grazing: halve back into the side
                if abs(step) < s.tol:
                    return self._graze_point(last, step, dxdp, p2, it)
            else:
                return None
            pts.append(c)
        return None

    def _graze_point(self, last, step, dxdp, p2, it) -> Solution:
        """The grazing at the secant zero ``step`` beyond the last orbit (within tol of it)."""
        p1, sh, m, _ = last
        mu = multipliers(sh.monodromy)
        return Solution(x=np.asarray(sh.x, float) + step * dxdp, p1=float(p1 + step),
                        p2=float(p2), mu=mu, crit=[], residual=float(sh.residuals[-1]),
                        iterations=it, impacts=int(m.impacts), measures=m)

    def first(self, bif) -> Solution | None:
        """The curve's point at the scenario's p2 from a located bifurcation of its kind."""
        p2 = float(getattr(self.params, self.param2))
        if self.kind != "grazing":
            return self.solve(bif.state, bif.value, p2)
        sides = [sd for sd in bif.sides if sd.get("impacts_per_period") is not None]
        side = min(sides, key=lambda sd: sd["impacts_per_period"])
        self.impacts = int(round(side["impacts_per_period"] * self.k))
        gm = side.get("gap_margin")
        v = side.get("min_impact_speed")
        gm = math.inf if gm is None else gm
        v2 = math.inf if v is None else v * v
        self.measure = "gap margin" if gm <= v2 else "impact rate"
        far = bif.value if side["value"] != bif.value else (
            bif.bracket[1] if side is bif.sides[0] else bif.bracket[0])
        self.side = 1.0 if side["value"] > far else -1.0
        return self._grazing(np.asarray(bif.state, float), float(side["value"]), p2)
