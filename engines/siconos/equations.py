"""The chain's equations of motion in Siconos' form, derived here with SymPy and written as C.

Siconos integrates a :class:`LagrangianDS`

    M(q) v' + F_gyr(q, v) + F_int(t, q, v) = F_ext(t) + p,     q' = v,

and one ``LagrangianScleronomousR`` per wall point, y = h(q), p = ∇h(q)ᵀ λ.  This module derives
every one of those operators from the PHYSICAL parameters (SI units, physical time τ) in the
engine's own coordinates -- the relative joint angles q = (θ1, θ2, θ3), θ1 = ψ1, θ_i = ψ_i - ψ_{i-1}
-- from a Lagrangian written out here, independently of the reference model:

* the centre of mass of rod i is at O_i + e_i u_i and O_{i+1} = O_i + l_i u_i, with
  u_i = (sin φ_i, -cos φ_i), φ_i = θ1 + ... + θi (the rod's absolute angle), O_1 at the origin;
* T = Σ ½ m_i |ṙ_Ci|² + ½ J_i φ̇_i², V = Σ m_i g y_Ci;
* the damper of joint i does the virtual work -c̄_i θ̇_i δθ_i, the forcing torque on rod 1 the
  work q̄1 cos(ω̄1 τ) δφ_1 = q̄1 cos(ω̄1 τ) δθ1;

so that M = ∂²T/∂v², F_gyr = (∂M/∂q · v) v - ∂T/∂q (the Coriolis and centrifugal terms of
d/dt ∂T/∂v - ∂T/∂q), F_int = ∂V/∂q + c̄ v, F_ext = (q̄1 cos ω̄1 τ, 0, 0) with q̄1, ω̄1 the DS's
parameters z (:data:`.forcing.FORCING_Z`, set per run: one library serves a continuation in q1 or ω1).  The gaps are
h_i(q) = y(O_{i+1}) + h (metres, the wall h below O_1; Eq. 36 times l1), with their Jacobians
and the time derivatives of the Jacobians (what Siconos' event-driven scheme needs for the
gap accelerations).

:func:`c_source` writes them as C functions with Siconos' plugin signatures (column-major
matrices); :mod:`.plugins` compiles them.  SymPy is used here, in the parent process, only.
"""
from __future__ import annotations

import math

import sympy as sp

from .forcing import FORCING_Z

__all__ = ["derive", "c_source", "PLUGINS", "RELATION_PLUGINS"]

#: plugin function names of the dynamical system: (Siconos setter, C name)
PLUGINS = {
    "mass": "setComputeMassFunction",
    "fgyr": "setComputeFGyrFunction",
    "jac_fgyr_q": "setComputeJacobianFGyrqFunction",
    "jac_fgyr_v": "setComputeJacobianFGyrqDotFunction",
    "fint": "setComputeFIntFunction",
    "jac_fint_q": "setComputeJacobianFIntqFunction",
    "jac_fint_v": "setComputeJacobianFIntqDotFunction",
    "fext": "setComputeFExtFunction",
}
#: plugin function names of wall point k (1, 2, 3): gap h, its Jacobian, the Jacobian's rate
RELATION_PLUGINS = ("gap{k}", "jac_gap{k}", "dotjac_gap{k}")


def derive(physical) -> dict:
    """The operators of the chain as SymPy expressions in q, v (3 symbols each) and τ.

    Returns {"q", "v", "tau": symbols, "M" (3x3), "fgyr", "fint", "fext" (3x1), their
    Jacobians "jac_fgyr_q", "jac_fgyr_v", "jac_fint_q", "jac_fint_v" (3x3), and per wall
    point k = 1, 2, 3: "gap{k}" (1x1), "jac_gap{k}" (1x3), "dotjac_gap{k}" (1x3)}.
    """
    ph = physical
    q = sp.Matrix(sp.symbols("q0:3", real=True))
    v = sp.Matrix(sp.symbols("v0:3", real=True))
    tau = sp.Symbol("tau", real=True)
    m, lengths, e, J = ph.mass, ph.length, ph.com, ph.inertia
    g = ph.gravity
    phi = [q[0], q[0] + q[1], q[0] + q[1] + q[2]]
    joint = sp.Matrix([0, 0])
    kinetic, potential, points = 0, 0, []
    for i in range(3):
        u = sp.Matrix([sp.sin(phi[i]), -sp.cos(phi[i])])
        com = joint + sp.Float(e[i]) * u
        vel = com.jacobian(q) * v
        phidot = sum(v[: i + 1])
        kinetic += sp.Rational(1, 2) * sp.Float(m[i]) * (vel.T * vel)[0] \
            + sp.Rational(1, 2) * sp.Float(J[i]) * phidot**2
        potential += sp.Float(m[i]) * sp.Float(g) * com[1]
        joint = joint + sp.Float(lengths[i]) * u
        points.append(joint)
    M = sp.hessian(kinetic, v)
    dT_dq = sp.Matrix([sp.diff(kinetic, qi) for qi in q])
    # d/dt (M v) = M v' + (dM/dt) v; the velocity terms are (dM/dt) v - ∂T/∂q
    dM_dt = sp.Matrix(3, 3, lambda i, j: sum(sp.diff(M[i, j], q[k]) * v[k] for k in range(3)))
    fgyr = (dM_dt * v - dT_dq).applyfunc(sp.expand)
    damping = sp.Matrix([sp.Float(c) for c in ph.joint_damping])
    fint = sp.Matrix([sp.diff(potential, qi) for qi in q]) + sp.matrix_multiply_elementwise(damping, v)
    # the forcing's amplitude and frequency are the DS's parameters z (FORCING_Z), not constants:
    # a continuation in q1 or ω1 runs every value on one compiled library
    amp, freq = sp.symbols(FORCING_Z)
    fext = sp.Matrix([amp * sp.cos(freq * tau), 0, 0])
    out = {"q": q, "v": v, "tau": tau, "M": M, "fgyr": fgyr, "fint": fint, "fext": fext,
           "jac_fgyr_q": fgyr.jacobian(q), "jac_fgyr_v": fgyr.jacobian(v),
           "jac_fint_q": fint.jacobian(q), "jac_fint_v": fint.jacobian(v)}
    depth = ph.wall_depth if math.isfinite(ph.wall_depth) else 0.0
    for k, point in enumerate(points, start=1):
        h = sp.Matrix([point[1] + sp.Float(depth)])
        G = h.jacobian(q)
        out[f"gap{k}"] = h
        out[f"jac_gap{k}"] = G
        out[f"dotjac_gap{k}"] = sp.Matrix([[sum(sp.diff(G[0, j], q[i]) * v[i] for i in range(3))
                                             for j in range(3)]])
    return out


def _body(expr: sp.Matrix, *, uses_q: bool = True, uses_v: bool = False, uses_time: bool = False,
          uses_z: bool = False) -> str:
    """C statements writing ``expr`` column-major into ``out`` (common subexpressions
    eliminated), from the arrays ``qa`` (and ``va``), ``time`` and the parameters ``z``."""
    flat = [expr[i, j] for j in range(expr.cols) for i in range(expr.rows)]
    subs, reduced = sp.cse(flat, symbols=sp.numbered_symbols("w"))
    lines = [f"  const double q{i} = qa[{i}];" for i in range(3)] if uses_q else []
    if uses_v:
        lines += [f"  const double v{i} = va[{i}];" for i in range(3)]
    if uses_time:
        lines.append("  const double tau = time;")
    if uses_z:
        lines += [f"  const double {name} = z[{i}];" for i, name in enumerate(FORCING_Z)]
    lines += [f"  const double {s} = {sp.ccode(val)};" for s, val in subs]
    lines += [f"  out[{i}] = {sp.ccode(val)};" for i, val in enumerate(reduced)]
    return "\n".join(lines)


def c_source(ops: dict) -> str:
    """The C source of every plugin (Siconos' plugin signatures, PluginTypes.hpp)."""
    head = ("/* generated by mbxval.engines.siconos.equations: the triple pendulum's Lagrangian "
            "operators */\n#include <math.h>\n#pragma GCC diagnostic ignored \"-Wunused-variable\"\n")
    # FPtr7: (sizeOfq, q, mass, sizeZ, z)
    fns = [f"void mass(unsigned int n, const double *qa, double *out, unsigned int nz, double *z)\n"
           f"{{\n{_body(ops['M'])}\n}}\n"]
    for name in ("fgyr", "jac_fgyr_q", "jac_fgyr_v"):  # FPtr5: (n, q, v, out, nz, z)
        fns.append(f"void {name}(unsigned int n, const double *qa, const double *va, double *out, "
                   f"unsigned int nz, double *z)\n{{\n{_body(ops[name], uses_v=True)}\n}}\n")
    for name in ("fint", "jac_fint_q", "jac_fint_v"):  # FPtr6: (t, n, q, v, out, nz, z)
        fns.append(f"void {name}(double time, unsigned int n, const double *qa, const double *va, "
                   f"double *out, unsigned int nz, double *z)\n"
                   f"{{\n{_body(ops[name], uses_v=True, uses_time=True)}\n}}\n")
    # VectorFunctionOfTime: (t, n, out, nz, z)
    fns.append("void fext(double time, unsigned int n, double *out, unsigned int nz, double *z)\n"
               f"{{\n{_body(ops['fext'], uses_q=False, uses_time=True, uses_z=True)}\n}}\n")
    for k in (1, 2, 3):
        # FPtr3 (h, G0): (sizeOfq, q, sizeOfy, out, nz, z)
        for name in (f"gap{k}", f"jac_gap{k}"):
            fns.append(f"void {name}(unsigned int n, const double *qa, unsigned int ny, double *out, "
                       f"unsigned int nz, double *z)\n{{\n{_body(ops[name])}\n}}\n")
        # FPtr2 (dotjacqh, what LagrangianScleronomousR::computeDotJachq calls):
        # (sizeOfq, q, sizeOfqdot, v, out, nz, z)
        fns.append(f"void dotjac_gap{k}(unsigned int n, const double *qa, unsigned int nv, "
                   f"const double *va, double *out, unsigned int nz, double *z)\n"
                   f"{{\n{_body(ops[f'dotjac_gap{k}'], uses_v=True)}\n}}\n")
    return head + "\n".join(fns)
