"""Misprints of the paper, each with the check that reveals it.

Every entry says where the printed text is, what it says, what mbxval uses
and why; entries with a ``check`` compare the printed reading with the generic
Lagrangian derivation (:mod:`mbxval.reference.chain`) at random states for the
identical rods of Section 5 and for unequal rods, so a misprint that is
invisible for identical rods shows up in the second column.  The same table is
rendered into ``reports/errata.md`` and the HTML report.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["Erratum", "ERRATA", "evaluate_errata"]


@dataclass(frozen=True)
class Erratum:
    id: str
    where: str
    printed: str
    used: str
    reason: str
    revealed_by: str
    check: Callable | None = None  # (physical params, rng) -> relative discrepancy of the printed reading


def _sets():
    from .params import paper_parameters, realize
    from .scenario import load_scenario
    return {"identical": realize(paper_parameters()), "unequal": load_scenario("unequal-rods").physical}


def _chain(ph):
    from .chain import chain_from_physical
    return chain_from_physical(ph.mass, ph.length, ph.com, ph.inertia, ph.gravity, ph.joint_damping)


def _worst(fn, ph, rng, n=50):
    return max(fn(ph, rng.uniform(-np.pi, np.pi, 3), rng.normal(0, 2, 3)) for _ in range(n))


def _check_D(ph, rng):
    """Gravity vector: printed D = (sin ψ1, sin ψ2, sin ψ3) scaled by M1 vs ∂V/∂ψ."""
    from .params import scaling
    ch, M1 = _chain(ph), scaling(ph).M1

    def err(ph, psi, w):
        ref = np.array(ch.gravity(psi)).ravel()
        return np.linalg.norm(M1 * np.sin(psi) - ref) / np.linalg.norm(ref)
    return _worst(err, ph, rng)


def _check_B1(ph, rng):
    """Mass matrix with the printed B1 = J1 + m1 e1² + l1²(m1 + m2) vs ∂²T/∂ψ̇²."""
    ch = _chain(ph)
    m1, m2, _ = ph.mass
    B1_printed = ph.inertia[0] + ph.com[0] ** 2 * m1 + ph.length[0] ** 2 * (m1 + m2)

    def err(ph, psi, w):
        ref = np.array(ch.mass_matrix(psi))
        printed = ref.copy()
        printed[0, 0] = B1_printed  # B1 enters M only as m11 * B1 (m11 = 1)
        return np.linalg.norm(printed - ref) / np.linalg.norm(ref)
    return _worst(err, ph, rng)


def _check_c(ph, rng):
    """Damping with the printed c_i = 2 c̄_i / sqrt(M1 B1) vs ∂R/∂ψ̇, R = ½ Σ c̄ (Δψ̇)²."""
    from .params import scaling
    ch, sc = _chain(ph), scaling(ph)
    root = math.sqrt(sc.M1 * sc.B1)
    cb = np.array(ph.joint_damping)
    if not np.any(cb):
        return float("nan")
    Cm = np.array([[cb[0] + cb[1], -cb[1], 0], [-cb[1], cb[1] + cb[2], -cb[2]], [0, -cb[2], cb[2]]])

    def err(ph, psi, w):
        ref = np.array(ch.damping(w)).ravel()
        printed = root * (2 * Cm / root) @ w  # c_i printed, scaled back by sqrt(M1 B1)
        return np.linalg.norm(printed - ref) / np.linalg.norm(ref)
    return _worst(err, ph, rng)


def _check_q(ph, rng):
    """Forcing scale: the equations are divided by M1 (m11 = 1 and D1 = sin ψ1 need it)."""
    from .params import scaling
    sc = scaling(ph)
    # the printed "M" read as the sum M1 + M2 + M3 (the only other candidate in Eq. 13)
    from .params import _moments  # noqa: PLC2701 - the same moments the conversion uses
    _, Mg, _ = _moments(ph)
    return abs(sum(Mg) - sc.M1) / sc.M1


ERRATA: tuple[Erratum, ...] = (
    Erratum("E1", "Eq. 1", "ψ = (ψ1, ψ2, ψ2)", "ψ = (ψ1, ψ2, ψ3)",
            "typographical: the third coordinate is ψ3 (Eq. 3, 24)", "reading"),
    Erratum("E2", "Eq. 7", "D = (sin ψ1, sin ψ2, sin ψ3)", "D = (sin ψ1, μ2 sin ψ2, μ3 sin ψ3)",
            "dividing the gravity torques M_i sin ψ_i (Eq. 13) by M1 leaves μ_i = M_i/M1; "
            "μ2, μ3 are defined in Eq. 9 and otherwise never used",
            "lagrangian gravity check (visible for identical rods too)", _check_D),
    Erratum("E3", "Eq. 12", "B1 = J_z1 + e_y1² m1 + l1² (m1 + m2)", "B1 = J_z1 + e_y1² m1 + l1² (m2 + m3)",
            "rods 2 and 3 hang below O2, so they carry l1²; Eq. 13 has the matching (m2 + m3) g l1",
            "lagrangian mass-matrix check; invisible for identical rods (m1 + m2 = m2 + m3)", _check_B1),
    Erratum("E4", "Eq. 10", "c_i = 2 c̄_i / sqrt(M1 B1)", "c_i = c̄_i / sqrt(M1 B1)",
            "with a damper torque c̄_i (relative angular velocity), as Exudyn's joint D-control and "
            "Pinocchio's joint torques apply it, dividing by M1 and t = α1 τ gives c̄_i α1 / M1; the "
            "factor 2 belongs to a dissipation function written without ½ (an unstated convention); "
            "the non-dimensional results (c_i = 0.1) are unaffected",
            "lagrangian damping check; exudyn-minimal and pinocchio trajectories vs reference", _check_c),
    Erratum("E5", "Eq. 11", "q1 = q̄1 / M", "q1 = q̄1 / M1",
            "the equations are divided by M1 (m11 = 1, D1 = sin ψ1); no M is defined",
            "reading; engines forced with q̄1 = q1 M1 agree with the reference", _check_q),
    Erratum("E6", "Section 3, after Eq. 21", "three equations versus four unknowns from equations (21)",
            "from equations (20)", "Eq. 20 (M σ = p, p ∥ ∇h) gives the three equations", "reading"),
    Erratum("E7", "References", "Müller (1995) Chaos, Solitons and Fractals 5(9), 1971-1681",
            "pages 1671-1681", "the page range runs backwards", "reading"),
    Erratum("E9", "Table 1 (unit)", "exponents with no unit; Eq. 28 defines them with ln",
            "nats per unit non-dimensional time everywhere, bits (÷ ln 2) next to Table 1",
            "the Floquet exponents of the two impact-free periodic orbits (monodromy matrix, exact) "
            "match columns 5d and 6c to the printed digits in bits (log2), as Wolf et al. (1985) "
            "report them, and are ln 2 = 0.69 times smaller in nats; the blue orbit with four impacts "
            "per period at q1 = 0.7885 (monodromy with saltation matrices) matches column 6b to all "
            "four printed decimals in bits",
            "tests/test_table1.py (Floquet exponents vs Table 1: CVODES for 5d, 6c; shooting for 6b)"),
    Erratum("E10", "Table 1, column 5d", "λ2 = λ3 = -0.010", "λ2 = λ3 = -0.098 (bits)",
            "the monodromy matrix of the green orbit at q1 = 0.75 has a complex pair with "
            "ln|μ| / T = -0.068 nats = -0.098 bits; the printed column's other five entries match to "
            "all printed digits and its sum only with -0.098 equals the mean contraction rate "
            "(-3.32 nats = -4.79 bits); a dropped digit (-0.10 -> -0.010)",
            "tests/test_table1.py"),
    Erratum("E8", "Fig. 6 caption", "(c) t ∈ (100, 125) - 15597 points",
            "(c) t ∈ (100, 125)", "a phase trajectory has no point count; copied from Fig. 5(c)", "reading"),
)


def evaluate_errata(seed: int = 0) -> list[dict]:
    """Each erratum with the printed reading's discrepancy for identical and unequal rods."""
    rng = np.random.default_rng(seed)
    sets = _sets()
    rows = []
    for e in ERRATA:
        row = {"id": e.id, "where": e.where, "printed": e.printed, "used": e.used,
               "reason": e.reason, "revealed_by": e.revealed_by}
        if e.check is not None:
            row["discrepancy"] = {name: float(e.check(ph, rng)) for name, ph in sets.items()}
        rows.append(row)
    return rows


NOTES = (
    "The 16 non-dimensional numbers are not independent for a rod chain obeying assumption (a): "
    "nu23 = lambda2 nu13 and nu12 / mu2 = nu13 / mu3 (= alpha1^2 l1 / g) always hold; "
    "`realize` refuses a set that breaks them.",
    "kappa_i (Eq. 9, 14) never enter the planar equations; they would matter for out-of-plane motion.",
    "Eq. 32-33 (Müller's rule) are correct as printed: the perturbed orbit hits at t_k + dt with "
    "H (dx^- + f^- dt) = 0, and comparing g(x^- + dx^- + f^- dt) with x^+ + f^+ dt gives Eq. 32. "
    "The saltation matrix has det S = e^2 (det G = -e, H G^-1 f^+ / H f^- = -e), so impacts with "
    "e = 1 conserve phase volume and the exponents sum to the mean of div f.",
    "Eq. 4-6, 13, 15-18, 22-23, 36-39 agree with the Lagrangian derivation and the engines as printed.",
)


def errata_markdown(seed: int = 0) -> str:
    """The errata section as Markdown (``reports/errata.md`` is this text)."""
    rows = evaluate_errata(seed)
    out = ["# Errata of DETC2001/VIB-21451", "",
           "Generated by `python -m mbxval.reference.errata` from `reference/errata.py`; "
           "a test keeps this file equal to that output.", "",
           "Each misprint, the check that reveals it, and the form mbxval uses. "
           "*Discrepancy* is the worst relative difference, over 50 random states, between the "
           "printed reading and the generic Lagrangian derivation of the chain "
           "(`reference/chain.py`), for the identical rods of Section 5 and for the unequal rods "
           "of the `unequal-rods` scenario.", "",
           "| id | where | printed | mbxval uses | revealed by | discrepancy identical | discrepancy unequal |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        d = r.get("discrepancy")
        fmt = (lambda v: "< 1e-12 (invisible)" if v < 1e-12 else f"{v:.2g}") if d else None
        out.append(f"| {r['id']} | {r['where']} | {r['printed']} | {r['used']} | {r['revealed_by']} | "
                   f"{fmt(d['identical']) if d else '—'} | {fmt(d['unequal']) if d else '—'} |")
    out += ["", "## Why", ""]
    out += [f"* **{r['id']}** ({r['where']}): {r['reason']}." for r in rows]
    out += ["", "## Notes", ""] + [f"* {n}" for n in NOTES]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(errata_markdown(), end="")
