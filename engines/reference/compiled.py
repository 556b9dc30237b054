"""Compiled route of the reference engine: CasADi-generated C plus a hand-written driver.

The symbolic model (:func:`mbxval.reference.model.model`) is turned into C by
CasADi's ``CodeGenerator`` (functions built with common-subexpression
elimination, ``cos(a-b)`` expanded into products of sin/cos), the driver
``solver.c`` (integrators, events, sampling) and ``contact.c`` (the contact rule at
an event instant: impacts on an active set, held sets, the saltation) are appended,
and the whole file is compiled once with ``gcc -O3 -shared -fPIC`` into a
per-user cache (``$MBXVAL_CACHE``, else ``$XDG_CACHE_HOME/mbxval``, else
``~/.cache/mbxval``), keyed by a hash of the generated source, then loaded with
ctypes.  Parameters p (shape (16,), order
:data:`~mbxval.reference.params.NONDIM_FIELDS`) are inputs, so one library
serves every scenario.

Generated functions (all prefixed ``mbx_`` so that none clashes with a libc
symbol; x shape (6,), t scalar):

* ``mbx_rhs(x, u, p) -> f``                       Eq. 2 as a first-order system
* ``mbx_jac(x, u, p) -> (f, A[3:, :], tr A)``      Eq. 27 (A = df/dx; its upper half is [0 I];
  the driver forms A Phi of Eq. 26 itself)
* ``mbx_gaps(x, p) -> (h, hdot, grad_h)``          Eq. 36, 34
* ``mbx_gapacc(x, u, p) -> hddot``                 free gap accelerations
* ``mbx_hold{m}(x, u, p) -> (f_c, Lambda (3,))``  the constraints of bitmask m = 1..7
  (bit i: constraint i + 1) held at zero (bilateral), Lambda zero outside m
* ``mbx_hjac{m}(x, u, p) -> (f_c, A_c[3:, :], tr A_c)``: the same for f_c
* ``mbx_lcp{m}(x, u, p) -> (Lambda (3,), hddot (3,))`` m = 0..7: multipliers and gap
  accelerations with m held (m = 0: the free gap accelerations), for the held-set rule
* ``mbx_newton{m}(x, p, e (3,)) -> (x+, percussion (3,))``  Eq. 20-23 on the active set m,
  restitution e_i per constraint (the rattling rule gives a slow point e_i = 0)
* ``mbx_newjac{m}(x, p, e) -> G``                    its Jacobian (Eq. 35 on several rows); the
  driver forms the saltation matrix (Eq. 32-33) from it and the fields on both sides
* ``mbx_energy(x, t, p) -> (E, forcing power, damping power)``, ``mbx_divergence(x, u, p)``

(see :mod:`mbxval.reference.model` for the subset equations).  For the tests,
:func:`functions` also holds the single-constraint maps of the paper,
``mbx_impact{i}(x, p) -> (x+, percussion)`` (Eq. 20-23), ``mbx_salt{i}(x, u, p) -> S``
(Eq. 32-35, Müller) and ``mbx_stick{i}(x, u, p) -> S`` (the entry into persistent
contact), i = 1..3, which are not compiled (the driver uses the subset functions);

where u = q1 cos(omega1 t) is the forcing torque of Eq. 8: time enters the
equations only through it, and the driver evaluates the cosine once per
distinct stage time.  In the generated C the functions the driver calls take
sin ψ and cos ψ (shape (3,) each) as two more inputs instead of calling
sin/cos themselves (:func:`compiled_functions`); the driver computes the six
values together, in a loop the compiler vectorises.

The return codes of ``mbx_integrate`` are generated into the header too
(:func:`return_codes`): the run statuses of
:class:`~mbxval.reference.results.Status` (``MBX_<NAME> = code``) and the
driver's own codes :class:`DriverCode`, so each number is defined once.

The same CasADi functions, evaluated by CasADi itself, drive the independent
oracle (the test oracle (``tests/oracle.py``)).
"""
from __future__ import annotations

import ctypes
import enum
import functools
import hashlib
import os
import platform
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from mbxval.reference.model import MASKS, NP, NX, model, rows_of
from mbxval.reference.params import NONDIM_FIELDS
from mbxval.reference.results import EngineError, Status

from ..plumbing import CompilerNotFound, cache_dir, find_compiler

__all__ = ["functions", "generate_source", "cache_dir", "find_compiler", "build_library",
           "library", "CompilerNotFound", "MbxOptions", "MbxState", "NZ", "EV_SIZE",
           "DriverCode", "Why", "return_codes", "CFLAGS", "PORTABLE_CFLAGS", "CONTRACTED_CFLAGS", "BUILDS", "forces"]

#: length of the driver's state vector z = (x (6), Phi (36, column-major), divergence integral)
NZ = NX + NX * NX + 1
#: doubles per event record: t, kind, constraint, psi (3), dpsi- (3), dpsi+ (3), force
EV_SIZE = 13
# -fno-semantic-interposition lets the driver inline the generated functions
# (they are exported, so with plain -fPIC every call would go through the PLT)
CFLAGS = ("-O3", "-march=native", "-fno-math-errno", "-fno-semantic-interposition", "-shared",
          "-fPIC", "-std=c99")
#: the portable build: no CPU-specific instructions and no fused multiply-adds
#: (-ffp-contract=off; CI's second pass of the tight tests builds the default like this)
PORTABLE_CFLAGS = ("-O2", "-ffp-contract=off", "-fno-math-errno", "-fno-semantic-interposition",
                   "-shared", "-fPIC", "-std=c99")
#: the contracted build: every a*b + c the compiler can fuse becomes one fused multiply-add
#: (where the CPU has them), so its round-off differs from the default build's at every
#: operation, as another machine's (another libm, BLAS kernel or compiler) does; the spread
#: of a run between the two is one measurement of its arithmetic floor
CONTRACTED_CFLAGS = ("-O3", "-march=native", "-ffp-contract=fast", "-fno-math-errno",
                     "-fno-semantic-interposition", "-shared", "-fPIC", "-std=c99")
#: the builds of the reference's C code: 'default' (:data:`CFLAGS`, or $MBXVAL_CFLAGS),
#: 'portable' (:data:`PORTABLE_CFLAGS`) and 'contracted' (:data:`CONTRACTED_CFLAGS`)
BUILDS = ("default", "portable", "contracted")
_E_INDEX = NONDIM_FIELDS.index("e")
_ABI = 8  # bump when the structs below change


class DriverCode(enum.IntEnum):
    """Return codes of ``mbx_integrate`` that are not run statuses (those are :class:`Status`)."""

    #: the event buffer is nearly full: drain it and call again (the span continues)
    BUFFER_FULL = 4
    #: the start state penetrates the wall (h_i < -gap_tol)
    BAD_INPUT = 5
    #: ``pause_evals`` rhs evaluations done in this call: call again (the span continues)
    PAUSED = 6


if {c.value for c in DriverCode} & {s.code for s in Status}:  # pragma: no cover
    raise ImportError("reference driver: a DriverCode collides with a Status code")


def return_codes() -> dict[str, int]:
    """The C names of the return codes: MBX_<name> for every Status and DriverCode member."""
    return {**{f"MBX_{s.name}": s.code for s in Status},
            **{f"MBX_{c.name}": int(c.value) for c in DriverCode}}


def _dense(e):
    return ca.densify(e)


_Q_INDEX = NONDIM_FIELDS.index("q1")
_W_INDEX = NONDIM_FIELDS.index("omega1")


def _with_forcing(p, u):
    """p with q1 -> u and omega1 -> 0, so that F = (u, 0, 0) (Eq. 8 with u = q1 cos(omega1 t))."""
    entries = [p[i] for i in range(NP)]
    entries[_Q_INDEX] = u
    entries[_W_INDEX] = ca.SX(0)
    return ca.vertcat(*entries)


@functools.lru_cache(maxsize=1)
def functions() -> dict[str, ca.Function]:
    """The CasADi functions of the compiled route, by C name (each built with cse).

    Time enters the equations only through the forcing torque
    u = q1 cos(omega1 t) (Eq. 8), so every function of the flow takes u instead
    of t (the driver evaluates the cosine once per distinct stage time).
    Inputs: x (6,), u scalar, p (16,); every output is dense.
    """
    m = model(expand_trig=True)
    x = ca.SX.sym("x", NX)
    t = ca.SX.sym("t")
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", NP)
    pu = _with_forcing(p, u)
    zero = ca.SX(0)
    opts = {"cse": True}
    fns = {}

    def add(name, ins, outs, names_in, names_out):
        fns[name] = ca.Function(name, ins, [_dense(o) for o in outs], names_in, names_out, opts)

    f = m.rhs(x, zero, pu)
    A = ca.jacobian(f, x)
    add("mbx_rhs", [x, u, p], [f], ["x", "u", "p"], ["f"])
    # the same with only the lower half of A (its upper half is [0 I]); the driver multiplies
    add("mbx_jac", [x, u, p], [f, A[3:, :], ca.trace(A)], ["x", "u", "p"], ["f", "A_lower", "div"])
    h, hdot, grad_h = m.gaps(x, p)
    add("mbx_gaps", [x, p], [h, hdot, grad_h], ["x", "p"], ["h", "hdot", "grad_h"])
    add("mbx_gapacc", [x, u, p], [m.gap_acceleration(x, zero, pu)], ["x", "u", "p"], ["hddot"])
    E, fp, dp = m.energy(x, t, p)
    add("mbx_energy", [x, t, p], [E, fp, dp], ["x", "t", "p"], ["E", "forcing_power", "damping_power"])
    add("mbx_divergence", [x, u, p], [ca.trace(A)], ["x", "u", "p"], ["div"])
    # p with e = 0: the completely inelastic map of the entry into persistent contact
    # (the single-constraint maps of the paper, for the tests; not compiled)
    pu0 = ca.vertcat(pu[:_E_INDEX], 0, pu[_E_INDEX + 1:])
    for i in range(3):
        k = i + 1
        xp, lam = m.impact[i](x, p)
        add(f"mbx_impact{k}", [x, p], [xp, lam], ["x", "p"], ["x_plus", "percussion"])
        add(f"mbx_salt{k}", [x, u, p], [m.saltation[i](x, zero, pu)], ["x", "u", "p"], ["S"])
        # Entry into persistent contact (Eq. 32-33 with the constrained field after the
        # event): S = G0 + (f_c(x+) - G0 f(x-)) H / (H f(x-)), G0 the e = 0 impact Jacobian.
        # It maps every perturbation onto the tangent space of {h_i = 0, hdot_i = 0}.
        xp0, _ = m.impact[i](x, pu0)
        G0 = ca.jacobian(xp0, x)
        fc_plus = m.held[1 << i](xp0, zero, pu)[0]
        H = ca.jacobian(h[i], x)
        S0 = G0 + ca.mtimes(fc_plus - ca.mtimes(G0, f), H) / ca.mtimes(H, f)
        add(f"mbx_stick{k}", [x, u, p], [S0], ["x", "u", "p"], ["S"])
    # several constraints at once: every subset m of the three (bit i: constraint i + 1)
    e3 = ca.SX.sym("e", 3)
    for mask in MASKS:
        fc, lam3, hdd = m.held[mask](x, zero, pu)
        add(f"mbx_lcp{mask}", [x, u, p], [lam3, hdd], ["x", "u", "p"], ["multiplier", "hddot"])
        if not rows_of(mask):
            continue
        add(f"mbx_hold{mask}", [x, u, p], [fc, lam3], ["x", "u", "p"], ["f", "multiplier"])
        Ac = ca.jacobian(fc, x)
        add(f"mbx_hjac{mask}", [x, u, p], [fc, Ac[3:, :], ca.trace(Ac)], ["x", "u", "p"],
            ["f", "A_lower", "div"])
        xp, perc = m.impact_set[mask](x, p, e3)
        add(f"mbx_newton{mask}", [x, p, e3], [xp, perc], ["x", "p", "e"], ["x_plus", "percussion"])
        add(f"mbx_newjac{mask}", [x, p, e3], [m.impact_set_jacobian[mask](x, p, e3)],
            ["x", "p", "e"], ["G"])
    return fns


def _substitute_trig(fn: ca.Function, n_angles: int = 3) -> ca.Function:
    """``fn`` with sin(x_j), cos(x_j) (j < 3, x its first input) turned into inputs.

    Rebuilds the SX algorithm instruction by instruction; the result takes two
    more inputs, s = sin(ψ) and c = cos(ψ) (shape (3,) each), which the driver
    computes for the three angles at once (the transcendental calls dominate
    the cost of a step otherwise).  Every other operation is copied as is.
    """
    ins = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
    S, C = ca.SX.sym("sin_psi", n_angles), ca.SX.sym("cos_psi", n_angles)
    outs = [ca.SX.zeros(fn.sparsity_out(i)) for i in range(fn.n_out())]
    work: dict = {}
    source: dict = {}  # work slot -> (input, nonzero) while it holds an input element
    for k in range(fn.n_instructions()):
        op, a, o = fn.instruction_id(k), fn.instruction_input(k), fn.instruction_output(k)
        if op == ca.OP_INPUT:
            work[o[0]] = ins[a[0]].nz[a[1]]
            source[o[0]] = (a[0], a[1])
            continue
        if op == ca.OP_OUTPUT:
            outs[o[0]].nz[o[1]] = work[a[0]]
            continue
        if op == ca.OP_CONST:
            val = ca.SX(fn.instruction_constant(k))
        elif op in (ca.OP_SIN, ca.OP_COS) and source.get(a[0], (None, n_angles))[0] == 0 \
                and source[a[0]][1] < n_angles:
            j = source[a[0]][1]
            val = S[j] if op == ca.OP_SIN else C[j]
        elif len(a) == 1:
            val = ca.SX.unary(op, work[a[0]])
        elif len(a) == 2:
            val = ca.SX.binary(op, work[a[0]], work[a[1]])
        else:
            raise EngineError(f"reference engine: {fn.name()}: unsupported SX instruction {op}")
        work[o[0]] = val
        source.pop(o[0], None)
    return ca.Function(fn.name(), ins + [S, C], outs,
                       [fn.name_in(i) for i in range(fn.n_in())] + ["sin_psi", "cos_psi"],
                       [fn.name_out(i) for i in range(fn.n_out())], {"cse": True})


#: functions the driver calls with (..., sin ψ, cos ψ) appended (see :func:`_substitute_trig`)
_TRIG_INPUTS = ("mbx_rhs", "mbx_jac", "mbx_gaps", "mbx_gapacc", "mbx_hold", "mbx_hjac",
                "mbx_lcp", "mbx_newton", "mbx_newjac")
#: functions of :func:`functions` kept for the tests only (the driver does not call them)
_NOT_COMPILED = ("mbx_impact", "mbx_salt", "mbx_stick")


@functools.lru_cache(maxsize=1)
def compiled_functions() -> dict[str, ca.Function]:
    """What is code-generated: :func:`functions`, the driver's ones with trig inputs."""
    out = {}
    for name, fn in functions().items():
        base = name.rstrip("0123456789")
        if base in _NOT_COMPILED:
            continue
        out[name] = _substitute_trig(fn) if base in _TRIG_INPUTS else fn
    return out


#: the hand-written driver, in the order it is appended to the generated code
DRIVER_FILES = ("solver.c", "contact.c")


def _driver_source() -> str:
    here = Path(__file__).parent
    return "".join(f"\n/* ---- driver: engines/reference/{name} ---- */\n" + (here / name).read_text()
                   for name in DRIVER_FILES)


@functools.lru_cache(maxsize=1)
def generate_source() -> str:
    """The complete C source: generated functions, work-size defines, the driver."""
    fns = compiled_functions()
    gen = ca.CodeGenerator("mbx_gen", {"with_header": False, "casadi_real": "double",
                                       "casadi_int": "long long"})
    for fn in fns.values():
        gen.add(fn)
    sz_w = max(int(fn.sz_w()) for fn in fns.values())
    sz_iw = max(int(fn.sz_iw()) for fn in fns.values())
    codes = ", ".join(f"{name} = {code}" for name, code in return_codes().items())
    head = (f"/* mbxval reference engine: generated by mbxval.engines.reference.compiled (CasADi "
            f"{ca.__version__}); do not edit */\n"
            f"#define MBX_ABI {_ABI}\n#define MBX_SZ_W {sz_w + 1}\n#define MBX_SZ_IW {sz_iw + 1}\n"
            f"#define MBX_NP {NP}\n#define MBX_E_INDEX {_E_INDEX}\n#define MBX_Q_INDEX {_Q_INDEX}\n"
            f"#define MBX_W_INDEX {_W_INDEX}\n"
            "/* return codes of mbx_integrate: mbxval.reference.results.Status, compiled.DriverCode */\n"
            f"enum {{ {codes} }};\n")
    code = gen.dump()
    # The driver always passes every input, so the generated null checks on
    # inputs ("arg[0]? arg[0][3] : 0") are dropped: straight-line code lets the
    # compiler pair sin/cos of one angle into a single sincos call.
    code = re.sub(r"arg\[(\d+)\]\? (arg\[\1\]\[\d+\]) : 0", r"\2", code)
    return head + code + _driver_source()


def _cflags(build: str = "default") -> tuple[str, ...]:
    """The compiler flags of ``build`` (one of :data:`BUILDS`)."""
    if build not in BUILDS:
        raise ValueError(f"build: expected one of {', '.join(BUILDS)}, got {build!r}")
    if build != "default":
        return PORTABLE_CFLAGS if build == "portable" else CONTRACTED_CFLAGS
    env = os.environ.get("MBXVAL_CFLAGS")
    return tuple(env.split()) if env else CFLAGS


def _cpu_fingerprint() -> str:
    """Identifies the instruction set -march=native compiles for (part of the cache key)."""
    info = platform.machine() + " " + platform.processor()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith(("flags", "model name", "Features", "CPU part")):
                    info += line
                if line.strip() == "":
                    break
    except OSError:
        pass
    return info


def build_library(build: str = "default", *, force: bool = False, verbose: bool = False) -> Path:
    """Generate, compile (if not cached) and return the path of the shared library.

    Flags: :data:`CFLAGS` (``-O3 -march=native ...``; override with the
    environment variable MBXVAL_CFLAGS), or :data:`PORTABLE_CFLAGS` for ``build="portable"``.  The cache key hashes the generated
    source, the compiler, the flags and the CPU (because of -march=native).
    The library is written to a temporary name and moved into place with
    ``os.replace``, so concurrent builds are harmless.
    """
    src = generate_source()
    cc = find_compiler()
    flags = _cflags(build)
    key = hashlib.sha256("\0".join([src, cc, " ".join(flags), _cpu_fingerprint()]).encode()
                         ).hexdigest()[:20]
    d = cache_dir()
    lib = d / f"mbx_reference_{key}.so"
    if lib.exists() and not force:
        return lib
    d.mkdir(parents=True, exist_ok=True)
    if verbose:
        print(f"mbxval: compiling the reference engine into {lib} ...", file=sys.stderr)
    with tempfile.TemporaryDirectory(dir=d, prefix=".build-") as tmp:
        c_path = Path(tmp) / f"mbx_reference_{key}.c"
        c_path.write_text(src)
        out = Path(tmp) / lib.name
        attempts = [list(flags)]
        if "-march=native" in flags:  # a compiler that does not know it
            attempts.append([f for f in flags if f != "-march=native"])
        for fl in attempts:
            cmd = cc.split() + fl + ["-o", str(out), str(c_path), "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode == 0:
                break
        else:
            raise EngineError("reference engine: compiling the generated C failed "
                              f"({cmd[0]} exit {proc.returncode}): " + proc.stderr.strip()[-2000:])
        os.replace(out, lib)  # atomic: concurrent builders race harmlessly
        try:
            os.replace(c_path, d / c_path.name)  # kept for inspection
        except OSError:
            pass
    return lib


# ----------------------------------------------------------------- ctypes --

class MbxOptions(ctypes.Structure):
    """Mirror of ``mbx_options`` in solver.c."""

    _fields_ = [("integrator", ctypes.c_int), ("variational", ctypes.c_int),
                ("persistent_contact", ctypes.c_int), ("max_events_per_step", ctypes.c_int),
                ("h", ctypes.c_double), ("hmax", ctypes.c_double), ("rtol", ctypes.c_double),
                ("atol", ctypes.c_double), ("event_tol", ctypes.c_double),
                ("v_stick", ctypes.c_double), ("gap_tol", ctypes.c_double),
                ("max_rattle", ctypes.c_longlong), ("pause_evals", ctypes.c_longlong)]


class MbxState(ctypes.Structure):
    """Mirror of ``mbx_state`` in solver.c (the driver's resumable state)."""

    _fields_ = [("t", ctypes.c_double), ("z", ctypes.c_double * NZ), ("h_next", ctypes.c_double),
                ("min_gap", ctypes.c_double), ("status_t", ctypes.c_double),
                ("window_end", ctypes.c_double),
                ("steps", ctypes.c_longlong), ("segments", ctypes.c_longlong),
                ("rejected", ctypes.c_longlong), ("rhs_evals", ctypes.c_longlong),
                ("impacts", ctypes.c_longlong), ("contact_phases", ctypes.c_longlong),
                ("root_evals", ctypes.c_longlong), ("simultaneous", ctypes.c_longlong),
                ("contact", ctypes.c_int), ("held_max", ctypes.c_int), ("entered", ctypes.c_int),
                ("collapsed_max", ctypes.c_int), ("just", ctypes.c_int),
                ("status_constraint", ctypes.c_int), ("chain", ctypes.c_int),
                ("status_reason", ctypes.c_int), ("run_gap", ctypes.c_int),
                ("run_count", ctypes.c_longlong), ("run_t", ctypes.c_double),
                ("run_dt", ctypes.c_double), ("run_v", ctypes.c_double),
                ("resume", ctypes.c_int), ("fsal", ctypes.c_int), ("grid_k", ctypes.c_longlong),
                ("anchor", ctypes.c_double), ("k_fsal", ctypes.c_double * NZ)]


class Why(enum.IntEnum):
    """``status_reason`` of the driver with MBX_IMPACT_ACCUMULATION / MBX_ENGINE_FAILURE."""

    NONE = 0
    #: a run of max_rattle shrinking impacts on one constraint
    RATTLE = 1
    #: a point must rest on the wall and persistent_contact is off
    NO_CONTACT = 2
    #: a point can neither rebound (unresolvable flight) nor rest (not pressed into the wall)
    STUCK = 3
    #: no active set meets the impact rule (round-off beyond rest_tol)
    NO_ACTIVE_SET = 4


_dp = ctypes.POINTER(ctypes.c_double)
_ip = ctypes.POINTER(ctypes.c_int)


@functools.lru_cache(maxsize=len(BUILDS))
def library(build: str = "default") -> ctypes.CDLL:
    """The loaded shared library of ``build`` (:data:`BUILDS`; built on first use), with argument
    types set."""
    lib = ctypes.CDLL(str(build_library(build, verbose=True)))
    if lib.mbx_abi() != _ABI:
        raise EngineError("reference engine: stale compiled library (ABI mismatch); "
                          f"delete {cache_dir()}")
    lib.mbx_integrate.restype = ctypes.c_int
    lib.mbx_integrate.argtypes = [_dp, ctypes.POINTER(MbxOptions), ctypes.POINTER(MbxState),
                                  ctypes.c_double, _dp, ctypes.c_int, _dp, _dp, _ip, _dp,
                                  ctypes.c_int, _ip]
    lib.mbx_forces.restype = None
    lib.mbx_forces.argtypes = [_dp, ctypes.c_int, ctypes.c_double, _dp, _dp]
    lib.mbx_bench_rk4.restype = None
    lib.mbx_bench_rk4.argtypes = [_dp, _dp, ctypes.c_double, ctypes.c_double, ctypes.c_longlong,
                                  ctypes.c_int]
    lib.mbx_sincos3.restype = None
    lib.mbx_sincos3.argtypes = [_dp, _dp]
    lib.mbx_dopri_tableau.restype = None
    lib.mbx_dopri_tableau.argtypes = [_dp, _dp, _dp, _dp]
    return lib


def sincos3(x) -> np.ndarray:
    """The driver's sin/cos of three angles: x (3,) -> (sin x (3), cos x (3)) stacked, shape (6,)."""
    x = np.ascontiguousarray(x, dtype=float)
    out = np.zeros(6)
    library().mbx_sincos3(x.ctypes.data_as(_dp), out.ctypes.data_as(_dp))
    return out


def dopri_tableau() -> dict[str, np.ndarray]:
    """The Dormand-Prince 5(4) tableau compiled into the driver: A (7, 7), B (7,), C (7,), E (7,)."""
    A, B, C, E = np.zeros(49), np.zeros(7), np.zeros(7), np.zeros(7)
    library().mbx_dopri_tableau(*(a.ctypes.data_as(_dp) for a in (A, B, C, E)))
    return {"A": A.reshape(7, 7), "B": B, "C": C, "E": E}


def forces(p, mask: int, t: float, x) -> np.ndarray:
    """The driver's normal forces Λ (3,) with the held set ``mask`` at (t, x) (mbx_lcp{mask})."""
    p = np.ascontiguousarray(p, dtype=float)
    x = np.ascontiguousarray(x, dtype=float)
    out = np.zeros(3)
    library().mbx_forces(p.ctypes.data_as(_dp), int(mask), float(t), x.ctypes.data_as(_dp),
                         out.ctypes.data_as(_dp))
    return out
