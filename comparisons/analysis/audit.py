"""Physics audit of one run, judged without a reference: does the engine keep the points out of
the wall, push but never pull, give the restitution it was asked for, and balance its energy?

:func:`audit_result` computes everything from an engine's own :class:`~mbxval.reference.results.Result`
(its samples, impact records, contact phases and their forces) and the problem's geometry and
model (:mod:`mbxval.reference.geometry`, :mod:`mbxval.reference.model`).  Everything is
non-dimensional (t = α1 τ, lengths in l1, forces in M1/l1, energies in M1; README "Conventions").

* **Penetration** (Eq. 36): the largest −h_i of each wall point over the run's samples and the
  impact records' configurations, and per contact phase over its samples.  How densely: the
  samples are the run's output grid; :mod:`mbxval.comparisons.runs.audit` gives an audit run
  its grid (a rigid wall: at most the engine's step apart; a compliant wall: in addition dense
  windows around every contact), and the audit states what the grid could miss.  Rigid wall:
  an excursion into the wall between two samples Δt apart that are both outside it is at most
  A Δt²/8 deep, A the largest gap acceleration |ḧ_i| (estimated at the samples, free motion)
  — ``flight_bound``.  Compliant wall: a contact is about a half-sine δ sin(π s/T_c); with n
  >= 2 samples inside it the peak is within T_c/(2(n − 1)) of one of them, so the sampled
  depth is at least δ cos(π/(2(n − 1))) — ``underestimate_bound`` = 1 − cos(π/(2(n_min − 1)))
  over the contacts (1: a contact without two samples inside, unresolved).
* **Complementarity and tension**: λ·h_i at the contact phases' force samples (h_i
  interpolated from the phase's samples), which a rigid wall keeps at zero; tension, a negative
  λ or percussion Λ.  Percussions from the impact records: M(ψ) Δψ̇ = J_Tᵀ Λ (Eq. 20-21, least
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
  worst |e_eff − e| is over the bounces; captures and slow ones are counted apart.  Per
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


def _f(v) -> float | None:
    return None if v is None else float(v)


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

    @property
    def loss_error(self) -> float:
        return self.loss - self.loss_newton

    def to_dict(self) -> dict:
        return {"t": self.t, "constraints": list(self.constraints), "touching": list(self.touching),
                "rule_residual": self.rule_residual, "tangential_residual": self.tangential_residual,
                "min_percussion": self.min_percussion, "separation_violation": self.separation_violation,
                "loss": self.loss, "loss_newton": self.loss_newton, "loss_error": self.loss_error,
                "normal_energy": self.normal_energy}


@dataclass(frozen=True)
class Penetration:
    """Depths −h_i > 0 (units of l1) and how densely they were sampled (module docstring)."""

    max: float
    per_point: tuple
    at_records: float
    phases: tuple  # ({"constraint", "t_start", "t_end", "max"}, ...)
    samples: int
    max_step: float
    flight_bound: float
    contacts: int
    min_samples_per_contact: int | None
    underestimate_bound: float

    def to_dict(self) -> dict:
        return {"max": self.max, "per_point": {POINT_NAMES[i + 1]: v for i, v in enumerate(self.per_point)},
                "at_records": self.at_records, "phases": [dict(p) for p in self.phases],
                "sampling": {"samples": self.samples, "max_step": self.max_step,
                             "flight_bound": self.flight_bound, "contacts": self.contacts,
                             "min_samples_per_contact": self.min_samples_per_contact,
                             "underestimate_bound": self.underestimate_bound}}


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
        """Worst |loss − Newton's| over the instants whose records are all judged (bounces, and
        a rigid wall's captures); nan without any."""
        judged = {i.t for i in self.impacts if i.kind == "slow" or (self.wall == "compliant" and i.kind == "capture")}
        return _worst(g.loss_error for g in self.instants if g.t not in judged)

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
                            "rule_residual_max": _worst(g.rule_residual for g in self.instants),
                            "tangential_residual_max": _worst(g.tangential_residual for g in self.instants),
                            "separation_violation_max": _worst(g.separation_violation for g in self.instants),
                            "simultaneous": [g.to_dict() for g in multi],
                            "instants": [g.to_dict() for g in self.instants]},
            "energy": energy,
        }


def _flight_bound(params, t, x) -> float:
    """A Δt²/8 (module docstring): A from the free gap accelerations at the samples."""
    if len(t) < 2 or not params.has_wall:
        return 0.0 if params.has_wall else _NAN
    from mbxval.reference import model
    f = model().gap_acceleration.map(len(t))
    acc = np.array(f(x.T, np.asarray(t, float).reshape(1, -1), params.vector()))
    return float(np.abs(acc).max() * np.diff(t).max() ** 2 / 8.0)


def _samples_per_contact(impacts, t, g) -> list[int]:
    """Samples inside the wall around each record: between the midpoints to the neighbouring
    records of the same point."""
    out = []
    for c in (1, 2, 3):
        ts = sorted(i.t for i in impacts if i.constraint == c)
        for k, tk in enumerate(ts):
            lo = -math.inf if k == 0 else 0.5 * (ts[k - 1] + tk)
            hi = math.inf if k == len(ts) - 1 else 0.5 * (tk + ts[k + 1])
            out.append(int(np.count_nonzero((t > lo) & (t < hi) & (g[:, c - 1] < 0.0))))
    return out


def _penetration(params, res, wall: str) -> Penetration:
    t, x = res.t, res.x
    if not params.has_wall:
        return Penetration(0.0, (0.0, 0.0, 0.0), 0.0, (), int(t.size), _max_step(t), _NAN, 0, None, _NAN)
    g = gaps(params, x) if t.size else np.zeros((0, 3))
    rec = gaps(params, np.array([np.r_[i.psi, i.dpsi_minus] for i in res.impacts]).reshape(-1, 6))
    depth = np.maximum(0.0, -np.vstack([g, rec]).min(axis=0)) if (g.size or rec.size) else np.zeros(3)
    at_records = float(max(0.0, -min((rec[k, i.constraint - 1] for k, i in enumerate(res.impacts)),
                                     default=0.0)))
    phases = []
    for ph in res.contacts:
        inside = (t >= ph.t_start - TINY) & (t <= ph.t_end + TINY)
        d = float(max(0.0, -g[inside, ph.constraint - 1].min())) if inside.any() else _NAN
        phases.append({"constraint": ph.constraint, "t_start": float(ph.t_start), "t_end": float(ph.t_end),
                       "max": d, "samples": int(inside.sum())})
    n_min, under = None, _NAN
    bound = _NAN
    if wall == "compliant":
        counts = _samples_per_contact(res.impacts, t, g)
        if counts:
            n_min = min(counts)
            under = 1.0 - math.cos(math.pi / (2 * (n_min - 1))) if n_min >= 2 else 1.0
    else:
        bound = _flight_bound(params, t, x)
    return Penetration(float(depth.max()) + 0.0, tuple(float(v) + 0.0 for v in depth), at_records, tuple(phases),
                       int(t.size), _max_step(t), bound, len(res.impacts), n_min, under)


def _max_step(t) -> float:
    return float(np.diff(t).max()) if len(t) > 1 else _NAN


def _phase_forces(params, res) -> tuple[float, float]:
    """(tension, complementarity) over the contact phases' force samples; the gap at a force
    sample is interpolated from the samples inside the phase (the nearest one beyond them)."""
    tension, comp = 0.0, 0.0
    g = gaps(params, res.x) if params.has_wall and res.t.size else None
    for ph in res.contacts:
        lam = np.asarray(ph.force, float)
        if lam.size == 0:
            continue
        tension = max(tension, float(-lam.min()))
        inside = (res.t >= ph.t_start - TINY) & (res.t <= ph.t_end + TINY)
        if g is not None and inside.any():
            h = np.interp(np.asarray(ph.force_t, float), res.t[inside], g[inside, ph.constraint - 1])
            comp = max(comp, float(np.abs(lam * h).max()))
    return max(tension, 0.0), comp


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
                        separation_violation=sep, loss=loss, loss_newton=loss_n, normal_energy=normal)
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
            comp_imp = max(comp_imp, comp)
            tension_imp = max(tension_imp, -inst.min_percussion)
    tension_ph, comp_ph = _phase_forces(params, result)
    balance = energy_balance(params, result, t0, t_end, compliant=wall == "compliant")
    return Audit(engine=result.engine, scenario=scenario.name, wall=wall, e=float(params.e),
                 status=result.status.name, t0=t0, t_final=t_end,
                 penetration=_penetration(params, result, wall),
                 tension_phases=tension_ph, tension_impacts=max(0.0, tension_imp),
                 complementarity_phases=comp_ph, complementarity_impacts=comp_imp,
                 impacts=tuple(impacts), instants=tuple(instants), balance=balance)
