"""Parameters of the triple physical pendulum: physical and non-dimensional sets.

The physical description (SI units) is what an engine builds its bodies from;
the non-dimensional set (Eq. 9-18, 37 of the paper) is what the reference
equations of motion (Eq. 2-8, 36) are written in.  :func:`to_nondim` is the one
conversion between them, :func:`realize` its inverse for rods whose centres of
mass sit at mid-length.

Conventions (derived, see ``reports/errata.md``):

* psi_i are absolute angles of rod i from the downward vertical; joint O_1 is
  fixed, O_{i+1} is at distance l_i from O_i along rod i, O_4 is the tip.
* ``com[i]`` (e_yi) is the distance from O_i to the centre of mass of rod i,
  ``inertia[i]`` (J_zi) the central moment of inertia about z.
* ``joint_damping[i]`` (c̄_i, N m s/rad) is the coefficient of a viscous damper
  at joint O_i: torque ``-c̄_i (dψ_i/dτ - dψ_{i-1}/dτ)`` on rod i (ψ_0 = 0) and
  the reaction on rod i-1.  This gives Eq. 6 with c_i = c̄_i / sqrt(M1 B1)
  (the paper's Eq. 10 has an extra factor 2: erratum E4).
* The forcing is a torque q̄_1 cos(ω̄_1 τ) on rod 1 about O_1.
* ``wall_depth`` (h) is the depth of the horizontal wall below O_1; the joint
  points and the tip must stay above it (Eq. 36 with η = h / l_1).
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ParameterError",
    "PhysicalParams",
    "NondimParams",
    "Scaling",
    "NONDIM_FIELDS",
    "to_nondim",
    "scaling",
    "realize",
    "identical_rods",
    "paper_parameters",
    "linear_eigenvalues",
    "rk4_step_limit",
    "MAX_MAGNITUDE",
]


class ParameterError(ValueError):
    """A parameter is malformed; the message names the field."""


def _finite(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name}: must be finite, got {v}")
    return v


#: every non-zero magnitude of a parameter set (SI for a physical chain) lies within
#: [1/MAX_MAGNITUDE, MAX_MAGNITUDE]: Eq. 12-18 multiply up to six of them (M1 B1 under the
#: square root of c_i = c̄_i / sqrt(M1 B1)), and (1e50)^6 = 1e300 stays within double range
MAX_MAGNITUDE = 1e50


def _magnitude(name: str, v: float) -> float:
    """``v`` if it is 0 or its magnitude lies within [1/MAX_MAGNITUDE, MAX_MAGNITUDE]."""
    if v != 0.0 and not 1.0 / MAX_MAGNITUDE <= abs(v) <= MAX_MAGNITUDE:
        raise ParameterError(f"{name}: {v:g} is outside 1e-50 .. 1e50 in magnitude: the model's "
                             "products of up to six parameters (Eq. 12-18) would leave double precision")
    return v


def _bounded(name: str, value) -> float:
    """A finite number of bounded magnitude (see :data:`MAX_MAGNITUDE`), 0 allowed."""
    return _magnitude(name, _finite(name, value))


def _positive(name: str, value) -> float:
    v = _finite(name, value)
    if v <= 0.0:
        raise ParameterError(f"{name}: must be positive, got {v}")
    return _magnitude(name, v)


def _restitution(name: str, value) -> float:
    v = _finite(name, value)
    if not 0.0 <= v <= 1.0:
        raise ParameterError(f"{name}: restitution coefficient must lie in [0, 1], got {v}")
    return v


def _triple(name: str, values, check, *, per_rod: bool = False) -> tuple[float, float, float]:
    """Three values; ``per_rod``: named as a scenario file spells them, ``rods[i].name``."""
    try:
        seq = list(values)
    except TypeError:
        raise ParameterError(f"{name}: expected a list of 3 numbers, got {values!r}") from None
    if len(seq) != 3:
        raise ParameterError(f"{name}: expected 3 values (one per rod), got {len(seq)}")
    label = (lambda i: f"rods[{i}].{name}") if per_rod else (lambda i: f"{name}[{i}]")
    return tuple(check(label(i), v) for i, v in enumerate(seq))  # type: ignore[return-value]


def _frequency(name: str, value, unit: str = "") -> float:
    v = _finite(name, value)
    if v <= 0.0:
        raise ParameterError(f"{name}: the forcing frequency must be positive (the forcing period "
                             f"2π/ω sets the integration step and the Poincaré section), got "
                             f"{v:g}{' ' + unit if unit else ''}")
    return _magnitude(name, v)


def _nonnegative(name: str, value) -> float:
    v = _finite(name, value)
    if v < 0.0:
        raise ParameterError(f"{name}: must be non-negative, got {v}")
    return _magnitude(name, v)


@dataclass(frozen=True)
class PhysicalParams:
    """Three rods in SI units (the engines' description).

    Attributes (each per-rod field has 3 entries, rod 1 at the fixed joint):
        mass: m_i [kg] > 0.
        length: l_i [m] > 0, joint-to-joint distance (rod 3: joint to tip).
        com: e_yi [m], distance from the upper joint O_i to the centre of mass, on the rod
            (0 < e_yi <= l_i).
        inertia: J_zi [kg m^2] > 0, central principal moment about z.
        gravity: g [m/s^2] > 0.
        joint_damping: c̄_i [N m s/rad] >= 0, damper at joint O_i.
        forcing_amplitude: q̄_1 [N m], torque on rod 1.
        forcing_frequency: ω̄_1 [rad/s] > 0 (its period 2π/ω̄_1 sets the integration step
            and the Poincaré section).
        wall_depth: h [m] > 0 below O_1.
        restitution: e in [0, 1].
    """

    mass: tuple[float, float, float]
    length: tuple[float, float, float]
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]
    gravity: float = 9.81
    joint_damping: tuple[float, float, float] = (0.0, 0.0, 0.0)
    forcing_amplitude: float = 0.0
    forcing_frequency: float = 1.0
    wall_depth: float = math.inf
    restitution: float = 1.0

    def __post_init__(self):
        s = object.__setattr__
        s(self, "mass", _triple("mass", self.mass, _positive, per_rod=True))
        s(self, "length", _triple("length", self.length, _positive, per_rod=True))
        s(self, "com", _triple("com", self.com, _positive, per_rod=True))
        s(self, "inertia", _triple("inertia", self.inertia, _positive, per_rod=True))
        s(self, "gravity", _positive("gravity", self.gravity))
        s(self, "joint_damping", _triple("joint_damping", self.joint_damping, _nonnegative))
        s(self, "forcing_amplitude", _bounded("forcing.amplitude", self.forcing_amplitude))
        s(self, "forcing_frequency", _frequency("forcing.frequency", self.forcing_frequency, "rad/s"))
        for i, (e, length) in enumerate(zip(self.com, self.length)):
            if e > length:
                raise ParameterError(f"rods[{i}].com: the centre of mass must lie on the rod "
                                     f"(0 < com <= length = {length:g} m), got {e:g} m")
        wd = float(self.wall_depth) if self.wall_depth is not None else math.inf
        if wd != math.inf:
            wd = _positive("wall.depth", wd)
        s(self, "wall_depth", wd)
        s(self, "restitution", _restitution("wall.restitution", self.restitution))

    def replace(self, **changes) -> PhysicalParams:
        return dataclasses.replace(self, **changes)


# Order of the non-dimensional parameter vector p used by every compiled function.
NONDIM_FIELDS = (
    "beta2", "beta3", "mu2", "mu3", "nu12", "nu13", "nu23",
    "c1", "c2", "c3", "q1", "omega1", "eta", "lambda2", "lambda3", "e",
)


@dataclass(frozen=True)
class NondimParams:
    """The paper's non-dimensional parameters (Eq. 9-11, 18, 37).

    ``eta = inf`` means no wall.  The equations of motion are Eq. 2 with
    M from Eq. 4, B from Eq. 5, C from Eq. 6, D = (sin ψ1, μ2 sin ψ2, μ3 sin ψ3)
    (erratum E2), F from Eq. 8; gaps from Eq. 36.
    """

    beta2: float
    beta3: float
    mu2: float
    mu3: float
    nu12: float
    nu13: float
    nu23: float
    c1: float = 0.1
    c2: float = 0.1
    c3: float = 0.1
    q1: float = 0.75
    omega1: float = 1.0
    eta: float = 2.5
    lambda2: float = 1.0
    lambda3: float = 1.0
    e: float = 1.0

    def __post_init__(self):
        s = object.__setattr__
        for name in ("beta2", "beta3", "mu2", "mu3", "lambda2", "lambda3"):
            s(self, name, _positive(name, getattr(self, name)))
        for name in ("nu12", "nu13", "nu23", "q1"):
            s(self, name, _bounded(name, getattr(self, name)))
        s(self, "omega1", _frequency("omega1", self.omega1))
        for name in ("c1", "c2", "c3"):
            s(self, name, _nonnegative(name, getattr(self, name)))
        eta = float(self.eta) if self.eta is not None else math.inf
        if eta != math.inf:
            eta = _positive("eta", eta)
        s(self, "eta", eta)
        s(self, "e", _restitution("e", self.e))
        # The mass matrix must be positive definite; checked at the four
        # collinear configurations (every cos(psi_i - psi_j) = +-1), where the
        # coupling is strongest.  A physical chain always passes.
        worst = min(np.linalg.eigvalsh(_mass_matrix_signs(self, sg)).min()
                    for sg in ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)))
        if worst <= 0.0:
            raise ParameterError(
                "nu12/nu13/nu23: the mass matrix (Eq. 4) is not positive definite for every "
                f"configuration (smallest eigenvalue {worst:.3g}); check beta and nu")

    def vector(self) -> np.ndarray:
        """Parameter vector p (order :data:`NONDIM_FIELDS`), eta = inf mapped to 1e30."""
        v = np.array([getattr(self, k) for k in NONDIM_FIELDS], dtype=float)
        v[NONDIM_FIELDS.index("eta")] = min(v[NONDIM_FIELDS.index("eta")], 1e30)
        return v

    def replace(self, **changes) -> NondimParams:
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in NONDIM_FIELDS}

    @property
    def has_wall(self) -> bool:
        return math.isfinite(self.eta)


def linear_eigenvalues(p: NondimParams) -> np.ndarray:
    """Eigenvalues (6,) of the equations of motion linearised at the hanging rest state ψ = 0:
    M(0) ψ'' + C ψ' + K ψ = 0 with K = diag(1, μ2, μ3) (the gravity terms, erratum E2) and C the
    joint dampers of Eq. 6."""
    M = _mass_matrix_signs(p, (1, 1, 1))
    K = np.diag([1.0, p.mu2, p.mu3])
    C = np.array([[p.c1 + p.c2, -p.c2, 0.0], [-p.c2, p.c2 + p.c3, -p.c3], [0.0, -p.c3, p.c3]])
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Mi @ K, -Mi @ C]])
    return np.linalg.eigvals(A)


@functools.lru_cache(maxsize=256)  # every engine built for a sweep's cell asks again
def rk4_step_limit(p: NondimParams) -> float:
    """The largest fixed RK4 step (non-dimensional time) that is stable on the linearisation at
    rest: every eigenvalue λ of :func:`linear_eigenvalues` has |R(h λ)| <= 1 with RK4's
    stability function R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 (on an undamped mode h |λ| <= 2√2).
    A longer step makes the fixed-step integration blow up (or, longer than the motion's own
    time scales, return nonsense); the paper's rods: h <= 0.83, i.e. 8 steps per period."""
    lam = linear_eigenvalues(p)
    lam = lam[np.abs(lam) > 0]
    if lam.size == 0:
        return math.inf

    def stable(h):
        z = h * lam
        return bool(np.all(np.abs(1 + z + z * z / 2 + z**3 / 6 + z**4 / 24) <= 1.0 + 1e-12))
    lo, hi = 0.0, 2.0 * math.sqrt(2.0) / float(np.abs(lam).max())
    while stable(hi):  # heavily damped modes: the real-axis bound 2.785 / |λ| is larger
        lo, hi = hi, 2.0 * hi
        if hi > 1e300:
            return math.inf
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def _mass_matrix_signs(p: NondimParams, sg) -> np.ndarray:
    s12, s13, s23 = sg
    return np.array([[1.0, p.nu12 * s12, p.nu13 * s13],
                     [p.nu12 * s12, p.beta2, p.nu23 * s23],
                     [p.nu13 * s13, p.nu23 * s23, p.beta3]])


@dataclass(frozen=True)
class Scaling:
    """The scales of Eq. 12-13 and 16 that link physical and non-dimensional quantities.

    t = alpha1 * tau (Eq. 16), dψ/dτ = alpha1 dψ/dt (Eq. 17); a torque T in
    N m is T / M1 in the non-dimensional equations; lengths are in units of l1.
    """

    B1: float  # kg m^2, Eq. 12
    M1: float  # N m, Eq. 13
    l1: float  # m

    @property
    def alpha1(self) -> float:
        """1/s, alpha1^2 = M1 / B1 (Eq. 16)."""
        return math.sqrt(self.M1 / self.B1)

    def to_nondim_time(self, tau):
        return self.alpha1 * np.asarray(tau)

    def to_physical_time(self, t):
        return np.asarray(t) / self.alpha1

    def to_nondim_rate(self, dpsi_dtau):
        return np.asarray(dpsi_dtau) / self.alpha1

    def to_physical_rate(self, dpsi_dt):
        return np.asarray(dpsi_dt) * self.alpha1


def _moments(ph: PhysicalParams):
    m1, m2, m3 = ph.mass
    l1, l2, _ = ph.length
    e1, e2, e3 = ph.com
    J1, J2, J3 = ph.inertia
    g = ph.gravity
    # Eq. 12 -- with (m2 + m3) in B1 (erratum E3: the paper prints m1 + m2).
    B = (J1 + e1**2 * m1 + l1**2 * (m2 + m3), J2 + e2**2 * m2 + l2**2 * m3, J3 + e3**2 * m3)
    # Eq. 13
    Mg = (m1 * g * e1 + (m2 + m3) * g * l1, m2 * g * e2 + m3 * g * l2, m3 * g * e3)
    # Eq. 15
    N = (m2 * e2 * l1 + m3 * l1 * l2, m3 * e3 * l1, m3 * e3 * l2)
    return B, Mg, N


def scaling(ph: PhysicalParams) -> Scaling:
    B, Mg, _ = _moments(ph)
    return Scaling(B1=B[0], M1=Mg[0], l1=ph.length[0])


def to_nondim(ph: PhysicalParams) -> NondimParams:
    """Physical -> non-dimensional parameters, Eq. 9-18 and 37.

    c_i = c̄_i / sqrt(M1 B1) (Eq. 10 without the printed factor 2, erratum E4),
    q1 = q̄_1 / M1 (Eq. 11, whose denominator is printed as M: erratum E5),
    ω1 = ω̄_1 / alpha1 (Eq. 18), η = h / l1, λ_i = l_i / l1 (Eq. 37).
    """
    B, Mg, N = _moments(ph)
    sc = scaling(ph)
    root = math.sqrt(Mg[0] * B[0])
    l1, l2, l3 = ph.length
    return NondimParams(
        beta2=B[1] / B[0], beta3=B[2] / B[0],
        mu2=Mg[1] / Mg[0], mu3=Mg[2] / Mg[0],
        nu12=N[0] / B[0], nu13=N[1] / B[0], nu23=N[2] / B[0],
        c1=ph.joint_damping[0] / root, c2=ph.joint_damping[1] / root, c3=ph.joint_damping[2] / root,
        q1=ph.forcing_amplitude / Mg[0],
        omega1=ph.forcing_frequency / sc.alpha1,
        eta=ph.wall_depth / l1,
        lambda2=l2 / l1, lambda3=l3 / l1,
        e=ph.restitution,
    )


def realize(nd: NondimParams, *, length1: float = 1.0, gravity: float = 9.81,
            mass_scale: float = 1.0) -> PhysicalParams:
    """A physical three-rod chain whose :func:`to_nondim` is ``nd``.

    The rods get their centres of mass at mid-length (e_yi = l_i / 2), which
    fixes the three free ratios of the inverse problem; masses and inertias then
    follow from Eq. 12-15.  Raises :class:`ParameterError` if ``nd`` is not a
    rod chain of that kind: the 16 numbers satisfy two identities for every
    chain obeying assumption (a) of the paper, nu23 = lambda2 nu13 and
    nu12 / mu2 = nu13 / mu3 (= alpha1^2 l1 / g), and the inertias must come out positive.
    """
    lam = (1.0, nd.lambda2, nd.lambda3)
    # identities of the physical chain
    if not math.isclose(nd.nu23, nd.lambda2 * nd.nu13, rel_tol=1e-9, abs_tol=1e-15):
        raise ParameterError(
            f"nu23: a rod chain has nu23 = lambda2 * nu13 = {nd.lambda2 * nd.nu13:.12g}, got {nd.nu23:.12g}")
    s = nd.nu13 / nd.mu3  # = alpha1^2 l1 / g
    if not math.isclose(nd.nu12 / nd.mu2, s, rel_tol=1e-9):
        raise ParameterError(
            f"nu12: a rod chain has nu12 / mu2 = nu13 / mu3 = {s:.12g}, got {nd.nu12 / nd.mu2:.12g}")
    # Units (ell = the paper's l_i): l1 = length1, B1 = mass_scale * length1^2, M1 = s * B1 * g / l1.
    ell = tuple(length1 * x for x in lam)
    B1 = mass_scale * length1**2
    e = tuple(x / 2.0 for x in ell)
    m3 = nd.nu13 * B1 / (e[2] * ell[0])
    m2 = (nd.nu12 * B1 / ell[0] - m3 * ell[1]) / e[1]
    M1 = s * B1 * gravity / ell[0]
    m1 = (M1 / gravity - (m2 + m3) * ell[0]) / e[0]
    J3 = nd.beta3 * B1 - m3 * e[2] ** 2
    J2 = nd.beta2 * B1 - m2 * e[1] ** 2 - m3 * ell[1] ** 2
    J1 = B1 - m1 * e[0] ** 2 - (m2 + m3) * ell[0] ** 2
    for name, val in (("mass[0]", m1), ("mass[1]", m2), ("mass[2]", m3),
                      ("inertia[0]", J1), ("inertia[1]", J2), ("inertia[2]", J3)):
        if val <= 0.0:
            raise ParameterError(
                f"{name}: the non-dimensional set has no realization as rods with mid-length "
                f"centres of mass ({name} would be {val:.4g}); give a physical scenario instead")
    root = math.sqrt(M1 * B1)
    alpha1 = math.sqrt(M1 / B1)
    return PhysicalParams(
        mass=(m1, m2, m3), length=ell, com=e, inertia=(J1, J2, J3), gravity=gravity,
        joint_damping=(nd.c1 * root, nd.c2 * root, nd.c3 * root),
        forcing_amplitude=nd.q1 * M1, forcing_frequency=nd.omega1 * alpha1,
        wall_depth=nd.eta * ell[0], restitution=nd.e,
    )


def identical_rods(mass: float = 1.0, length: float = 1.0, *, gravity: float = 9.81,
                   joint_damping=(0.0, 0.0, 0.0), forcing_amplitude: float = 0.0,
                   forcing_frequency: float = 1.0, wall_depth: float = math.inf,
                   restitution: float = 1.0) -> PhysicalParams:
    """Three identical uniform slender rods (Section 5): e_y = l/2, J_z = m l^2 / 12."""
    return PhysicalParams(
        mass=(mass,) * 3, length=(length,) * 3, com=(length / 2,) * 3,
        inertia=(mass * length**2 / 12.0,) * 3, gravity=gravity,
        joint_damping=tuple(joint_damping), forcing_amplitude=forcing_amplitude,
        forcing_frequency=forcing_frequency, wall_depth=wall_depth, restitution=restitution,
    )


def paper_parameters(q1: float = 0.75, *, c: float = 0.1, omega1: float = 1.0,
                     eta: float = 2.5, e: float = 1.0) -> NondimParams:
    """The paper's Section 5 system: three identical rods, c_i = c, ω1, η, e, q1.

    β, μ, ν (Eq. 39) come out of :func:`to_nondim` applied to uniform rods
    (1 kg, 1 m, g = 9.81); the loads are set in physical units from the
    requested non-dimensional values through the scales of Eq. 10-13, 16-18.
    """
    rods = identical_rods()
    sc = scaling(rods)
    root = math.sqrt(sc.M1 * sc.B1)
    rods = rods.replace(joint_damping=(c * root,) * 3, forcing_amplitude=q1 * sc.M1,
                        forcing_frequency=omega1 * sc.alpha1, wall_depth=eta * sc.l1,
                        restitution=e)
    return to_nondim(rods)
