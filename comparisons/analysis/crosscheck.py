"""Cross-check the hand-derived reference model against Pinocchio, the Lagrangian chain and Exudyn.

The same chain is built in Pinocchio from the physical parameters (three
revolute joints about z, spatial inertias, gravity -g e_y, frames at O2, O3,
O4) and compared with the reference model (Eq. 2-8, 36) at random states
(ψ uniform in (-π, π), dψ/dt ~ N(0, 2²), t uniform over a forcing period) in
absolute angles after the relative -> absolute map θ = T ψ
(θ1 = ψ1, θ2 = ψ2 - ψ1, θ3 = ψ3 - ψ2; dθ = T dψ, M_abs = Tᵀ M_rel T,
generalised forces Q_abs = Tᵀ Q_rel) and in the scales of Eq. 12-17:

* CRBA mass matrix            Tᵀ M T           = B1 M_nd            (Eq. 4)
* velocity terms              Tᵀ (RNEA(q, v, 0) - g(q)) = B1 B_nd ψ'²   (Eq. 5)
* generalised gravity         Tᵀ g(q)          = M1 D_nd            (Eq. 7)
* ABA forward dynamics        T⁻¹ θ''/α1²      = ψ̈ of Eq. 2 (dampers, forcing as joint torques)
* ABA derivatives             T⁻¹ ∂θ''/∂(θ, θ') T (1/α1², 1/α1) = ∂ψ̈/∂(ψ, ψ̇) (Eq. 27)
* frame positions, Jacobians  (x, y)(O_{i+1}) / l1, J (LOCAL_WORLD_ALIGNED) T / l1
* gaps                         (y + h)/l1 = h_i, y rows of J T / l1 = ∇h_i (Eq. 36, 34)
* gap rates                    v_y / (α1 l1) = ḣ_i
* contact impulse             ``impulseDynamics`` = generalised Newton rule (Eq. 20-23)

for the paper's identical rods and two chains of unequal rods.  The generic
n-rod Lagrangian check (:func:`mbxval.reference.chain.crosscheck_checks`) and
the Exudyn checks (:func:`mbxval.engines.exudyn_engines.crosscheck_checks`)
are run too.  Each check reports max over states of ‖err‖ and of
‖err‖ / max(‖ref‖, tiny); it passes if the relative error is within its
tolerance.  Exit status 1 if any check fails.
"""
from __future__ import annotations

import importlib
import inspect
import math
import time

import numpy as np

__all__ = ["run_crosscheck", "pinocchio_checks", "parameter_sets", "TOLERANCES", "format_table"]

#: relative tolerance per Pinocchio check (measured worst cases are 1e-15 .. 1e-13)
TOLERANCES = {
    "mass matrix": 1e-12,
    "velocity terms": 1e-12,
    "gravity": 1e-12,
    "forward dynamics": 1e-12,
    "dynamics derivatives": 1e-12,
    "positions": 1e-12,
    "point jacobians": 1e-12,
    "gaps": 1e-12,
    "gap gradients": 1e-12,
    "gap rates": 1e-12,
    "impact": 1e-12,
}

_LABELS = {
    "mass matrix": "CRBA mass matrix vs B1 M (Eq. 4)",
    "velocity terms": "RNEA(q, v, 0) - g vs B1 B psi'^2 (Eq. 5)",
    "gravity": "generalized gravity vs M1 D (Eq. 7)",
    "forward dynamics": "ABA forward dynamics vs Eq. 2",
    "dynamics derivatives": "ABA derivatives vs Jacobian (Eq. 27)",
    "positions": "frame positions O2, O3, O4",
    "point jacobians": "frame Jacobians (LWA x, y rows) of O2, O3, O4",
    "gaps": "gaps from frame placements vs h (Eq. 36)",
    "gap gradients": "frame Jacobian y rows vs grad h (Eq. 34)",
    "gap rates": "frame velocities vs dh/dt",
    "impact": "impulseDynamics vs generalized Newton rule (Eq. 20-23)",
}

_TINY = 1e-300


def parameter_sets() -> list[tuple[str, str, object]]:
    """(set name, rods kind, PhysicalParams) of the chains the Pinocchio checks run on.

    * ``paper``: the identical rods of Section 5, realized from Eq. 39;
    * ``unequal-rods``: the built-in physical scenario;
    * ``lopsided``: a chain made up to differ from both in every ratio (heavy short
      rod 1 with its centre of mass far out, a light long rod 2 with a tiny offset,
      a stiff rod 3), Mars gravity, e = 0.6.
    """
    from mbxval.reference import PhysicalParams, load_scenario, paper_parameters, realize
    lopsided = PhysicalParams(
        mass=(3.0, 0.35, 1.7), length=(0.55, 1.6, 0.9), com=(0.48, 0.12, 0.63),
        inertia=(0.41, 0.0072, 0.205), gravity=3.71, joint_damping=(0.4, 0.015, 0.09),
        forcing_amplitude=6.5, forcing_frequency=2.3, wall_depth=1.7, restitution=0.6)
    return [("paper", "identical", realize(paper_parameters())),
            ("unequal-rods", "unequal", load_scenario("unequal-rods").physical),
            ("lopsided", "unequal", lopsided)]


def _check(name, errs, refs, tol, states, rods, set_name):
    errs = np.asarray(errs, float)
    rel = errs / np.maximum(np.asarray(refs, float), _TINY)
    worst = int(np.argmax(rel)) if rel.size else 0
    max_rel = float(rel.max()) if rel.size else math.nan
    return {"name": name, "max_abs_error": float(errs.max()) if errs.size else math.nan,
            "max_rel_error": max_rel, "tolerance": float(tol),
            "passed": bool(rel.size and max_rel <= tol), "states": int(states), "rods": rods,
            "set": set_name, "worst_state": worst}


def pinocchio_checks(physical, set_name: str, rods: str, rng: np.random.Generator,
                     n_states: int = 200, *, build_from=None) -> list[dict]:
    """The Pinocchio checks of one chain: reference from ``physical``, Pinocchio from
    ``build_from`` (default the same parameters; a different set must fail)."""
    from mbxval.engines.pinocchio.engine import T_ABS, T_REL, PinocchioChain
    from mbxval.reference import model, scaling, to_nondim

    ph = physical
    nd = to_nondim(ph)
    if not nd.has_wall:
        ph = ph.replace(wall_depth=10.0 * sum(ph.length))
        nd = to_nondim(ph)
    p = nd.vector()
    sc = scaling(ph)
    B1, M1, a1, l1 = sc.B1, sc.M1, sc.alpha1, sc.l1
    chain = PinocchioChain(build_from if build_from is not None else ph)
    mdl = model()
    T, Ti = T_REL, T_ABS
    period = 2.0 * math.pi / nd.omega1 if nd.omega1 else 2.0 * math.pi
    acc = {k: ([], []) for k in TOLERANCES}

    def add(key, got, ref):
        acc[key][0].append(float(np.linalg.norm(np.asarray(got) - np.asarray(ref))))
        acc[key][1].append(float(np.linalg.norm(ref)))

    for _ in range(n_states):
        psi = rng.uniform(-math.pi, math.pi, 3)
        dpsi = rng.normal(0.0, 2.0, 3)            # non-dimensional dψ/dt
        t = rng.uniform(0.0, period)
        x = np.r_[psi, dpsi]
        w = a1 * dpsi                              # physical dψ/dτ
        q, v, tau = T @ psi, T @ w, t / a1
        Mn, Bn, _Cn, Dn, _F = (np.array(z) for z in mdl.terms(x, t, p))
        add("mass matrix", T.T @ chain.mass_matrix(q) @ T, B1 * Mn)
        add("velocity terms", T.T @ chain.velocity_terms(q, v), B1 * (Bn @ w**2))
        add("gravity", T.T @ chain.gravity_torque(q), M1 * Dn.ravel())
        f_ref = np.array(mdl.rhs(x, t, p)).ravel()
        add("forward dynamics", Ti @ chain.acceleration(tau, q, v) / a1**2, f_ref[3:])
        A_ref = np.array(mdl.jacobian(x, t, p))[3:, :]
        dq, dv = chain.acceleration_derivatives(tau, q, v)
        A_pin = np.hstack((Ti @ dq @ T / a1**2, Ti @ dv @ T / a1))
        add("dynamics derivatives", A_pin, A_ref)
        pts_ref, pjac_ref = (np.array(z) for z in mdl.points(x, p))
        pos, jac, vel = chain.kinematics(q, v)
        add("positions", pos[:, :2].ravel() / l1, pts_ref.ravel())
        add("point jacobians", np.vstack([jac[i, :2, :] @ T for i in range(3)]) / l1, pjac_ref)
        h_ref, hdot_ref, grad_ref = (np.array(z) for z in mdl.gaps(x, p))
        add("gaps", (pos[:, 1] + ph.wall_depth) / l1, h_ref.ravel())
        add("gap gradients", jac[:, 1, :] @ T / l1, grad_ref)
        add("gap rates", vel[:, 1] / (a1 * l1), hdot_ref.ravel())
        i = int(rng.integers(3))
        x_plus = np.array(mdl.impact[i](x, p)[0]).ravel()
        v_plus, _ = chain.impulse(q, v, [i], nd.e)
        add("impact", Ti @ v_plus / a1, x_plus[3:])
    return [_check(f"pinocchio: {_LABELS[k]} [{set_name}]", e, r, TOLERANCES[k], n_states, rods,
                   set_name) for k, (e, r) in acc.items()]


def _external(module: str, label: str, rng, n_states, notes: list) -> list[dict]:
    """``module.crosscheck_checks(rng, n_states)``; a module not written yet is a note,
    any other failure a failed check."""
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name == module:
            notes.append(f"{label}: skipped ({module} does not exist yet)")
            return []
        return [_unavailable(label, f"{type(exc).__name__}: {exc}")]
    except Exception as exc:  # a broken module or a library that fails to load
        return [_unavailable(label, f"{type(exc).__name__}: {exc}")]
    fn = getattr(mod, "crosscheck_checks", None)
    if fn is None:
        return [_unavailable(label, f"{module} has no crosscheck_checks")]
    try:
        params = inspect.signature(fn).parameters
        kwargs = {"n_states": n_states} if "n_states" in params else {}
        checks = list(fn(rng, **kwargs)) if kwargs else list(fn(rng, n_states))
    except Exception as exc:
        return [_unavailable(label, f"{type(exc).__name__}: {exc}")]
    return checks


def _unavailable(label, why):
    return {"name": f"{label}: unavailable ({why})", "max_abs_error": math.nan,
            "max_rel_error": math.nan, "tolerance": 0.0, "passed": False, "states": 0,
            "rods": "identical"}


def run_crosscheck(n_states: int = 200, seed: int = 0, *, progress=None) -> dict:
    """All checks; ``{"checks": [...], "passed": bool, "notes": [...], "seed", "wall_time"}``.

    ``progress``: a callable taking a one-line message (e.g. printing to stderr).
    """
    if isinstance(n_states, bool) or not isinstance(n_states, (int, np.integer)) or n_states < 1:
        raise ValueError(f"crosscheck: states must be a positive integer, got {n_states!r}")
    say = progress or (lambda msg: None)
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    checks, notes = [], []
    try:
        sets = parameter_sets()
        importlib.import_module("pinocchio")  # fails clearly without the library
    except Exception as exc:
        checks.append(_unavailable("pinocchio", f"{type(exc).__name__}: {exc}"))
        sets = []
    for set_name, rods, ph in sets:
        say(f"crosscheck: pinocchio on {set_name} ({n_states} states)")
        checks += pinocchio_checks(ph, set_name, rods, rng, n_states)
    say("crosscheck: symbolic vs Lagrangian chain")
    checks += _external("mbxval.reference.chain", "lagrangian", rng, n_states, notes)
    say("crosscheck: exudyn")
    checks += _external("mbxval.engines.exudyn.engines", "exudyn", rng, n_states, notes)
    return {"checks": checks, "passed": bool(checks) and all(c["passed"] for c in checks),
            "notes": notes, "seed": seed, "wall_time": time.perf_counter() - start}


def format_table(result: dict) -> str:
    """The checks as a text table, worst case per check, and the verdict."""
    rows = [f"{'check':<80} {'rods':<9} {'states':>6} {'max abs':>9} {'max rel':>9} "
            f"{'tol':>7}  ok"]
    for c in result["checks"]:
        rows.append(f"{c['name'][:80]:<80} {c['rods']:<9} {c['states']:>6} "
                    f"{c['max_abs_error']:>9.2e} {c['max_rel_error']:>9.2e} "
                    f"{c['tolerance']:>7.0e}  {'PASS' if c['passed'] else 'FAIL'}")
    rows += [f"note: {n}" for n in result.get("notes", [])]
    n_fail = sum(not c["passed"] for c in result["checks"])
    rows.append(f"{len(result['checks'])} checks, {n_fail} failed: "
                f"{'PASSED' if result['passed'] else 'FAILED'}")
    return "\n".join(rows)
