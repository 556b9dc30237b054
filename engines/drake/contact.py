"""Hunt–Crossley contact: the restitution it produces, the dissipation that gives e, and the
contact records the Drake engines keep.

**The restitution of Drake's point contact (derived).**  Drake's compliant point contact
pushes with f_n = k x (1 + d ẋ) while the penetration x > 0 (``multibody_plant.cc``,
x the penetration, ẋ its rate, > 0 approaching; f_n is clamped at 0).  On a point of
constant effective mass m with no other force, m ẍ = -k x (1 + d ẋ); with v = ẋ,
m v dv / (1 + d v) = -k x dx integrates to the first integral

    (m / d²) g(d v) + k x² / 2 = const,   g(u) = u - ln(1 + u),

so a contact entered at speed v0 (x = 0) leaves (x = 0 again) at speed v1 with
g(d v0) = g(-d v1).  With α = d v0 the restitution e = v1 / v0 solves

    α - ln(1 + α) = -e α - ln(1 - e α)                                      (HC)

exactly (:func:`hc_restitution`), whatever m and k: e ≈ 1 - (2/3) α for small α
(the classic d ≈ 3 (1 - e) / (2 v0)), e → 1/α for large α.  :func:`hc_alpha` inverts it:
the dissipation that restitutes at e an impact at speed v0 is d = α(e) / v0.

**The rule the engines use** (option ``dissipation`` unset): at each contact onset of point
i the sphere's dissipation is set to d = α(e) / v0 with v0 the approach speed of that point
at onset (Drake's kinematics), v0 floored at ``v_floor`` (slow touches are resting contacts,
not impacts; the floor keeps d finite).  In the rigid limit k → ∞ the contact is
instantaneous, the chain's effective mass constant over it and the other forces negligible,
so the measured restitution -ḣ⁺/ḣ⁻ tends to e, with an error of the order of the contact
time π sqrt(m*/k), i.e. k^(-1/2).  A fixed ``dissipation`` gives instead one material d
for every impact (Drake's usual usage), and a restitution that depends on the impact speed
through (HC).

A restart inside a contact (a span boundary of a flow, a perturbed restart) does not know the
onset speed: :func:`resume_alpha_speed` recovers it from the first integral at the current
penetration and rate, exact for one degree of freedom.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

__all__ = ["hc_restitution", "hc_alpha", "resume_onset_speed", "E_MIN", "OpenContact"]

#: restitution below which (HC) is solved at E_MIN instead (e = 0 would need d = ∞)
E_MIN = 1e-3


def _g(u: float) -> float:
    """u - ln(1 + u), accurate for small |u| (u > -1)."""
    if abs(u) < 1e-3:  # series: u²/2 - u³/3 + u⁴/4 - u⁵/5
        return u * u * (0.5 - u * (1.0 / 3.0 - u * (0.25 - u / 5.0)))
    return u - math.log1p(u)


def hc_restitution(alpha: float) -> float:
    """The restitution e of (HC) for α = d v0 >= 0 (e = 1 at α = 0)."""
    a = float(alpha)
    if not (a >= 0.0 and math.isfinite(a)):
        raise ValueError(f"alpha: must be a finite number >= 0, got {alpha!r}")
    if a == 0.0:
        return 1.0
    target = _g(a)
    # g(-e α) increases from 0 at e = 0 to ∞ at e α = 1; (HC) has its root e in (0, min(1, 1/α))
    hi = min(1.0, (1.0 - 1e-15) / a)
    if _g(-hi * a) <= target:  # α > ~35: 1 - e α underflows, e = 1/α to double precision
        return hi
    return brentq(lambda e: _g(-e * a) - target, 0.0, hi, xtol=1e-15, rtol=1e-15, maxiter=200)


def hc_alpha(e: float) -> float:
    """α = d v0 at which (HC) restitutes at e (0 at e = 1; e is raised to :data:`E_MIN`)."""
    e = float(e)
    if not 0.0 <= e <= 1.0:
        raise ValueError(f"e: restitution must lie in [0, 1], got {e!r}")
    if e >= 1.0:
        return 0.0
    e = max(e, E_MIN)
    hi = 1.0
    while hc_restitution(hi) > e:
        hi *= 2.0
    return brentq(lambda a: hc_restitution(a) - e, 0.0, hi, xtol=1e-15, rtol=1e-15, maxiter=200)


def resume_onset_speed(alpha: float, mass: float, stiffness: float, depth: float,
                       rate: float) -> float:
    """The onset speed v0 [m/s] of a contact met at penetration ``depth`` [m] and rate ``rate``
    [m/s] (> 0 approaching) under d = α / v0: the root of the first integral

        m v0² [g(α) - g(α v / v0)] / α² = k x² / 2,

    exact for one degree of freedom.  Without dissipation (α = 0) it is the energy
    speed sqrt(v² + k x² / m).
    """
    x, v = max(float(depth), 0.0), float(rate)
    if alpha == 0.0 or x == 0.0:
        return math.sqrt(v * v + stiffness * x * x / mass) if alpha == 0.0 else abs(v)
    target = 0.5 * stiffness * x * x / mass

    def f(v0):
        return v0 * v0 * (_g(alpha) - _g(alpha * v / v0)) / alpha**2 - target

    lo = abs(v) * max(1.0, alpha) * (1.0 + 1e-12) + 1e-300
    hi = max(lo, math.sqrt(v * v + 2.0 * target)) * 2.0 + 1e-300
    while f(hi) < 0.0:
        hi *= 2.0
    if f(lo) >= 0.0:
        return lo
    return brentq(f, lo, hi, xtol=1e-15 * hi, rtol=1e-15, maxiter=200)


@dataclass
class OpenContact:
    """A contact of one point in progress (internal times physical, records non-dimensional).

    t_on: onset time (non-dimensional); psi, dpsi_minus: state at onset; speed: approach
    speed at onset [m/s]; t_contact: the undamped half-period π sqrt(m*/k) [s] at onset
    (m* = 1/(J_n M⁻¹ J_nᵀ)); resumed: the contact was in progress when the run started
    (no impact is recorded for it); force_t, force: samples of the normal force (units M1/l1).
    """

    t_on: float
    psi: np.ndarray
    dpsi_minus: np.ndarray
    speed: float
    t_contact: float
    resumed: bool = False
    force_t: list = field(default_factory=list)
    force: list = field(default_factory=list)
