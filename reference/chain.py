"""Derive, do not trust: an n-rod planar chain from its Lagrangian, in CasADi.

Physical units, absolute angles ψ_k from the downward vertical, physical time τ.
For rod k (k = 0..n-1) with mass m_k, length l_k, centre-of-mass offset e_k and
central inertia J_k, the centre of mass is at

    r_k = Σ_{j<k} l_j u(ψ_j) + e_k u(ψ_k),   u(ψ) = (sin ψ, -cos ψ),

T = ½ Σ (m_k |ṙ_k|² + J_k ψ̇_k²), V = Σ m_k g y_k, and the Rayleigh function of
joint dampers R = ½ Σ c̄_k (ψ̇_k - ψ̇_{k-1})² (ψ̇_{-1} = 0).  Lagrange's equations

    M(ψ) ψ̈ + h(ψ, ψ̇) + ∂R/∂ψ̇ + ∂V/∂ψ = Q,
    M = ∂²T/∂ψ̇², h = (∂/∂ψ (∂T/∂ψ̇)) ψ̇ - ∂T/∂ψ,

are formed by symbolic differentiation only.  For n = 3 they must equal the
hand-derived Eq. 2-7 scaled back to physical units:
M = B1 M_nd, h = B1 B_nd ψ̇² (ψ̇ = dψ/dτ), ∂V/∂ψ = M1 D_nd, ∂R/∂ψ̇ = √(M1 B1) C_nd ψ̇;
``mbxval crosscheck`` measures that at random states (the Lagrangian probe of
:mod:`mbxval.comparisons.analysis.crosscheck`), :mod:`.errata` uses it to reveal misprints.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["Chain", "chain_from_physical"]


@dataclass(frozen=True)
class Chain:
    """CasADi functions of an n-rod chain (all shapes (n,) or (n, n)).

    mass_matrix(psi) -> M; velocity_terms(psi, dpsi) -> h; gravity(psi) -> ∂V/∂ψ;
    damping(dpsi) -> ∂R/∂ψ̇; energy(psi, dpsi) -> (T, V);
    forward(psi, dpsi, tau) -> ψ̈ for joint torques tau applied on the joints.
    """

    n: int
    mass_matrix: ca.Function
    velocity_terms: ca.Function
    gravity: ca.Function
    damping: ca.Function
    energy: ca.Function
    forward: ca.Function


def chain_from_physical(mass, length, com, inertia, gravity, joint_damping=None) -> Chain:
    """Build the Lagrangian chain for per-rod arrays of any common length n >= 1."""
    m = np.asarray(mass, float)
    n = m.size
    ell, e, J = (np.asarray(a, float) for a in (length, com, inertia))
    c = np.zeros(n) if joint_damping is None else np.asarray(joint_damping, float)
    if not (ell.size == e.size == J.size == c.size == n) or n < 1:
        raise ValueError("chain: mass, length, com, inertia, joint_damping need one entry per rod")
    psi = ca.SX.sym("psi", n)
    dpsi = ca.SX.sym("dpsi", n)
    tau = ca.SX.sym("tau", n)
    base = ca.SX.zeros(2)
    T = 0
    V = 0
    for k in range(n):
        u = ca.vertcat(ca.sin(psi[k]), -ca.cos(psi[k]))
        r = base + e[k] * u
        v = ca.jtimes(r, psi, dpsi)
        T += 0.5 * m[k] * ca.dot(v, v) + 0.5 * J[k] * dpsi[k] ** 2
        V += m[k] * gravity * r[1]
        base = base + ell[k] * u
    rel = ca.vertcat(dpsi[0], dpsi[1:] - dpsi[:-1]) if n > 1 else dpsi
    R = 0.5 * ca.sum1(ca.DM(c) * rel**2)
    dT = ca.gradient(T, dpsi)
    M = ca.jacobian(dT, dpsi)
    h = ca.mtimes(ca.jacobian(dT, psi), dpsi) - ca.gradient(T, psi)
    G = ca.gradient(V, psi)
    Dmp = ca.gradient(R, dpsi)
    # joint torque tau_k acts on rod k and reacts on rod k-1: generalized force in ψ
    Q = tau - ca.vertcat(tau[1:], 0) if n > 1 else tau
    acc = ca.solve(M, Q - h - Dmp - G)
    return Chain(
        n=n,
        mass_matrix=ca.Function("M", [psi], [M]),
        velocity_terms=ca.Function("h", [psi, dpsi], [h]),
        gravity=ca.Function("G", [psi], [G]),
        damping=ca.Function("R", [dpsi], [Dmp]),
        energy=ca.Function("E", [psi, dpsi], [T, V]),
        forward=ca.Function("fd", [psi, dpsi, tau], [acc]),
    )
