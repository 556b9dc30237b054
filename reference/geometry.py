"""Geometry and units of the chain in NumPy: gaps, points, angles, energy, coordinate maps.

The one place where the paper's kinematics is written in NumPy (the symbolic
form, for compiled code and derivatives, is :mod:`mbxval.reference.model`).
Everything here works on non-dimensional states x = (ψ1, ψ2, ψ3, ψ̇1, ψ̇2, ψ̇3)
of shape (..., 6) (lengths in units of l1, world y up, O1 at the origin).

* :func:`gaps`: h_i = η - depth of O_{i+1} below O1 (Eq. 36), i = 1, 2, 3;
* :func:`gap_gradients`: their gradients ∇h_i (Eq. 34 restricted to ψ), ḣ_i = ∇h_i · ψ̇;
* :func:`points`: (x, y) of O2, O3, O4 (Eq. 36's depths are -y);
* :func:`wrap_angle`, :func:`state_distance`: ψ lives on a torus;
* :func:`energy`: E = ½ ψ̇ᵀ M ψ̇ - (cos ψ1 + μ2 cos ψ2 + μ3 cos ψ3) (Eq. 4, 7 with erratum E2);
* :data:`RELATIVE`, :data:`ABSOLUTE`: joint angles θ (θ1 = ψ1, θ_i = ψ_i - ψ_{i-1}) of
  the engines' kinematic trees, θ = RELATIVE ψ and ψ = ABSOLUTE θ;
* :data:`LN2` (nats -> bits) and :data:`POINT_NAMES`.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["LN2", "POINT_NAMES", "RELATIVE", "ABSOLUTE", "wrap_angle", "state_distance",
           "gaps", "gap_gradients", "points", "energy", "lengths"]

#: ln 2: exponents in bits are exponents in nats / LN2 (erratum E9)
LN2 = math.log(2.0)
#: the point of each constraint of Eq. 36
POINT_NAMES = {1: "O2", 2: "O3", 3: "O4 (tip)"}
#: θ = RELATIVE @ ψ: relative joint angles from absolute ones, shape (3, 3)
RELATIVE = np.array([[1.0, 0.0, 0.0], [-1.0, 1.0, 0.0], [0.0, -1.0, 1.0]])
#: ψ = ABSOLUTE @ θ, the inverse of :data:`RELATIVE`
ABSOLUTE = np.tril(np.ones((3, 3)))


def lengths(params) -> np.ndarray:
    """(1, λ2, λ3): rod lengths in units of l1 (Eq. 37), shape (3,)."""
    return np.array([1.0, params.lambda2, params.lambda3])


def wrap_angle(a):
    """Angles mapped to (-π, π]; any shape."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


def state_distance(a, b) -> np.ndarray:
    """Max-norm distance of states, angles compared modulo 2π; shapes broadcast over (..., 6)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    d[..., :3] = np.remainder(d[..., :3] + math.pi, 2 * math.pi) - math.pi
    return np.abs(d).max(axis=-1)


def gaps(params, x) -> np.ndarray:
    """Gaps h_i = η - depth of O_{i+1} (Eq. 36) for states (..., 6) -> (..., 3); inf without a wall."""
    x = np.asarray(x, float)
    depth = np.cumsum(lengths(params) * np.cos(x[..., :3]), axis=-1)
    return params.eta - depth


def penetrating(params, x, tol: float = 0.0, *, skip=()) -> list[int]:
    """The points (0-based: O2, O3, O4) of state ``x`` deeper in the wall than ``tol`` (h_i < -tol,
    Eq. 36), except those of ``skip``; [] without a wall.  The one penetration test of the
    problem: a scenario's initial state takes ``tol`` = 0 (the problem's h >= 0), an engine's
    start its ``gap_tol`` (what its event location may leave)."""
    if not params.has_wall:
        return []
    h = gaps(params, x)
    return [i for i in range(3) if h[i] < -tol and i not in skip]


def gap_gradients(params, psi) -> np.ndarray:
    """Rows ∇h_i(ψ) of Eq. 36 (H_i of Eq. 34 on ψ): ∂h_i/∂ψ_k = λ_k sin ψ_k for k <= i, else 0;
    psi (..., 3) -> (..., 3, 3)."""
    psi = np.asarray(psi, float)
    row = lengths(params) * np.sin(psi[..., :3])
    return np.tril(np.ones((3, 3))) * row[..., None, :]


def points(params, x) -> np.ndarray:
    """(x, y) of O2, O3, O4 for states (..., 6) -> (..., 3, 2), units of l1, y up."""
    x = np.asarray(x, float)
    lam = lengths(params)
    px = np.cumsum(lam * np.sin(x[..., :3]), axis=-1)
    py = -np.cumsum(lam * np.cos(x[..., :3]), axis=-1)
    return np.stack([px, py], axis=-1)


def energy(params, x) -> np.ndarray:
    """Non-dimensional energy E = ½ ψ̇ᵀ M(ψ) ψ̇ − (cos ψ1 + μ2 cos ψ2 + μ3 cos ψ3); x (n, 6) -> (n,).

    M is Eq. 4; the potential is that of D (Eq. 7 with μ, erratum E2).
    """
    x = np.atleast_2d(np.asarray(x, float))
    p1, p2, p3 = x[:, 0], x[:, 1], x[:, 2]
    w1, w2, w3 = x[:, 3], x[:, 4], x[:, 5]
    kin = 0.5 * (w1**2 + params.beta2 * w2**2 + params.beta3 * w3**2) \
        + params.nu12 * np.cos(p1 - p2) * w1 * w2 + params.nu13 * np.cos(p1 - p3) * w1 * w3 \
        + params.nu23 * np.cos(p2 - p3) * w2 * w3
    return kin - (np.cos(p1) + params.mu2 * np.cos(p2) + params.mu3 * np.cos(p3))
