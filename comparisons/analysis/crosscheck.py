"""Cross-check the hand-derived reference model against the engines' own models.

Every engine family offers model probes (:class:`~mbxval.engines.protocol.ModelProbe`,
of :func:`mbxval.engines.probe_families`): its model built from physical parameters with
its own API, evaluated at a state and mapped to the reference's non-dimensional
absolute-angle terms (:data:`~mbxval.engines.protocol.PROBE_QUANTITIES`).  This module adds
one probe of its own, the generic n-rod Lagrangian derivation of
:mod:`mbxval.reference.chain` (:class:`LagrangianProbe`), and compares every probe's
quantities with the reference model (:func:`mbxval.reference.model.model`, Eq. 2-8, 20-23,
27, 34, 36) -- computed here and only here -- for each parameter set of
:func:`parameter_sets` (the paper's identical rods, two chains of unequal rods) at random
states: ψ uniform in (-π, π), dψ/dt ~ N(0, 2²), t uniform over a forcing period, the
impact's constraint uniform in {1, 2, 3}.

Each (probe, quantity, set) is one :class:`CheckRecord`: max over states of ‖err‖ and of
‖err‖ / max(‖ref‖, tiny) (Frobenius norms, per state; the worst state's index); it passes
if the relative error is within :func:`tolerance` (:data:`DEFAULT_TOLERANCE` unless the probe declares its own).  A
family whose probes cannot be built (library missing, a probe raising) gives a failed
"unavailable" record; a registered probe module that does not exist yet gives a note.
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mbxval.reference import clock

__all__ = ["run_crosscheck", "check_probe", "parameter_sets", "random_states", "reference_values",
           "probe_families", "LagrangianProbe", "lagrangian_probes", "CheckRecord", "DEFAULT_TOLERANCE",
           "tolerance", "REFERENCES", "format_table"]

#: relative tolerance of a check unless its probe declares another for the quantity (a
#: probe's ``tolerances``: {quantity: relative tolerance}, with its reason, in the engine's
#: package).  Every quantity is a short, well-conditioned computation in each model, so they
#: agree to round-off: measured worst cases 2e-16 .. 1e-13 (`mbxval crosscheck --seed 0..3`,
#: 200 states per set), a bound of 1e-12 is ~4500 ulp of a unit-sized quantity.
DEFAULT_TOLERANCE = 1e-12

#: quantity -> (what it is, the reference's name for it): the words of a check's name
REFERENCES = {
    "mass_matrix": ("mass matrix", "M (Eq. 4)"),
    "velocity_terms": ("velocity terms", "B ψ̇² (Eq. 5)"),
    "gravity": ("gravity", "D (Eq. 7)"),
    "bias_forces": ("bias forces", "B ψ̇² + D (Eq. 5, 7)"),
    "generalized_forces": ("generalized forces", "F - B ψ̇² - C ψ̇ - D (Eq. 2-8)"),
    "accelerations": ("accelerations", "ψ̈ of Eq. 2"),
    "acceleration_jacobian": ("acceleration Jacobian", "∂ψ̈/∂(ψ, ψ̇) (Eq. 27)"),
    "points": ("points O2, O3, O4", "the chain's geometry (Eq. 36)"),
    "point_jacobians": ("point Jacobians", "∂(x, y)/∂ψ"),
    "gaps": ("gaps", "h (Eq. 36)"),
    "gap_gradients": ("gap gradients", "∇h (Eq. 34)"),
    "gap_rates": ("gap rates", "dh/dt"),
    "impact": ("impact", "generalized Newton rule (Eq. 20-23)"),
}

_TINY = 1e-300


def tolerance(probe, quantity: str) -> float:
    """The relative tolerance of ``probe``'s ``quantity``: what the probe declares for it, else
    :data:`DEFAULT_TOLERANCE`."""
    return float(getattr(probe, "tolerances", {}).get(quantity, DEFAULT_TOLERANCE))


@dataclass(frozen=True)
class CheckRecord:
    """One check: a probe's quantity against the reference model on one parameter set.

    engine: the engine family (a key of :func:`mbxval.engines.probe_families`, or 'lagrangian');
    quantity: a key of PROBE_QUANTITIES ('' for an unavailable family); set, rods: the
    parameter set and its kind ('identical' or 'unequal'); worst_state: index of the
    state with the largest relative error.
    """

    name: str
    engine: str
    quantity: str
    max_abs_error: float
    max_rel_error: float
    tolerance: float
    passed: bool
    states: int
    rods: str
    set: str
    worst_state: int

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def unavailable(cls, label: str, engine: str, why: str, *, quantity: str = "", set_name: str = "",
                    rods: str = "identical") -> CheckRecord:
        """A failed record for a probe (or a whole family) that could not be evaluated."""
        return cls(name=f"{label}: unavailable ({why})", engine=engine, quantity=quantity,
                   max_abs_error=math.nan, max_rel_error=math.nan, tolerance=0.0, passed=False,
                   states=0, rods=rods, set=set_name, worst_state=0)


# ------------------------------------------------------------------------- parameter sets --

def parameter_sets() -> list[tuple[str, str, object]]:
    """(set name, rods kind, PhysicalParams) of the chains every probe runs on.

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


def _with_wall(ph):
    """``ph`` with a wall (10 chain lengths down if it has none), so gaps and impacts exist."""
    return ph if math.isfinite(ph.wall_depth) else ph.replace(wall_depth=10.0 * sum(ph.length))


def random_states(rng: np.random.Generator, n: int, period: float):
    """n random states: x (n, 6), t (n,), constraint (n,) (see the module docstring)."""
    x = np.hstack((rng.uniform(-math.pi, math.pi, (n, 3)), rng.normal(0.0, 2.0, (n, 3))))
    t = rng.uniform(0.0, period, n)
    constraint = rng.integers(1, 4, n)
    return x, t, constraint


# ---------------------------------------------------------------------- reference values --

def reference_values(physical, states) -> list[dict]:
    """Every quantity of PROBE_QUANTITIES from the reference model (shapes there), one dict
    per state of ``states`` = (x (n, 6), t (n,), constraint (n,))."""
    from mbxval.reference import model, to_nondim
    md, p = model(), to_nondim(physical).vector()
    return [_reference(md, p, np.asarray(x, float), float(t), int(c)) for x, t, c in zip(*states)]


def _reference(md, p, x, t, constraint) -> dict:
    dpsi = x[3:]
    M, B, C, D, F = (np.array(a) for a in md.terms(x, t, p))
    D, F = D.ravel(), F.ravel()
    vel = B @ dpsi**2
    points, pjac = (np.array(a) for a in md.points(x, p))
    h, hdot, grad = (np.array(a) for a in md.gaps(x, p))
    return {
        "mass_matrix": M,
        "velocity_terms": vel,
        "gravity": D,
        "bias_forces": vel + D,
        "generalized_forces": F - vel - C @ dpsi - D,
        "accelerations": np.array(md.rhs(x, t, p)).ravel()[3:],
        "acceleration_jacobian": np.array(md.jacobian(x, t, p))[3:, :],
        "points": points.reshape(3, 2),
        "point_jacobians": pjac.reshape(3, 2, 3),
        "gaps": h.ravel(),
        "gap_gradients": grad,
        "gap_rates": hdot.ravel(),
        "impact": np.array(md.impact[constraint - 1](x, p)[0]).ravel()[3:],
    }


# ------------------------------------------------------------------ the Lagrangian probe --

class LagrangianProbe:
    """The generic n-rod Lagrangian chain (:func:`mbxval.reference.chain.chain_from_physical`,
    n = 3) in the reference's terms: its M, h, ∂V/∂ψ, ∂R/∂ψ̇ and ψ̈ are physical (rates
    w = dψ/dτ = α1 ψ̇), so M / B1 (Eq. 4), h / M1 (B ψ̇², Eq. 5; α1² = M1 / B1), ∂V/∂ψ / M1
    (D, Eq. 7), (Q - h - ∂R/∂ψ̇ - ∂V/∂ψ) / M1 with Q = (q̄1 cos ω̄1 τ, 0, 0) the forcing
    torque on joint 1 (Eq. 2-8, the dampers of Eq. 6, 10) and ψ̈_τ / α1² (Eq. 2)."""

    label = "lagrangian"
    quantities = ("mass_matrix", "velocity_terms", "gravity", "generalized_forces", "accelerations")
    methods = {"mass_matrix": "∂²T/∂ψ̇²", "velocity_terms": "Lagrange's h", "gravity": "∂V/∂ψ",
               "generalized_forces": "Q - h - ∂R/∂ψ̇ - ∂V/∂ψ", "accelerations": "M⁻¹ (Q - ...)"}

    def __init__(self, physical):
        from mbxval.reference.chain import chain_from_physical
        from mbxval.reference.params import scaling
        ph = physical
        self.chain = chain_from_physical(ph.mass, ph.length, ph.com, ph.inertia, ph.gravity,
                                         ph.joint_damping)
        self.scaling = scaling(ph)
        self.amplitude, self.frequency = ph.forcing_amplitude, ph.forcing_frequency

    def evaluate(self, quantity: str, x, t: float, constraint: int = 1) -> np.ndarray:
        ch, sc = self.chain, self.scaling
        x = np.asarray(x, float)
        psi, w, tau = x[:3], sc.alpha1 * x[3:], float(t) / sc.alpha1
        torque = np.array([self.amplitude * math.cos(self.frequency * tau), 0.0, 0.0])
        if quantity == "mass_matrix":
            return np.array(ch.mass_matrix(psi)) / sc.B1
        if quantity == "velocity_terms":
            return np.array(ch.velocity_terms(psi, w)).ravel() / sc.M1
        if quantity == "gravity":
            return np.array(ch.gravity(psi)).ravel() / sc.M1
        if quantity == "generalized_forces":
            rest = (np.array(ch.velocity_terms(psi, w)) + np.array(ch.damping(w))
                    + np.array(ch.gravity(psi))).ravel()
            return (torque - rest) / sc.M1
        if quantity == "accelerations":
            return np.array(ch.forward(psi, w, torque)).ravel() / sc.alpha1**2
        raise ValueError(f"lagrangian probe: quantity {quantity!r}: not offered "
                         f"(offered: {', '.join(self.quantities)})")


def lagrangian_probes(physical) -> list[LagrangianProbe]:
    return [LagrangianProbe(physical)]


def probe_families() -> dict[str, Callable]:
    """family -> probes(physical): the Lagrangian chain and every engine family of
    :func:`mbxval.engines.probe_families`."""
    from mbxval.engines import probe_families
    out: dict[str, Callable] = {f: cls.model_probes for f, cls in probe_families().items()}
    out["lagrangian"] = lagrangian_probes
    return out


# ------------------------------------------------------------------------------- checking --

def _name(probe, quantity: str, set_name: str) -> str:
    noun, ref = REFERENCES[quantity]
    method = getattr(probe, "methods", {}).get(quantity)
    return f"{probe.label}: {noun}{f' ({method})' if method else ''} vs {ref} [{set_name}]"


def check_probe(probe, physical, set_name: str, rods: str, states, *, engine: str,
                references: list | None = None) -> list[CheckRecord]:
    """One record per quantity of ``probe`` against the reference model of ``physical``.

    states: (x (n, 6), t (n,), constraint (n,)) (:func:`random_states`); references: the
    :func:`reference_values` of those states, if already computed.  A quantity whose
    evaluation raises is an unavailable (failed) record.
    """
    xs, ts, cs = states
    if references is None:
        references = reference_values(physical, states)
    out = []
    for quantity in probe.quantities:
        name = _name(probe, quantity, set_name)
        errs, refs = [], []
        try:
            for x, t, c, ref in zip(xs, ts, cs, references):
                got = np.asarray(probe.evaluate(quantity, x, float(t), int(c)), float)
                want = ref[quantity]
                if got.shape != want.shape:
                    raise ValueError(f"shape {got.shape}, expected {want.shape}")
                errs.append(float(np.linalg.norm(got - want)))
                refs.append(float(np.linalg.norm(want)))
        except Exception as exc:  # a probe failing is a failed check, not a crash
            out.append(CheckRecord.unavailable(name, engine, f"{type(exc).__name__}: {exc}",
                                               quantity=quantity, set_name=set_name, rods=rods))
            continue
        errs_a = np.asarray(errs)
        rel = errs_a / np.maximum(np.asarray(refs), _TINY)
        tol = tolerance(probe, quantity)
        max_rel = float(rel.max()) if rel.size else math.nan
        out.append(CheckRecord(name=name, engine=engine, quantity=quantity,
                               max_abs_error=float(errs_a.max()) if errs_a.size else math.nan,
                               max_rel_error=max_rel, tolerance=tol,
                               passed=bool(rel.size) and max_rel <= tol, states=len(errs),
                               rods=rods, set=set_name, worst_state=int(np.argmax(rel)) if rel.size else 0))
    return out


def _family_probes(family: str, make: Callable, physical, notes: list):
    """(probes, why, missing): the family's probes of ``physical``, or why they cannot be
    built (missing: an ImportError, the same on every set).  A family whose library lives
    outside this Python and is not installed (an ImportError named after the family, e.g.
    Siconos under the system Python) adds a note and gives no probes."""
    try:
        return list(make(physical)), None, False
    except ImportError as exc:  # ModuleNotFoundError included: the library is not installed
        if getattr(exc, "name", None) == family:  # a library outside this Python, not installed
            notes.append(f"{family}: skipped ({exc})")
            return [], None, True
        return None, f"{type(exc).__name__}: {exc}", True
    except Exception as exc:  # a broken library, a probe failing to build
        return None, f"{type(exc).__name__}: {exc}", False


def run_crosscheck(n_states: int = 200, seed: int = 0, *, progress=None) -> dict:
    """All checks: ``{"checks": [record dicts], "passed", "notes", "seed", "wall_time"}``.

    ``progress``: a callable taking a one-line message (e.g. printing to stderr).
    """
    if isinstance(n_states, bool) or not isinstance(n_states, (int, np.integer)) or n_states < 1:
        raise ValueError(f"crosscheck: states must be a positive integer, got {n_states!r}")
    from mbxval.reference import to_nondim
    say = progress or (lambda msg: None)
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    sets = []
    for set_name, rods, ph in parameter_sets():
        clock.check("in the crosscheck's reference values")
        ph = _with_wall(ph)
        omega = to_nondim(ph).omega1
        states = random_states(rng, int(n_states), 2.0 * math.pi / omega if omega else 2.0 * math.pi)
        sets.append((set_name, rods, ph, states, reference_values(ph, states)))
    records: list[CheckRecord] = []
    notes: list[str] = []
    for family, make in probe_families().items():
        for set_name, rods, ph, states, refs in sets:
            say(f"crosscheck: {family} on {set_name} ({n_states} states)")
            probes, why, missing = _family_probes(family, make, ph, notes)
            if why is not None:
                label = family if missing else f"{family} [{set_name}]"
                records.append(CheckRecord.unavailable(label, family, why, set_name=set_name, rods=rods))
            if missing:
                break  # the same on every set
            for probe in probes or ():
                clock.check(f"in the crosscheck of {family} on {set_name}")
                records += check_probe(probe, ph, set_name, rods, states, engine=family, references=refs)
    return {"checks": [r.to_dict() for r in records],
            "passed": bool(records) and all(r.passed for r in records),
            "notes": notes, "seed": seed, "wall_time": time.perf_counter() - start}


def format_table(result: dict) -> str:
    """The checks as a text table, worst case per check, and the verdict."""
    checks = result["checks"]
    width = max([len("check")] + [len(c["name"]) for c in checks])
    rows = [f"{'check':<{width}} {'rods':<9} {'states':>6} {'max abs':>9} {'max rel':>9} {'tol':>7}  ok"]
    for c in checks:
        rows.append(f"{c['name']:<{width}} {c['rods']:<9} {c['states']:>6} "
                    f"{c['max_abs_error']:>9.2e} {c['max_rel_error']:>9.2e} "
                    f"{c['tolerance']:>7.0e}  {'PASS' if c['passed'] else 'FAIL'}")
    rows += [f"note: {n}" for n in result.get("notes", [])]
    n_fail = sum(not c["passed"] for c in checks)
    rows.append(f"{len(checks)} checks, {n_fail} failed: {'PASSED' if result['passed'] else 'FAILED'}")
    return "\n".join(rows)
