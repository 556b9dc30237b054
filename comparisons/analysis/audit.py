"""Physics audit of one run, judged without a reference: does the engine keep the points out of
the wall, push but never pull, give the restitution it was asked for, and balance its energy?

:func:`audit_result` computes everything from an engine's own :class:`~mbxval.reference.results.Result`
(its samples, impact records, contact phases and their forces) and the problem's geometry and
model (:mod:`mbxval.reference.geometry`, :mod:`mbxval.reference.model`).  Everything is
non-dimensional (t = α1 τ, lengths in l1, forces in M1/l1, energies in M1; README "Conventions").

* **Penetration** (Eq. 36): the largest −h_i of each wall point over the run's samples and the
  impact records' configurations, and per contact phase, with what the sampling could miss
  (:mod:`.penetration`); :mod:`mbxval.comparisons.runs.audit` gives an audit run its grid (a
  rigid wall: at most the engine's step apart; a compliant wall: in addition dense windows
  around every contact).
* **Complementarity and tension**: λ·h_i at the contact phases' force samples, which a rigid
  wall keeps at zero (:mod:`.penetration`); tension, a negative λ or percussion Λ.  Percussions from the impact records: M(ψ) Δψ̇ = J_Tᵀ Λ (Eq. 20-21, least
  squares) over the touching set T (the records' points and, on a rigid wall, any other point
  within :data:`TOUCH_TOL` of the wall), J the rows ∇h_i (Eq. 34, :func:`gap_gradients`); at an
  impact the complementarity is that of Newton's rule, Λ_j (ḣ⁺_j + e_j ḣ⁻_j) on T.
* **Restitution achieved**, per record: e_eff = −ḣ⁺/ḣ⁻, ḣ = ∇h_i(ψ)·ψ̇ (Eq. 22), against the
  scenario's e.  Kinds: a *bounce* ('impact'); on a rigid wall a record that opens a held
  contact phase of its point is a *capture* (the contact rule's e = 0 for a point whose impacts
  accumulate); on a compliant wall a record that did not come in and go out (ḣ⁻ >= 0 or
  ḣ⁺ <= 0: the point stays, or chatters) is a capture, and a bounce slower than 2 a T_c (a the
  gap acceleration at the record, T_c the contact's duration, given as ``contact_time``) is
  *slow*: gravity and the forcing change ḣ by about a T_c during the contact, so e_eff says
  nothing about the wall below that speed (the profiles' ``impact_speed_floor`` rule).  The
  worst |e_eff − e| is over the bounces; captures and slow ones are counted apart, and on a
  compliant wall their instants are not judged by the rule either (a record that stayed on the
  wall spans the rest, gravity and the forcing included: no impact law describes it).  Per
  impact instant (the generalised rule of Eq. 22-23 on the active set A: the records' points,
  several for a simultaneous impact, and the touching points that stay on the wall, e = 0):
  ``rule_residual`` max_A |ḣ⁺_i + e_i ḣ⁻_i|, ``tangential_residual`` |M Δψ̇ − J_Tᵀ Λ| (Eq. 23:
  no impulse off the normals), the smallest Λ (>= 0), and ``separation_violation``
  max(−ḣ⁺_j, 0) of the touching points outside A.  As the rule's solution is unique (D is
  positive definite), these residuals at zero mean the engine's ψ̇⁺ is the rule's.
* **Energy**: the kinetic energy an impact took, ½ψ̇⁻ᵀMψ̇⁻ − ½ψ̇⁺ᵀMψ̇⁺, against the Newton
  rule's for that impact, −(wᵀΛ_N + ½ Λ_Nᵀ D Λ_N) with w = J_A ψ̇⁻, D = J_A M⁻¹ J_Aᵀ,
  Λ_N = −D⁻¹(1 + E) w (one point: (1 − e²)/2 · ḣ⁻² / (J M⁻¹ Jᵀ)), beside the normal kinetic
  energy ½ wᵀ D⁻¹ w the rule acts on (the loss is computed as −½ Δψ̇ᵀ M (ψ̇⁺ + ψ̇⁻), free of the
  cancellation of two kinetic energies; what remains is the records' own rounding, about
  ε |ψ̇| |M ψ̇|); and the run's balance E(t) − E(t0) − (W_forcing −
  W_dampers − L) over time (:mod:`.energy`, Eq. 6, 8).

A compliant wall (exudyn-penalty, MuJoCo, Drake: ``Capabilities.contact`` 'penalty' or
'soft') has all of these as intrinsic properties of its law: it penetrates, its records span a
contact of finite duration (their e_eff and Eq. 23 residuals include what gravity and the
forcing did during it), and they fall as the wall stiffens.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mbxval.reference.geometry import POINT_NAMES, gap_gradients, gaps

from .energy import TINY, Balance, energy_balance, impact_groups
from .penetration import Penetration, penetration, phase_forces

__all__ = ["Audit", "ImpactAudit", "InstantAudit", "Penetration", "audit_result", "wall_of",
           "e_eff", "restitution_errors", "TOUCH_TOL"]

_NAN = math.nan
#: a point this close to the wall at an impact instant touches it (the engines' default gap_tol)
TOUCH_TOL = 1e-9


def _rates(params, imp) -> tuple[float, float]:
    """ḣ⁻, ḣ⁺ of an impact record: ∇h_i(ψ)·ψ̇ (Eq. 34, 36)."""
    grad = gap_gradients(params, np.asarray(imp.psi, float))[int(imp.constraint) - 1]
    return float(grad @ np.asarray(imp.dpsi_minus, float)), float(grad @ np.asarray(imp.dpsi_plus, float))


def e_eff(params, imp) -> float:
    """The restitution an impact record achieved, −ḣ⁺/ḣ⁻ (Eq. 22); nan where ḣ⁻ = 0."""
    hm, hp = _rates(params, imp)
    return -hp / hm if hm != 0 else _NAN


def restitution_errors(params, impacts) -> np.ndarray:
    """|e_eff − e| per impact record (inf where ḣ⁻ = 0); shape (k,)."""
    return np.array([abs(v - params.e) if not math.isnan(v := e_eff(params, imp)) else math.inf
                     for imp in impacts])


def wall_of(engine: str, params) -> str:
    """'none' (no wall), 'rigid' (event-driven Newton rule) or 'compliant' (a penalty or soft
    contact), from engine ``engine``'s declared capabilities."""
    if not params.has_wall:
        return "none"
    from mbxval.engines import get_engine
    contact = get_engine(engine).capabilities.contact
    return "rigid" if "rigid" in contact else "compliant"


@dataclass(frozen=True)
class ImpactAudit:
    """One impact record: its normal rates, e_eff, the e the rule gives it, its gap and Λ."""

    t: float
    constraint: int
    kind: str  # 'impact' (a bounce), 'capture' or 'slow' (module docstring)
    hdot_minus: float
    hdot_plus: float
    e_eff: float
    e_rule: float
    gap: float
    percussion: float

    @property
    def error(self) -> float:
        return self.e_eff - self.e_rule

    def to_dict(self) -> dict:
        return {"t": self.t, "constraint": self.constraint, "point": POINT_NAMES[self.constraint],
                "kind": self.kind, "e_eff": self.e_eff, "error": self.error, "hdot_minus": self.hdot_minus,
                "hdot_plus": self.hdot_plus, "gap": self.gap, "percussion": self.percussion}


@dataclass(frozen=True)
class InstantAudit:
    """One impact instant (its records' points A): the generalised rule's residuals and energy."""

    t: float
    constraints: tuple
    touching: tuple
    rule_residual: float
    tangential_residual: float
    min_percussion: float
    separation_violation: float
    loss: float
    loss_newton: float
    normal_energy: float
    judged: bool = True  # False: a compliant wall's capture or slow bounce (module docstring)

    @property
    def loss_error(self) -> float:
        return self.loss - self.loss_newton

    def to_dict(self) -> dict:
        return {"t": self.t, "constraints": list(self.constraints), "touching": list(self.touching),
                "rule_residual": self.rule_residual, "tangential_residual": self.tangential_residual,
                "min_percussion": self.min_percussion, "separation_violation": self.separation_violation,
                "loss": self.loss, "loss_newton": self.loss_newton, "loss_error": self.loss_error,
                "normal_energy": self.normal_energy, "judged": self.judged}


def _worst(values) -> float:
    v = [abs(x) for x in values if x is not None and not math.isnan(x)]
    return max(v) if v else _NAN


@dataclass(frozen=True)
class Audit:
    """The audit of one run (see the module docstring); :meth:`to_dict` is what ``mbxval audit
    --json`` prints."""

    engine: str
    scenario: str
    wall: str
    e: float
    status: str
    t0: float
    t_final: float
    penetration: Penetration
    tension_phases: float
    tension_impacts: float
    complementarity_phases: float
    complementarity_impacts: float
    impacts: tuple
    instants: tuple
    balance: Balance

    @property
    def span(self) -> float:
        return self.t_final - self.t0

    @property
    def restitution_worst(self) -> float:
        """Worst |e_eff − e| over the impacts (captures apart); nan without impacts."""
        return _worst(i.error for i in self.impacts if i.kind == "impact")

    @property
    def impact_loss_error_max(self) -> float:
        """Worst |loss − Newton's| over the judged instants (all but a compliant wall's captures
        and slow bounces); nan without any."""
        return _worst(g.loss_error for g in self.instants if g.judged)

    @property
    def balance_per_time(self) -> float:
        return self.balance.max / self.span if self.span > 0 else _NAN

    def summary(self) -> dict:
        """The headline numbers (what the report's audit column shows)."""
        p = self.penetration
        return {"wall": self.wall, "status": self.status, "penetration_max": p.max,
                "flight_bound": p.flight_bound, "max_step": p.max_step,
                "min_samples_per_contact": p.min_samples_per_contact,
                "underestimate_bound": p.underestimate_bound,
                "tension_max": max(self.tension_phases, self.tension_impacts),
                "complementarity_max": max(self.complementarity_phases, self.complementarity_impacts),
                "impacts": len(self.impacts), "restitution_worst": self.restitution_worst,
                "e_eff_median": (float(np.median([i.e_eff for i in self.impacts if i.kind == "impact"]))
                                 if any(i.kind == "impact" for i in self.impacts) else _NAN),
                "impact_loss_error_max": self.impact_loss_error_max,
                "balance_residual_max": self.balance.max, "balance_per_time": self.balance_per_time}

    def to_dict(self, *, series: bool = False) -> dict:
        bounces = [i for i in self.impacts if i.kind == "impact"]
        e_eff = np.array([i.e_eff for i in bounces], float)
        energy = {"impact_loss_error_max": self.impact_loss_error_max,
                  "balance_residual_max": self.balance.max, "balance_residual_final": self.balance.final,
                  "balance_residual_per_time": self.balance_per_time,
                  "forcing_work": self.balance.forcing_work,
                  "damper_dissipation": self.balance.damper_dissipation,
                  "impact_loss": self.balance.impact_loss,
                  "impact_loss_newton": float(sum(g.loss_newton for g in self.instants))}
        if series:
            energy["balance"] = {"t": self.balance.t.tolist(), "residual": self.balance.residual.tolist()}
        multi = [g for g in self.instants if len(g.constraints) + len(g.touching) > 1]
        return {
            "engine": self.engine, "scenario": self.scenario, "wall": self.wall, "e": self.e,
            "status": self.status, "t0": self.t0, "t_final": self.t_final,
            "units": "non-dimensional: t = alpha1 tau, lengths in l1, forces in M1/l1, energies in M1",
            "penetration": self.penetration.to_dict(),
            "tension": {"max": max(self.tension_phases, self.tension_impacts),
                        "phases": self.tension_phases, "impacts": self.tension_impacts},
            "complementarity": {"max": max(self.complementarity_phases, self.complementarity_impacts),
                                "phases": self.complementarity_phases, "impacts": self.complementarity_impacts},
            "restitution": {"impacts": [i.to_dict() for i in self.impacts],
                            "worst_abs_error": self.restitution_worst,
                            "e_eff_median": float(np.median(e_eff)) if e_eff.size else _NAN,
                            "e_eff_mean": float(e_eff.mean()) if e_eff.size else _NAN,
                            "captures": sum(i.kind == "capture" for i in self.impacts),
                            "slow": sum(i.kind == "slow" for i in self.impacts),
                            "rule_residual_max": _worst(g.rule_residual for g in self.instants if g.judged),
                            "tangential_residual_max": _worst(g.tangential_residual for g in self.instants
                                                              if g.judged),
                            "separation_violation_max": _worst(g.separation_violation for g in self.instants
                                                               if g.judged),
                            "simultaneous": [g.to_dict() for g in multi],
                            "instants": [g.to_dict() for g in self.instants]},
            "energy": energy,
        }


def _instant(params, mass, group, phases, e: float, wall: str, contact_time):
    """The records of one instant -> (ImpactAudits, InstantAudit, complementarity)."""
    psi = np.asarray(group[0].psi, float)
    vm, vp = np.asarray(group[0].dpsi_minus, float), np.asarray(group[0].dpsi_plus, float)
    G = gap_gradients(params, psi)
    h = gaps(params, np.r_[psi, vm])
    recorded = sorted({int(i.constraint) - 1 for i in group})
    touching = [j for j in range(3) if j not in recorded and abs(h[j]) <= TOUCH_TOL] if wall == "rigid" else []
    rows = recorded + touching
    M = mass(np.r_[psi, vm])
    dv = vp - vm
    lam, *_ = np.linalg.lstsq(G[rows].T, M @ dv, rcond=None)
    tangential = float(np.linalg.norm(M @ dv - G[rows].T @ lam))
    hm, hp = G @ vm, G @ vp

    def speed_floor(i):  # 2 a T_c (module docstring)
        if not contact_time:
            return 0.0
        from mbxval.reference import model
        a = np.array(model().gap_acceleration(np.r_[psi, vm], group[0].t, params.vector())).ravel()
        return 2.0 * abs(float(a[i])) * contact_time

    records, e_rule = [], {j: 0.0 for j in touching}
    for imp in group:
        i = int(imp.constraint) - 1
        if wall == "rigid":
            kind = "capture" if any(ph.constraint == imp.constraint and abs(ph.t_start - imp.t) <= TINY
                                    for ph in phases) else "impact"
        elif hm[i] >= 0.0 or hp[i] <= 0.0:
            kind = "capture"
        else:
            kind = "slow" if -hm[i] < speed_floor(i) else "impact"
        e_rule[i] = 0.0 if kind == "capture" else e
        records.append(ImpactAudit(t=float(imp.t), constraint=i + 1, kind=kind,
                                   hdot_minus=float(hm[i]), hdot_plus=float(hp[i]),
                                   e_eff=float(e_eff(params, imp)),
                                   e_rule=e_rule[i], gap=float(h[i]), percussion=float(lam[rows.index(i)])))
    # the active set A: the records' points and the touching points that stay on the wall (their
    # percussion's velocity change Λ_j D_jj exceeds their rebound ḣ⁺_j; the others separate)
    Minv_G = np.linalg.solve(M, G.T)
    stays = [j for j in touching if hp[j] < lam[rows.index(j)] * (G[j] @ Minv_G[:, j])]
    active = sorted(recorded + stays)
    free = [j for j in touching if j not in stays]
    E = np.array([e_rule[i] for i in active])
    Ja = G[active]
    w = Ja @ vm
    D = Ja @ np.linalg.solve(M, Ja.T)
    lam_n = -np.linalg.solve(D, (1.0 + E) * w)
    loss_n = float(-(w @ lam_n + 0.5 * lam_n @ D @ lam_n))
    loss = float(-0.5 * dv @ M @ (vp + vm))  # = ½ψ̇⁻ᵀMψ̇⁻ − ½ψ̇⁺ᵀMψ̇⁺ without their cancellation
    normal = float(0.5 * w @ np.linalg.solve(D, w))
    sep = max((max(0.0, -float(hp[j])) for j in free), default=0.0)
    inst = InstantAudit(t=float(group[0].t), constraints=tuple(i + 1 for i in recorded),
                        touching=tuple(j + 1 for j in touching),
                        rule_residual=float(np.abs(hp[active] + E * hm[active]).max()),
                        tangential_residual=tangential, min_percussion=float(lam.min()),
                        separation_violation=sep, loss=loss, loss_newton=loss_n, normal_energy=normal,
                        judged=wall != "compliant" or all(r.kind == "impact" for r in records))
    # Signorini-Newton complementarity at the velocity level: Λ_j (ḣ⁺_j + e_j ḣ⁻_j) = 0 on T
    comp = float(max(abs(lam[k] * (hp[j] + e_rule[j] * hm[j])) for k, j in enumerate(rows)))
    return records, inst, comp


def audit_result(result, scenario, *, wall: str | None = None, contact_time: float | None = None) -> Audit:
    """The audit of ``result``, a run of ``scenario`` (see the module docstring).

    wall: 'rigid', 'compliant' or 'none'; default from the engine's capabilities
    (:func:`wall_of`; an engine name that is not registered needs it given); contact_time:
    a compliant wall's contact duration T_c (its slow-bounce floor; None: no floor).
    """
    params = scenario.params
    if wall is None:
        try:
            wall = wall_of(result.engine, params)
        except ValueError:
            raise ValueError(f"wall: engine {result.engine!r} is not registered; give wall='rigid', "
                             "'compliant' or 'none'") from None
    if wall not in ("rigid", "compliant", "none"):
        raise ValueError(f"wall: expected 'rigid', 'compliant' or 'none', got {wall!r}")
    if not params.has_wall:
        wall = "none"
    t0 = float(result.t[0]) if result.t.size else float(scenario.t0)
    t_end = float(result.t[-1]) if result.t.size else t0
    impacts, instants = [], []
    comp_imp, tension_imp = 0.0, 0.0
    if params.has_wall and result.impacts:
        from mbxval.reference import model
        m, p = model(), params.vector()
        mass = lambda x: np.array(m.mass_matrix(x, p))  # noqa: E731
        for group in impact_groups(result.impacts):
            recs, inst, comp = _instant(params, mass, group, result.contacts, params.e, wall, contact_time)
            impacts += recs
            instants.append(inst)
            if inst.judged:
                comp_imp = max(comp_imp, comp)
                tension_imp = max(tension_imp, -inst.min_percussion)
    tension_ph, comp_ph = phase_forces(params, result)
    balance = energy_balance(params, result, t0, t_end, compliant=wall == "compliant")
    return Audit(engine=result.engine, scenario=scenario.name, wall=wall, e=float(params.e),
                 status=result.status.name, t0=t0, t_final=t_end,
                 penetration=penetration(params, result, wall),
                 tension_phases=tension_ph, tension_impacts=max(0.0, tension_imp),
                 complementarity_phases=comp_ph, complementarity_impacts=comp_imp,
                 impacts=tuple(impacts), instants=tuple(instants), balance=balance)
