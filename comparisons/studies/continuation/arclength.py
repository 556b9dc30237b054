"""Pseudo-arclength steps along a branch of period-k orbits (the machinery of :mod:`.continuation`).

Unknowns z = (x / a, p / b): the section state x (6,) and the parameter p,
scaled by a = ``max_state_step`` and b = ``step`` of the settings, so that one
unit of arclength is at most one ``step`` in p or ``max_state_step`` in x.
The branch is the zero set of F(x, p) = P^k(x; p) - x (angles modulo 2π), six
equations in seven unknowns; its tangent τ spans the null space of
J = [(DP^k - I) a, (∂P^k/∂p) b], with DP^k the monodromy matrix (variational
equations and saltation matrices, or the perturbation tangent of an engine without
them: :mod:`.orbits`) and ∂P^k/∂p by central differences
(:func:`~mbxval.comparisons.studies.continuation.orbits.param_derivative`).  A step predicts
z_a + ds τ_a and corrects by Newton on (F, τ_a·(z - z_pred)) = 0 (Keller's
pseudo-arclength), so that the branch is followed through folds, where p
turns back and the stable and unstable orbits meet.

The corrector reuses a Jacobian while it contracts (:meth:`Problem.corrector`): J costs a
tangent map (13 period maps of a central perturbation tangent, one variational run) and two
more for ∂P^k/∂p, a chord step one period map; J is evaluated afresh at every converged point,
so each point's monodromy, multipliers and tangent are its own.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mbxval.reference.params import NondimParams

from .orbits import (
    OrbitSettings,
    PeriodMaps,
    newton_orbit,
    orbit_measures,
    param_derivative,
    period_map,
    with_value,
)
from .records import OrbitPoint

__all__ = ["Point", "Problem"]


@dataclass(eq=False)
class Point:
    """A converged orbit on a branch with what the tests and the records need."""

    x: np.ndarray
    p: float
    tau: np.ndarray          # unit tangent in z (7,)
    monodromy: np.ndarray
    mu: np.ndarray           # multipliers, by decreasing modulus
    residual: float
    iterations: int
    impacts: int             # over the k periods
    measures: object         # OrbitMeasures
    s: float = 0.0
    jacobian: np.ndarray | None = None   # J at (x, p), scaled (6, 7): the next corrector's start

    @property
    def stable(self) -> bool:
        return bool(np.all(np.abs(self.mu) < 1.0))


class Problem:
    """One branch's problem: the parameter, the period k, the scales and the numbers.

    ``corrector``/``tangent``/``at_value`` are the only places where period maps run, on
    the engine of ``maps`` (:class:`~mbxval.comparisons.studies.continuation.orbits.PeriodMaps`; None: the reference).
    """

    def __init__(self, params: NondimParams, param: str, k: int, *, settings: OrbitSettings,
                 step: float, max_state_step: float, corrector_max: int = 8,
                 maps: PeriodMaps | None = None):
        self.params, self.param, self.k = params, param, int(k)
        self.settings = settings
        self.maps = maps if maps is not None else PeriodMaps()
        self.a, self.b = float(max_state_step), float(step)
        self.corrector_max = int(corrector_max)

    # -- scaling -------------------------------------------------------
    def z(self, pt: Point) -> np.ndarray:
        return np.r_[pt.x / self.a, pt.p / self.b]

    def unz(self, z) -> tuple[np.ndarray, float]:
        return np.asarray(z[:6]) * self.a, float(z[6] * self.b)

    def dvalue_ds(self, pt: Point) -> float:
        """dp/ds at the point (parameter units per unit arclength)."""
        return float(pt.tau[6] * self.b)

    # -- the map and its Jacobian ---------------------------------------
    def _jacobian(self, x, p):
        params = with_value(self.params, self.param, p)
        ev = period_map(params, x, self.k, self.settings, maps=self.maps)
        if not ev.ok:
            return ev, None
        fp = param_derivative(params, self.param, x, self.k, self.settings, base=ev,
                              maps=self.maps)
        J = np.hstack([(ev.monodromy - np.eye(6)) * self.a, (fp * self.b)[:, None]])
        return ev, J

    def _null(self, J, tau_prev=None) -> np.ndarray:
        if tau_prev is None:
            tau = np.linalg.svd(J)[2][-1]
        else:
            A = np.vstack([J, tau_prev[None, :]])
            tau = np.linalg.solve(A, np.r_[np.zeros(6), 1.0])
        tau = tau / np.linalg.norm(tau)
        if tau_prev is not None and tau @ tau_prev < 0:
            tau = -tau
        return tau

    def _point(self, x, p, ev, J, tau_prev, residual, iterations) -> Point:
        tau = self._null(J, tau_prev)
        params = with_value(self.params, self.param, p)
        meas = orbit_measures(params, x, self.k, self.settings, maps=self.maps)
        mu = np.linalg.eigvals(ev.monodromy)
        mu = mu[np.lexsort((-mu.imag, -np.abs(mu)))]
        return Point(x=np.asarray(x, float).copy(), p=float(p), tau=tau,
                     monodromy=ev.monodromy.copy(), mu=mu, residual=residual,
                     iterations=iterations, impacts=ev.n_impacts + ev.n_contacts,
                     measures=meas, jacobian=np.array(J, float))

    # -- points ----------------------------------------------------------
    def at_value(self, x0, p: float, tau_prev=None) -> Point | None:
        """The orbit at the fixed parameter value p by Newton shooting from x0 (None: failed)."""
        params = with_value(self.params, self.param, p)
        sh = newton_orbit(params, x0, self.k, self.settings, maps=self.maps)
        if not sh.converged or sh.evaluation is None:
            return None
        ev = sh.evaluation   # the map at the converged orbit, with its monodromy
        fp = param_derivative(params, self.param, sh.x, self.k, self.settings, base=ev,
                              maps=self.maps)
        J = np.hstack([(ev.monodromy - np.eye(6)) * self.a, (fp * self.b)[:, None]])
        return self._point(sh.x, p, ev, J, tau_prev, sh.residuals[-1], sh.iterations)

    def _map(self, x, p):
        return period_map(with_value(self.params, self.param, p), x, self.k, self.settings,
                          variational=False, maps=self.maps)

    def corrector(self, z_pred, tau_plane, jacobian=None) -> Point | None:
        """Newton on F(x, p) = 0, τ_plane·(z - z_pred) = 0 from the predictor (None: failed).

        Newton with Jacobian reuse: the steps start from ``jacobian`` (a neighbour's, e.g. of
        the point the predictor starts from; None: J evaluated at the predictor) and update
        it by Broyden's rank-one formula from each step's change of F, a step then costing one
        period map instead of a tangent map, for as long as the residual falls by half at
        each step.  When it does not, J is evaluated at the iterate; when a step with a J of
        its own iterate does not halve the residual either, Newton's convergence has stopped
        (a predictor outside the branch's basin, a map not differentiable there: a grazing
        within the perturbation's step) and the corrector fails.  Within a decade of
        ``newton_tol`` a residual that does not halve is the map's own noise: the steps go
        on, to ``corrector_max``.  Converged when |F| < ``newton_tol`` (max norm, angles modulo
        2π), with J evaluated at that iterate: the point's monodromy is its own.
        """
        z = np.asarray(z_pred, float).copy()
        tol = self.settings.newton_tol
        J, own, prev = jacobian, False, math.inf   # own: J is of the iterate the step left
        step = None   # (dz, F) of the last step, for Broyden's update of a reused J
        for it in range(self.corrector_max + 1):
            x, p = self.unz(z)
            try:  # a predictor into the wall, an invalid parameter value: no point
                here = J is None
                ev, J = self._jacobian(x, p) if here else (self._map(x, p), J)
                if J is None or not ev.ok:
                    return None
                residual = float(np.abs(ev.residual).max())
                stalled = residual > 0.5 * prev and residual > 10.0 * tol
                if not here and (residual < tol or stalled):
                    if stalled and own:
                        return None
                    ev, J = self._jacobian(x, p)   # J at this iterate
                    if J is None:
                        return None
                    residual, here = float(np.abs(ev.residual).max()), True
                elif not here and step is not None:
                    dz, f = step
                    J = J + np.outer(ev.residual - f - J @ dz, dz) / float(dz @ dz)
            except Exception:
                return None
            if not math.isfinite(residual):
                return None
            if residual < tol:
                return self._point(x, p, ev, J, tau_plane, residual, it)
            if it == self.corrector_max:
                return None
            # the hyperplane condition is linear: every Newton iterate satisfies it
            g = float(tau_plane @ (z - z_pred))
            own, prev = here, residual
            A = np.vstack([J, tau_plane[None, :]])
            try:
                dz = np.linalg.solve(A, -np.r_[ev.residual, g])
            except np.linalg.LinAlgError:
                return None
            step = (dz, np.asarray(ev.residual, float))
            z = z + dz
        return None

    def record(self, pt: Point) -> OrbitPoint:
        m = pt.measures
        return OrbitPoint(
            value=pt.p, s=float(pt.s), state=tuple(float(v) for v in pt.x), section=m.section,
            multipliers=tuple(complex(v) for v in pt.mu), stable=pt.stable,
            impacts_per_period=pt.impacts / self.k, gap_margin=float(m.gap_margin),
            gap_margin_constraint=int(m.gap_margin_constraint),
            min_impact_speed=m.min_impact_speed, residual=pt.residual,
            newton_iterations=pt.iterations, dvalue_ds=self.dvalue_ds(pt))
