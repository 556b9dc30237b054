"""MuJoCo's soft wall mapped from the restitution coefficient e: a derived rule, not a fit.

MuJoCo has no Newton restitution; a contact is a soft constraint.  For one
frictionless contact row with a flat impedance d (``solimp[0] = solimp[1] = d``) and
the direct ``solref = (-k, -b)``, MuJoCo's reference acceleration
a_ref = -(b v + k r) / d (``mj_makeImpedance``, ``mj_referenceConstraint``) and
regulariser R = (1 - d)/d A give the constraint-space dynamics
(Computation chapter, "Solver parameters")

    r'' + b r' + k r = (1 - d) a_u,

r the penetration (the contact distance, < 0 inside), a_u the normal acceleration
without the contact: a unit-mass spring-damper **whatever the contact's effective
mass** -- MuJoCo's parameterisation divides it out through A = J M⁻¹ Jᵀ, exactly so
with the ``diagexact`` flag (MuJoCo's default approximates diag A once at qpos0,
which rescales d and hence the damping ratio).  So k = ω_n² and b = 2 ζ ω_n need
no effective mass.  With d = 0.9999 (MuJoCo's largest) the leak (1 - d) a_u is 1e-4
of the free acceleration.

The contact force is unilateral: MuJoCo never pulls, so the contact ends when the
spring-damper force b r' + k r returns to zero (r'' = 0), before r = 0 ("no
tension").  With r(0) = 0, r'(0) = -v0, r = -(v0/ω_d) e^(-ζω_n t) sin ω_d t and
γ = arcsin ζ, the force vanishes at ω_d t* = π - 2γ, where r'(t*) = v0 e^(-ζ ω_n t*):

    e(ζ) = exp(-tan γ (π - 2γ))                   (no tension; Schwager & Pöschel 2007)

and the point, then free, reaches r = 0 after a further sin(ω_d t*)/ω_d, so the
measured contact (gap < 0) lasts

    T = (π - 2γ + sin 2γ) / (ω_n cos γ).

As ζ -> 1, tan γ (π - 2γ) -> 2: an underdamped no-tension contact returns e > e⁻² = 0.135
(smaller e is an error under this rule).  The textbook rule e = exp(-π tan γ) (separation at r = 0 of the linear, pulling
spring-damper) is the ``restitution_rule="linear"`` option: under MuJoCo's no-tension
contact it returns more than e (0.808 for e = 0.8).  e = 1 gives ζ = 0, b = 0 (an
undamped spring, MuJoCo's "perfectly elastic" direct format) under both rules.

In the rigid limit T → 0 (with the timestep resolving T) the measured restitution
tends to e; at finite T the loads during the contact (gravity, forcing, the other
joints, the (1 - d) leak) change it by O(T).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.optimize import brentq

__all__ = ["RULES", "IMPEDANCE", "PLASTIC", "restitution_of", "damping_ratio_for", "duration_factor", "SoftWall",
           "soft_wall", "from_solref"]

#: how e is mapped to the damping ratio (see the module docstring)
RULES = ("no-tension", "linear")
#: the flat impedance d of the wall's contacts (MuJoCo's mjMAXIMP)
IMPEDANCE = 0.9999


#: why e = 0 has no mapping (derived): MuJoCo's contact never pulls, so it ends where the
#: spring-damper force b r' + k r returns to zero, the point still moving out; underdamped that
#: leaves e >= exp(-2), overdamped (roots s1 > s2 of s² + b s + k) e = ρ^(1 + |s1|/Ω) with
#: ρ = s1/s2 and Ω = (s1 - s2)/2 -- positive for every finite damping, 0 only as ζ -> ∞
PLASTIC = ("restitution: e = 0 (a plastic wall) has no soft-contact mapping: MuJoCo's contact never "
           "pulls, so it releases the point while it still moves out, with e >= exp(-2) = 0.135 up to "
           "critical damping and e > 0 at any finite damping; run e = 0 on a rigid-wall engine "
           "(reference, pinocchio, exudyn-minimal) or on exudyn-penalty")


def restitution_of(zeta: float, rule: str = "no-tension") -> float:
    """e of a unit-mass spring-damper contact with damping ratio ζ in [0, 1)."""
    if not 0.0 <= zeta < 1.0:
        raise ValueError(f"zeta: the damping ratio must lie in [0, 1), got {zeta!r}")
    g = math.asin(zeta)
    if rule == "no-tension":
        return math.exp(-math.tan(g) * (math.pi - 2.0 * g))
    if rule == "linear":
        return math.exp(-math.pi * math.tan(g))
    raise ValueError(f"restitution_rule: expected one of {', '.join(RULES)}, got {rule!r}")


def damping_ratio_for(e: float, rule: str = "no-tension") -> float:
    """ζ with :func:`restitution_of`(ζ, rule) = e, for e in (0, 1] (closed form for 'linear';
    e > e⁻² for 'no-tension')."""
    if e == 0.0:
        raise ValueError(PLASTIC)
    if not 0.0 < e <= 1.0:
        raise ValueError(f"restitution: a soft contact maps e in (0, 1], got {e!r}")
    if rule == "no-tension" and e <= math.exp(-2.0):
        raise ValueError(f"restitution: an underdamped no-tension contact returns e > exp(-2) = 0.1353, got "
                         f"{e!r}; give solref directly")
    if e == 1.0:
        return 0.0
    if rule == "linear":
        le = math.log(e)
        return -le / math.sqrt(math.pi**2 + le * le)
    restitution_of(0.0, rule)  # validates the rule name
    # e(ζ) decreases from 1 (ζ = 0) to 0 (ζ -> 1)
    return brentq(lambda z: restitution_of(z, rule) - e, 0.0, 1.0 - 1e-15, xtol=1e-16, rtol=1e-15)


def duration_factor(zeta: float) -> float:
    """ω_n T: the measured contact duration (gap < 0) of the no-tension contact, times ω_n."""
    g = math.asin(zeta)
    return (math.pi - 2.0 * g + math.sin(2.0 * g)) / math.cos(g)


@dataclass(frozen=True)
class SoftWall:
    """The wall's contact model in physical units.

    solref, solimp: as written into the MJCF; omega_n [1/s], zeta: the unit-mass
    spring-damper they make; duration [s]: its contact duration T (no tension);
    restitution: e of the rule the wall was mapped with (nan for a given solref);
    rule: the mapping rule, or 'solref' when solref was given directly.
    """

    solref: tuple[float, float]
    solimp: tuple[float, float, float, float, float]
    omega_n: float
    zeta: float
    duration: float
    restitution: float
    rule: str

    @property
    def stiffness(self) -> float:
        """k = ω_n² [1/s²] (force per unit penetration per unit effective mass)."""
        return self.omega_n**2

    @property
    def damping(self) -> float:
        """b = 2 ζ ω_n [1/s]."""
        return 2.0 * self.zeta * self.omega_n


def soft_wall(e: float, duration: float, rule: str = "no-tension", impedance: float = IMPEDANCE) -> SoftWall:
    """The direct solref (-ω_n², -2 ζ ω_n) of a contact with restitution e lasting ``duration``
    seconds (T above), ζ = :func:`damping_ratio_for`(e, rule), flat impedance ``impedance``."""
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"contact_time: must be a positive duration, got {duration!r}")
    if not 0.0 < impedance < 1.0:
        raise ValueError(f"impedance: must lie in (0, 1), got {impedance!r}")
    zeta = damping_ratio_for(e, rule)
    omega = duration_factor(zeta) / duration
    k, b = omega**2, 2.0 * zeta * omega
    return SoftWall(solref=(-k, -b), solimp=(impedance, impedance, 0.001, 0.5, 2.0), omega_n=omega, zeta=zeta,
                    duration=duration, restitution=restitution_of(zeta, "no-tension"), rule=rule)


def from_solref(solref, solimp) -> SoftWall:
    """The spring-damper a given MuJoCo ``solref``/``solimp`` makes (flat impedance d = solimp[1]).

    Direct (-k, -b): ω_n = √k, ζ = b / (2 ω_n); standard (timeconst, dampratio): d b = 2/timeconst,
    d k = d²/(d_w² timeconst² dampratio²) = 1/(timeconst dampratio)² for d = d_w (eq. solref_standard).
    """
    a, b = (float(v) for v in solref)
    imp = tuple(float(v) for v in solimp)
    if len(imp) != 5:
        raise ValueError(f"solimp: expected 5 numbers, got {solimp!r}")
    if a < 0 and b <= 0:
        omega = math.sqrt(-a)
        zeta = -b / (2.0 * omega)
    elif a > 0 and b > 0:
        omega = 1.0 / (a * b)
        zeta = (2.0 / a) / (2.0 * omega)
    else:
        raise ValueError(f"solref: expected (timeconst, dampratio) > 0 or (-stiffness, -damping) <= 0, "
                         f"got {solref!r}")
    if not zeta < 1.0:
        raise ValueError(f"solref: an overdamped contact (damping ratio {zeta:.3g} >= 1) does not rebound")
    return SoftWall(solref=(a, b), solimp=imp, omega_n=omega, zeta=zeta,
                    duration=duration_factor(zeta) / omega, restitution=restitution_of(zeta), rule="solref")
