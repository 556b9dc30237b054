"""Every tolerance of a comparison, derived once: from the two engines' error laws, their measured
constants and the case's arithmetic floor.

Two correct solvers of one problem differ by at most the sum of their errors.  Each engine's
error on a case follows its declared law (:class:`mbxval.engines.ErrorLaw`, e.g. RK4's h⁴,
a compliant wall's k^(-1/2)) with a constant measured by the calibration on that very case
(:mod:`.calibration`: the orbit's amplification of local errors is in it), so for a quantity
q of :data:`~.calibration.QUANTITIES`

    tol_q = SAFETY · (C_E,q s_E^p_E + C_R,q s_R^p_R) + FLOOR_SAFETY · floor_q

at the settings s_E, s_R of the options actually used (engine E against reference R), floor_q
the case's measured arithmetic floor.  SAFETY covers what a constant measured at a few
settings cannot: the spread of C between them beyond the largest one measured (the constant
is the largest err/s^p of the calibration's points, so the law bounds every one of them).
FLOOR_SAFETY covers that the floor is one realisation of round-off: the difference between
two machines' arithmetic is another, of the same size but not the same value.

The windows of the matching follow from the same numbers (:func:`windows`): the compliant
walls' contact duration T_c (the engine's own formula at the case's largest effective mass)
sets the samples left out around an impact (2 T_c) and the slowest impact a compliant wall
resolves (2 a T_c, a the case's largest free gap acceleration); impacts are paired within
twice the tolerance of their times.  The state tolerance holds up to the predictability
horizon its constants were measured to (``t_valid``): a check compares pointwise no further.

:func:`derive` returns the tolerances with one :class:`Derivation` per field, which
`mbxval tolerances` prints and the report shows beside every verdict.  A profile or flag may
still set a tolerance by hand; it then says why, and the derivation carries that reason.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .calibration import QUANTITIES, TOLERANCE_OF, Calibration, CalibrationError
from .tolerances import Tolerances

__all__ = ["SAFETY", "FLOOR_SAFETY", "MATCH_WINDOW_MIN", "CONTACT_WINDOWS", "SPEED_FLOOR_FACTOR",
           "Side", "Derivation", "DerivedTolerances", "windows", "derive", "ACCURACY_FIELDS", "Underivable"]

#: the factor on the law's prediction (see the module docstring)
SAFETY = 2.0
#: the factor on the measured arithmetic floor (see the module docstring)
FLOOR_SAFETY = 10.0
#: impacts and contact phases are paired within max(MATCH_WINDOW_MIN, 2 × their time tolerance)
MATCH_WINDOW_MIN = 0.05
#: samples within CONTACT_WINDOWS × T_c of a matched impact are left out (a compliant wall's
#: velocity jump is spread over its contact, T_c on each side of the rigid impact)
CONTACT_WINDOWS = 2.0
#: impacts slower than SPEED_FLOOR_FACTOR × a × T_c may merge into a rest on a compliant wall:
#: a rebound at speed v flies 2v/a, which a contact lasting T_c cannot resolve below v ~ a T_c/2
SPEED_FLOOR_FACTOR = 2.0
#: the tolerances derived from laws (the others are the comparison's method parameters)
ACCURACY_FIELDS = tuple(TOLERANCE_OF.values())
_WINDOW_FIELDS = ("match_window", "impact_exclusion", "impact_speed_floor")


@dataclass(frozen=True)
class Side:
    """One engine of a pair as the derivation needs it: its name, options, error law and, for a
    compliant wall, its contact duration as a function of the effective mass."""

    engine: str
    options: dict
    law: object
    contact_duration: object = None  # callable(effective_mass) -> float | None, or None

    @classmethod
    def of(cls, engine) -> Side:
        """From a built engine (:class:`mbxval.engines.Engine`)."""
        return cls(engine=engine.name, options=dict(engine.options), law=engine.error_law(),
                   contact_duration=engine.contact_duration)


@dataclass(frozen=True)
class Derivation:
    """How one tolerance was obtained: ``kind`` 'law' (terms and floor), 'rule' (from other
    numbers), 'by hand' (with its reason), 'method' (a parameter of the comparison method) or
    'unused' (the quantity does not occur in the case); ``text`` says it in one line."""

    field: str
    value: float
    kind: str
    text: str
    terms: tuple = ()
    floor: dict | None = None
    safety: float | None = None

    def to_dict(self) -> dict:
        return {"field": self.field, "value": self.value, "kind": self.kind, "text": self.text,
                "terms": [dict(t) for t in self.terms], "floor": self.floor, "safety": self.safety}


@dataclass(frozen=True)
class DerivedTolerances:
    """The tolerances of one pair with their derivations, and the horizon their laws hold to."""

    tolerances: Tolerances
    derivations: dict = field(default_factory=dict)
    t_valid: float = math.inf
    case: str = ""
    #: engine -> why none of its calibrated settings reproduced the case (its runs finished but
    #: missed events or left the case's orbit): its law has no constant, so its tolerances are
    #: the floor's, and a failure of the pair is this engine's, not a tolerance's
    unreproduced: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"case": self.case, "t_valid": self.t_valid if math.isfinite(self.t_valid) else None,
                "unreproduced": dict(self.unreproduced),
                "tolerances": self.tolerances.to_dict(),
                "derivations": {k: d.to_dict() for k, d in self.derivations.items()}}


def windows(sides, facts: dict, impact_time_tol: float, contact_time_tol: float,
            base: Tolerances) -> tuple[dict, dict]:
    """``(values, derivations)`` of the matching's windows (module docstring): match_window,
    impact_exclusion and impact_speed_floor, from the compliant sides' contact durations at the
    case's largest effective mass and gap acceleration (``facts``)."""
    m_star = float(facts.get("effective_mass", 1.0))
    a = float(facts.get("gap_acceleration", 1.0))
    durations = [(s.engine, s.contact_duration(m_star)) for s in sides if s.contact_duration is not None]
    durations = [(e, t) for e, t in durations if t is not None and math.isfinite(t)]
    values, der = {}, {}
    w = max(MATCH_WINDOW_MIN, 2.0 * impact_time_tol, 2.0 * contact_time_tol)
    values["match_window"] = w
    der["match_window"] = Derivation("match_window", w, "rule",
                                     f"max({MATCH_WINDOW_MIN:g}, 2 × impact_time_tol, 2 × contact_time_tol)")
    if durations:
        engine, t_c = max(durations, key=lambda d: d[1])
        excl = CONTACT_WINDOWS * t_c
        floor = max(base.impact_speed_floor, SPEED_FLOOR_FACTOR * a * t_c)
        text = f"T_c = {t_c:.3g} ({engine}'s contact duration at the case's largest effective mass {m_star:.3g})"
        values["impact_exclusion"] = excl
        der["impact_exclusion"] = Derivation("impact_exclusion", excl, "rule",
                                             f"{CONTACT_WINDOWS:g} T_c; {text}")
        values["impact_speed_floor"] = floor
        der["impact_speed_floor"] = Derivation(
            "impact_speed_floor", floor, "rule",
            f"max({base.impact_speed_floor:g}, {SPEED_FLOOR_FACTOR:g} a T_c), a = {a:.3g} the case's largest "
            f"free gap acceleration at an impact; {text}")
    else:
        values["impact_exclusion"] = base.impact_exclusion
        der["impact_exclusion"] = Derivation("impact_exclusion", base.impact_exclusion, "method",
                                             "rigid walls: only the samples between the two impact times")
        values["impact_speed_floor"] = base.impact_speed_floor
        der["impact_speed_floor"] = Derivation("impact_speed_floor", base.impact_speed_floor, "method",
                                               "rigid walls: the comparison's default")
    return values, der


def _term(cal: Calibration, case: str, side: Side, quantity: str, role: str) -> dict:
    law = side.law
    fit = cal.fit(case, side.engine, law.line, quantity)
    value = fit.predict(law.value)
    o, ci = fit.fitted.get("order", math.nan), fit.fitted.get("order_ci95", math.nan)
    return {"role": role, "engine": side.engine, "line": law.line, "setting": law.setting,
            "value": law.value, "order": law.order, "constant": fit.constant,
            "fitted_order": o, "fitted_ci95": ci, "confirmed": fit.confirmed,
            "points": len(fit.points), "excluded": fit.excluded, "failed": list(fit.failed),
            "source": f"calibration {cal.path}, case {case}", "contribution": value}


def _law_text(terms, safety, floor_value, floor_factor, value) -> str:
    parts = []
    for t in terms:
        if t["constant"] is None and t["failed"] and not t["points"] and not t["excluded"]:
            parts.append(f"{t['engine']} ({t['line']}): no calibrated setting reproduces the case")
        elif t["constant"] is None:
            parts.append(f"{t['engine']} ({t['line']}): below the floor at every calibrated setting")
        else:
            parts.append(f"{t['engine']} {t['constant']:.3g}·{t['setting']}^{t['order']:g} at "
                         f"{t['setting']} = {t['value']:.3g}")
    return (f"{safety:g} × [{' + '.join(parts)}] + {floor_factor:g} × floor {floor_value:.3g} "
            f"= {value:.3g}")


class Underivable(CalibrationError):
    """The laws are calibrated on the case, but no calibration run of one of them reproduced it
    (they failed or timed out): its tolerances cannot be derived."""


def derive(case: str, engine: Side, reference: Side, calibration: Calibration, *,
           base: Tolerances | None = None, by_hand: dict | None = None) -> DerivedTolerances:
    """The tolerances of ``engine`` against ``reference`` on ``case`` (a
    :func:`~.calibration.case_key`), with their derivations (module docstring).

    base: the comparison's method parameters (horizon, statistics, spectra; the accuracy
    fields of ``base`` are ignored: they are derived); by_hand: {field: (value, why)},
    tolerances set by hand, each with its reason (a profile's or a flag's).
    Raises :class:`~.calibration.CalibrationError` when a law is not calibrated on the case.
    """
    base = base or Tolerances()
    by_hand = dict(by_hand or {})
    for key in by_hand:
        if key not in Tolerances.keys():
            raise ValueError(f"tolerance {key!r}: unknown (known: {', '.join(Tolerances.keys())})")
    values, der, unreproduced = {}, {}, {}
    cal_case = calibration.case(case)
    t_valid = math.inf
    for side in (engine, reference):
        points = calibration.line(case, side.engine, side.law.line)["points"]  # raises when missing
        unfinished = [p for p in points if not p.get("ok") and p.get("status", "ERROR") == "ERROR"]
        if unfinished and not any(p.get("ok") for p in points):
            # no calibration run finished (timed out, crashed): nothing measured this engine's
            # error on the case, so no tolerance can be derived -- never the floor's instead.
            # (Runs that finished without reproducing the case are measured: their engine
            # cannot reproduce it, and its comparison fails on its own errors.)
            raise Underivable(
                f"{side.engine} ({side.law.line}) on case {case!r}: no calibration run finished "
                f"({'; '.join(str((p.get('why') or ['?'])[0]) for p in unfinished[:2])}; {calibration.path}), "
                "so its tolerances cannot be derived; run `mbxval calibrate` with a longer timeout, "
                "or compare at another setting")
        if points and not any(p.get("ok") for p in points):
            unreproduced[side.engine] = _unreproduced_text(side, points)
        t_valid = min(t_valid, calibration.t_valid(case, side.engine, side.law.line, side.law.value))
    for q in QUANTITIES:
        name = TOLERANCE_OF[q]
        terms = [_term(calibration, case, side, q, role)
                 for side, role in ((engine, "engine"), (reference, "reference"))]
        floor_q = calibration.floor(case, q, t_valid)
        law_sum = sum(t["contribution"] for t in terms)
        value = SAFETY * law_sum + FLOOR_SAFETY * floor_q
        floor = {"value": floor_q, "factor": FLOOR_SAFETY,
                 "source": cal_case.get("floor", {}).get("source", "not measured")}
        if value > 0:
            values[name] = value
            der[name] = Derivation(name, value, "law", _law_text(terms, SAFETY, floor_q, FLOOR_SAFETY, value),
                                   terms=tuple(terms), floor=floor, safety=SAFETY)
        else:
            values[name] = getattr(base, name)
            der[name] = Derivation(name, values[name], "unused",
                                   f"no {q.replace('_', ' ')} error in this case at calibration (none "
                                   "occurs): the comparison's default, unused", terms=tuple(terms), floor=floor)
    for key, (v, why) in by_hand.items():
        if key in ACCURACY_FIELDS:
            values[key] = float(v)
            der[key] = Derivation(key, float(v), "by hand", f"set by hand: {why}")
    w, wder = windows((engine, reference), cal_case.get("facts", {}), values["impact_time_tol"],
                      values["contact_time_tol"], base)
    values.update(w)
    der.update(wder)
    for key, (v, why) in by_hand.items():
        if key not in ACCURACY_FIELDS:
            values[key] = float(v)
            der[key] = Derivation(key, float(v), "by hand", f"set by hand: {why}")
    for key in Tolerances.keys():
        if key not in values:
            der[key] = Derivation(key, getattr(base, key), "method", "a parameter of the comparison method")
    tol = base.updated({k: v for k, v in values.items()}, where="derived tolerances")
    return DerivedTolerances(tolerances=tol, derivations=der, t_valid=t_valid, case=case,
                             unreproduced=unreproduced)


def _unreproduced_text(side: Side, points) -> str:
    """One line: no calibrated setting of ``side`` reproduces the case, with the finest setting's
    reason (the calibration's own words)."""
    law = side.law
    finest = min(points, key=lambda p: float(p["value"]) if law.order > 0 else -float(p["value"]))
    settings = ", ".join(f"{float(p['value']):.3g}" for p in sorted(points, key=lambda p: float(p["value"])))
    why = "; ".join(str(w) for w in (finest.get("why") or ["?"]))
    return (f"no calibrated setting of {side.engine} reproduces the case ({law.setting} = {settings}; "
            f"at the finest, {float(finest['value']):.3g}: {why}), so its law has no constant and the "
            "pair is judged at the arithmetic floor's tolerances")


def missing_laws(case: str, sides, calibration: Calibration) -> list[tuple[str, str]]:
    """The (engine, line) pairs of ``sides`` the calibration lacks on ``case``."""
    out = []
    for s in sides:
        try:
            calibration.line(case, s.engine, s.law.line)
        except CalibrationError:
            out.append((s.engine, s.law.line))
    return out
