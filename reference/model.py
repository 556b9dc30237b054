"""The hand-derived reference model, symbolic in CasADi.

Everything is a CasADi ``Function`` of the state x = (ψ1, ψ2, ψ3, ψ̇1, ψ̇2, ψ̇3)
(shape (6,); the paper's Eq. 24 interleaves angles and rates and appends ω1 t,
see :data:`EQ24_ORDER`), the non-dimensional time t and the parameter vector p
(order :data:`mbxval.reference.params.NONDIM_FIELDS`, shape (16,)).  Parameters
are symbolic inputs, so one compiled library serves every scenario and sweep.

Equations (numbers of the paper):

* M (Eq. 4), B (Eq. 5), C (Eq. 6), D (Eq. 7 corrected, erratum E2), F (Eq. 8);
  motion M ψ̈ + B ψ̇² + C ψ̇ + D = F (Eq. 2).
* gaps h_i (Eq. 36), their gradients ∇h_i = H_i restricted to ψ (Eq. 34).
* impact map g_i (Eq. 22-23): frictionless generalised Newton rule; its
  Jacobian G_i (Eq. 35); Müller's saltation matrix (Eq. 32-33)
  S_i = G_i + (f(x⁺) - G_i f(x⁻)) H_i / (H_i f(x⁻)).
* energy E = ½ ψ̇ᵀ M ψ̇ - (cos ψ1 + μ2 cos ψ2 + μ3 cos ψ3), whose rate is
  Fᵀψ̇ - ψ̇ᵀ C ψ̇ (the B terms are gyroscopic and do no work).

Several points at once (the project's contact rule), for every subset of the
constraints given as a bitmask m (bit i: constraint i + 1, Eq. 36; :func:`rows_of`),
with J_m the rows ∇h_i of m and the Delassus matrix D_m = J_m M⁻¹ J_mᵀ (positive
definite: the rows are independent wherever the points can touch):

* held set (:attr:`Model.held`, m = 0..7): M ψ̈ = r + J_mᵀ Λ_m, J_m ψ̈ = -J̇_m ψ̇
  (r = M ψ̈_free of Eq. 2, J̇ ψ̇ the curvature terms ψ̇ᵀ ∇²h_i ψ̇), so
  Λ_m = -D_m⁻¹ (J_m ψ̈_free + J̇_m ψ̇); outputs the constrained field, Λ (3,) (zero
  outside m; the wall's normal force in units of M1/l1) and the gap accelerations
  ḧ = J ψ̈ + J̇ ψ̇ (3,) with m held;
* impact on the active set (:attr:`Model.impact_set`, m = 1..7, Eq. 20-23 on several
  rows): M Δψ̇ = J_mᵀ Λ_m, J_m ψ̇⁺ = -E J_m ψ̇⁻ with E = diag(e_i) a restitution per
  constraint (an input, so that the rattling rule can give a slow point e = 0), i.e.
  Λ_m = -D_m⁻¹ (1 + E) J_m ψ̇⁻; for one row and e_i = e this is Eq. 22-23 exactly;
  its Jacobian G_m (Eq. 35 on several rows) in :attr:`Model.impact_set_jacobian`.
"""
from __future__ import annotations

import functools

import casadi as ca

from .params import NONDIM_FIELDS

__all__ = ["Model", "EQ24_ORDER", "model", "NX", "NP", "rows_of", "MASKS"]

NX = 6
NP = len(NONDIM_FIELDS)
#: index into our state x for each entry of the paper's Eq. 24 state (without ω1 t)
EQ24_ORDER = (0, 3, 1, 4, 2, 5)
#: the subsets of the three constraints as bitmasks (bit i: constraint i + 1), 0 = none
MASKS = tuple(range(8))


def rows_of(mask: int) -> tuple[int, ...]:
    """The constraints (0-based) of a subset bitmask: rows_of(5) == (0, 2)."""
    return tuple(i for i in range(3) if (mask >> i) & 1)


def _adj_solve(M, r):
    """M⁻¹ r for a symmetric 3x3 M by the adjugate (cheap, branch-free)."""
    a, b, c = M[0, 0], M[0, 1], M[0, 2]
    d, e, f = M[1, 1], M[1, 2], M[2, 2]
    A11 = d * f - e * e
    A12 = c * e - b * f
    A13 = b * e - c * d
    A22 = a * f - c * c
    A23 = b * c - a * e
    A33 = a * d - b * b
    det = a * A11 + b * A12 + c * A13
    inv = ca.vertcat(ca.horzcat(A11, A12, A13), ca.horzcat(A12, A22, A23),
                     ca.horzcat(A13, A23, A33)) / det
    return ca.mtimes(inv, r), inv


def _spd_solve(D, b):
    """D⁻¹ b for a symmetric positive definite D of size 1, 2 or 3 (adjugate, branch-free)."""
    n = D.shape[0]
    if n == 1:
        return b / D[0, 0]
    if n == 2:
        det = D[0, 0] * D[1, 1] - D[0, 1] * D[0, 1]
        return ca.vertcat(D[1, 1] * b[0] - D[0, 1] * b[1], D[0, 0] * b[1] - D[0, 1] * b[0]) / det
    return _adj_solve(D, b)[0]


def _pad(rows, values):
    """A (3,) vector with ``values`` at ``rows`` and zeros elsewhere."""
    out = [ca.SX(0)] * 3
    for k, i in enumerate(rows):
        out[i] = values[k]
    return ca.vertcat(*out)


class Model:
    """Symbolic expressions and CasADi functions of the reference model.

    Args:
        expand_trig: write cos(ψi-ψj), sin(ψi-ψj) as products of sin ψ, cos ψ
            (six transcendental calls per evaluation instead of twelve; the
            form used for compiled code).  The printed form (False) is what
            the tests compare it with.
    """

    def __init__(self, *, expand_trig: bool = True):
        self.expand_trig = expand_trig
        x = ca.SX.sym("x", NX)
        t = ca.SX.sym("t")
        p = ca.SX.sym("p", NP)
        P = {name: p[i] for i, name in enumerate(NONDIM_FIELDS)}
        psi, dpsi = x[:3], x[3:]
        self.x, self.t, self.p, self.P = x, t, p, P

        s = [ca.sin(psi[i]) for i in range(3)]
        c = [ca.cos(psi[i]) for i in range(3)]
        if expand_trig:
            cd = lambda i, j: c[i] * c[j] + s[i] * s[j]  # noqa: E731
            sd = lambda i, j: s[i] * c[j] - c[i] * s[j]  # noqa: E731
        else:
            cd = lambda i, j: ca.cos(psi[i] - psi[j])  # noqa: E731
            sd = lambda i, j: ca.sin(psi[i] - psi[j])  # noqa: E731
        nu = {(0, 1): P["nu12"], (0, 2): P["nu13"], (1, 2): P["nu23"]}

        M = ca.SX.zeros(3, 3)
        B = ca.SX.zeros(3, 3)
        M[0, 0], M[1, 1], M[2, 2] = 1, P["beta2"], P["beta3"]  # Eq. 4
        for (i, j), v in nu.items():
            M[i, j] = M[j, i] = v * cd(i, j)                     # Eq. 4
            B[i, j] = v * sd(i, j)                                # Eq. 5
            B[j, i] = -B[i, j]
        c1, c2, c3 = P["c1"], P["c2"], P["c3"]
        C = ca.vertcat(ca.horzcat(c1 + c2, -c2, 0), ca.horzcat(-c2, c2 + c3, -c3),
                       ca.horzcat(0, -c3, c3))                    # Eq. 6
        D = ca.vertcat(s[0], P["mu2"] * s[1], P["mu3"] * s[2])    # Eq. 7 (E2)
        F = ca.vertcat(P["q1"] * ca.cos(P["omega1"] * t), 0, 0)   # Eq. 8
        r = F - ca.mtimes(B, dpsi**2) - ca.mtimes(C, dpsi) - D
        ddpsi, Minv = _adj_solve(M, r)                           # Eq. 2
        f = ca.vertcat(dpsi, ddpsi)
        self.M, self.B, self.C, self.D, self.F, self.Minv, self.f = M, B, C, D, F, Minv, f

        # Eq. 36: gaps (depth of O2, O3, O4 below O1 in units of l1)
        lam = (1, P["lambda2"], P["lambda3"])
        depth = [lam[0] * c[0]]
        depth.append(depth[0] + lam[1] * c[1])
        depth.append(depth[1] + lam[2] * c[2])
        h = ca.vertcat(*[P["eta"] - d for d in depth])
        grad_h = ca.jacobian(h, psi)                              # rows ∇h_i (Eq. 34)
        hdot = ca.mtimes(grad_h, dpsi)
        hddot = ca.jacobian(hdot, x) @ f                          # free gap acceleration
        xpos = [lam[0] * s[0]]
        xpos.append(xpos[0] + lam[1] * s[1])
        xpos.append(xpos[1] + lam[2] * s[2])
        points = ca.vertcat(*[ca.vertcat(xpos[k], -depth[k]) for k in range(3)])  # (x, y) of O2, O3, O4
        self.h, self.grad_h, self.hdot = h, grad_h, hdot

        E = 0.5 * ca.mtimes(dpsi.T, ca.mtimes(M, dpsi)) - (c[0] + P["mu2"] * c[1] + P["mu3"] * c[2])
        forcing_power = ca.dot(F, dpsi)
        damping_power = ca.mtimes(dpsi.T, ca.mtimes(C, dpsi))
        A = ca.jacobian(f, x)                                      # Eq. 27 (6x6 block)
        divergence = ca.trace(A)

        fn = {}
        fn["mass_matrix"] = ca.Function("mass_matrix", [x, p], [M], ["x", "p"], ["M"])
        fn["terms"] = ca.Function("terms", [x, t, p], [M, B, C, D, F], ["x", "t", "p"],
                                  ["M", "B", "C", "D", "F"])
        fn["rhs"] = ca.Function("rhs", [x, t, p], [f], ["x", "t", "p"], ["xdot"])
        fn["jacobian"] = ca.Function("jacobian", [x, t, p], [A], ["x", "t", "p"], ["A"])
        fn["gaps"] = ca.Function("gaps", [x, p], [h, hdot, grad_h], ["x", "p"], ["h", "hdot", "grad_h"])
        fn["gap_acceleration"] = ca.Function("gap_acceleration", [x, t, p], [hddot],
                                             ["x", "t", "p"], ["hddot"])
        fn["points"] = ca.Function("points", [x, p], [points, ca.jacobian(points, psi)],
                                   ["x", "p"], ["points", "jacobian"])
        fn["energy"] = ca.Function("energy", [x, t, p], [E, forcing_power, damping_power],
                                   ["x", "t", "p"], ["E", "forcing_power", "damping_power"])
        fn["divergence"] = ca.Function("divergence", [x, t, p], [divergence], ["x", "t", "p"], ["div"])

        # Eq. 22-23 and 32-35 for each constraint
        self.impact, self.impact_jacobian, self.saltation, self.contact_rhs = [], [], [], []
        for i in range(3):
            n = grad_h[i, :].T
            Mn = ca.mtimes(Minv, n)
            lam_imp = -(1 + P["e"]) * ca.dot(n, dpsi) / ca.dot(n, Mn)   # percussion, Eq. 20
            xp = ca.vertcat(psi, dpsi + lam_imp * Mn)                    # Eq. 22-23
            G = ca.jacobian(xp, x)                                      # Eq. 35
            H = ca.jacobian(h[i], x)                                    # Eq. 34
            f_minus = f
            f_plus = ca.substitute(f, x, xp)
            Hf = ca.mtimes(H, f_minus)
            S = G + ca.mtimes(f_plus - ca.mtimes(G, f_minus), H) / Hf    # Eq. 32-33
            self.impact.append(ca.Function(f"impact{i+1}", [x, p], [xp, lam_imp], ["x", "p"],
                                           ["x_plus", "percussion"]))
            self.impact_jacobian.append(ca.Function(f"impact_jacobian{i+1}", [x, p], [G], ["x", "p"], ["G"]))
            self.saltation.append(ca.Function(f"saltation{i+1}", [x, t, p], [S], ["x", "t", "p"], ["S"]))
            # persistent contact: h_i held at zero, M ψ̈ = r + Λ n, n·ψ̈ = -ψ̇ᵀ ∇²h_i ψ̇
            curv = ca.mtimes(ca.jacobian(ca.mtimes(n.T, dpsi), psi), dpsi)
            free = ddpsi
            Lam = -(ca.dot(n, free) + curv) / ca.dot(n, Mn)
            fc = ca.vertcat(dpsi, free + Lam * Mn)
            self.contact_rhs.append(ca.Function(f"contact_rhs{i+1}", [x, t, p], [fc, Lam],
                                                ["x", "t", "p"], ["xdot", "multiplier"]))

        # several constraints at once (module docstring): held sets and impacts by subset
        e3 = ca.SX.sym("e", 3)
        curv = ca.mtimes(ca.jacobian(hdot, psi), dpsi)                 # J̇ ψ̇ (3,)
        self.held, self.impact_set, self.impact_set_jacobian = {}, {}, {}
        for mask in MASKS:
            rows = list(rows_of(mask))
            if rows:
                J = grad_h[rows, :]
                W = ca.mtimes(Minv, J.T)
                D = ca.mtimes(J, W)                                      # Delassus matrix
                Lam = _spd_solve(D, -(ca.mtimes(J, ddpsi) + curv[rows]))
                acc = ddpsi + ca.mtimes(W, Lam)
                Lam3 = _pad(rows, Lam)
            else:
                acc, Lam3 = ddpsi, ca.SX.zeros(3)
            fc = ca.vertcat(dpsi, acc)
            hdd = ca.mtimes(grad_h, acc) + curv
            self.held[mask] = ca.Function(f"held{mask}", [x, t, p], [fc, Lam3, hdd],
                                          ["x", "t", "p"], ["xdot", "multiplier", "hddot"])
            if not rows:
                continue
            Perc = _spd_solve(D, -(1 + e3[rows]) * ca.mtimes(J, dpsi))   # Eq. 20 on the rows
            xp = ca.vertcat(psi, dpsi + ca.mtimes(W, Perc))               # Eq. 22-23 on the rows
            self.impact_set[mask] = ca.Function(
                f"impact_set{mask}", [x, p, e3], [xp, _pad(rows, Perc)], ["x", "p", "e"],
                ["x_plus", "percussion"])
            self.impact_set_jacobian[mask] = ca.Function(
                f"impact_set_jacobian{mask}", [x, p, e3], [ca.jacobian(xp, x)], ["x", "p", "e"], ["G"])
        self.fn = fn

    # -- numeric convenience (slow path: one CasADi call each) -----------------
    def __getattr__(self, name):
        fn = self.__dict__.get("fn", {})
        if name in fn:
            return fn[name]
        raise AttributeError(name)


@functools.lru_cache(maxsize=2)
def model(expand_trig: bool = True) -> Model:
    """The shared symbolic model (built once per process)."""
    return Model(expand_trig=expand_trig)
