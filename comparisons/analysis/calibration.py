"""Measured error laws: the calibration every derived tolerance reads (data and its one fit).

The calibration (written by `mbxval calibrate`,
:mod:`mbxval.comparisons.studies.workprecision.calibration`, committed as
``reports/workprecision/calibration.json``) holds, per *case* (a scenario with its ``--set``
changes, :func:`case_key`):

* ``facts``: what the converged reference (the yardstick) shows of the case: the largest
  effective mass 1/(∇h_i M⁻¹ ∇h_iᵀ) and free gap acceleration |ḧ_i| at its impacts (Eq. 34,
  36), which set the compliant walls' contact windows (:mod:`.derivation`);
* ``floor``: the case's arithmetic floor per quantity: the largest spread of the reference's
  run (at the options the checks use) over arithmetic variants -- its contracted build (fused
  multiply-adds at every operation) and its initial state moved by one ulp -- i.e. what the
  orbit makes of round-off, the part of an agreement no integrator setting removes;
* ``engines``: per engine and error law (:class:`mbxval.engines.ErrorLaw`, its ``line``),
  the calibration points: the engine at the law's setting s and at neighbouring values,
  each compared with the yardstick exactly as a check compares it
  (:func:`mbxval.comparisons.analysis.compare.compare_pair`, with open tolerances), giving
  the errors of every quantity (:data:`QUANTITIES`) and ``t_valid``, the predictability
  horizon they were measured up to.

From the points, :func:`law_fit` computes -- here and nowhere else -- each quantity's constant
C (the largest err / s^p over the points the floor does not swamp: the law then bounds every
measured point) and the fitted order with its 95% interval (:func:`fit_order`, the project's
one fit, also the work-precision study's).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["QUANTITIES", "TOLERANCE_OF", "FLOOR_FACTOR", "fit_order", "order_band", "order_holds", "SHARP_BAND",
           "case_key", "LawFit", "law_fit",
           "Calibration", "CalibrationError", "default_calibration_path", "load_calibration"]

#: the quantities a law covers, and the tolerance of each
QUANTITIES = ("state", "impact_time", "contact_time", "contact_force")
TOLERANCE_OF = {"state": "state_tol", "impact_time": "impact_time_tol",
                "contact_time": "contact_time_tol", "contact_force": "contact_force_tol"}
#: a point whose error is below FLOOR_FACTOR × the case's floor measures round-off, not the law
FLOOR_FACTOR = 10.0
#: the calibration file's format (bump when its layout changes)
FORMAT = 1


class CalibrationError(ValueError):
    """No calibration for what was asked, or a damaged calibration file (names the case or key)."""


def fit_order(xs, ys) -> dict:
    """Least-squares slope of log(ys) against log(xs) with its standard error and 95% interval
    (``order_stderr`` and ``order_ci95`` are nan for two points; ``order`` nan for fewer)."""
    from scipy import stats
    lx, ly = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    if lx.size < 2 or np.ptp(lx) == 0:
        return {"order": math.nan, "order_stderr": math.nan, "order_ci95": math.nan, "points": int(lx.size)}
    if lx.size == 2:
        return {"order": float((ly[1] - ly[0]) / (lx[1] - lx[0])), "order_stderr": math.nan,
                "order_ci95": math.nan, "points": 2}
    fit = stats.linregress(lx, ly)
    ci = float(stats.t.ppf(0.975, lx.size - 2) * fit.stderr)
    return {"order": float(fit.slope), "order_stderr": float(fit.stderr), "order_ci95": ci,
            "points": int(lx.size)}


#: an order band wider than this cannot tell an order from the next one (p ± 1): not a sharp check
SHARP_BAND = 0.5


def order_band(xs, ys) -> dict:
    """The convergence order of ``ys`` against ``xs`` (:func:`fit_order`) with the band a theory
    must fall in: band = order_ci95 + bend.  The straight-line fit's 95 % interval is statistical
    only; a ladder that is not yet asymptotic bends (its local orders log(y_i/y_i+1)/log(x_i/x_i+1)
    drift toward the order as the setting is refined), and a fit cannot tell a bend of that size
    from the order, so the band adds the largest difference between two local orders.  Returns
    the fit's dict with ``local`` (the local orders), ``bend`` and ``band`` (nan below 3 points)."""
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    fit = fit_order(xs, ys)
    local = np.log(ys[:-1] / ys[1:]) / np.log(xs[:-1] / xs[1:]) if xs.size > 1 else np.zeros(0)
    bend = float(np.ptp(local)) if local.size > 1 else math.nan
    return {**fit, "local": local.tolist(), "bend": bend, "band": fit["order_ci95"] + bend}


def order_holds(xs, ys, theory: float) -> tuple[bool, dict]:
    """Whether ``ys`` converge at order ``theory``: three points or more, a sharp band
    (< :data:`SHARP_BAND`) and the theory within it (:func:`order_band`)."""
    b = order_band(xs, ys)
    ok = len(ys) >= 3 and math.isfinite(b["band"]) and b["band"] < SHARP_BAND and abs(b["order"] - theory) <= b["band"]
    return bool(ok), b


def case_key(scenario: str, sets=()) -> str:
    """The calibration's key of a scenario with its ``--set`` changes: 'NAME' or 'NAME|k=v|...'
    (sorted, spaces removed; a scenario file counts by its stem)."""
    name = Path(str(scenario)).stem if str(scenario).endswith(".toml") else str(scenario)
    parts = sorted("".join(str(s).split()) for s in sets)
    return "|".join([name, *parts])


@dataclass(frozen=True)
class LawFit:
    """One quantity's law on one case: C, the order assumed, the fitted order and what they rest on.

    constant: C (None: every point is below FLOOR_FACTOR × floor, or the quantity does not
    occur); order: the engine's declared p; fitted: :func:`fit_order` over the points used;
    points: (s, error) pairs used; excluded: how many points the floor swamped; failed:
    settings whose run failed or did not reproduce the case (missed/spurious events).
    """

    quantity: str
    order: float
    constant: float | None
    fitted: dict
    points: tuple
    excluded: int = 0
    failed: tuple = ()

    def predict(self, value: float) -> float:
        return 0.0 if self.constant is None else self.constant * float(value) ** self.order

    @property
    def confirmed(self) -> bool | None:
        """Whether the fitted order agrees with the declared one (within its 95% interval, or
        within 0.5 with two points); None when it cannot be told."""
        o, ci = self.fitted.get("order", math.nan), self.fitted.get("order_ci95", math.nan)
        if not math.isfinite(o):
            return None
        return bool(abs(o - self.order) <= (ci if math.isfinite(ci) else 0.5) + 1e-12)

    def to_dict(self) -> dict:
        return {"quantity": self.quantity, "order": self.order, "constant": self.constant,
                "fitted": self.fitted, "points": [list(p) for p in self.points],
                "excluded": self.excluded, "failed": list(self.failed), "confirmed": self.confirmed}


def law_fit(points: list[dict], quantity: str, order: float, floor) -> LawFit:
    """The law of ``quantity`` from calibration points ({"value", "errors", "ok", "t_valid"}):
    C = the largest err / s^order over the usable points (successful runs that reproduced the
    case, error above FLOOR_FACTOR × the floor up to the point's horizon), and the fitted order
    over them.  floor: a number, or a callable t -> the floor up to t."""
    floor_at = floor if callable(floor) else (lambda t, f=float(floor): f)
    use, excluded, failed = [], 0, []
    for p in points:
        if not p.get("ok", False):
            failed.append(float(p["value"]))
            continue
        err = p["errors"].get(quantity)
        if err is None or not math.isfinite(err):
            continue
        if err <= FLOOR_FACTOR * floor_at(p.get("t_valid")) or err <= 0.0:
            excluded += 1
            continue
        use.append((float(p["value"]), float(err)))
    use.sort()
    constant = max((e / v ** order for v, e in use), default=None)
    fitted = fit_order([v for v, _ in use], [e for _, e in use])
    return LawFit(quantity=quantity, order=float(order), constant=constant, fitted=fitted,
                  points=tuple(use), excluded=excluded, failed=tuple(failed))


def default_calibration_path() -> Path:
    """Where the committed calibration is read from: $MBXVAL_CALIBRATION if set, else the file
    installed with mbxval (``reports/workprecision/calibration.json`` of the checkout)."""
    import os
    env = os.environ.get("MBXVAL_CALIBRATION")
    if env:
        return Path(env).expanduser()
    import importlib.util
    spec = importlib.util.find_spec("mbxval.calibration")  # a data-only package: no __init__
    for folder in (spec.submodule_search_locations or []) if spec else []:
        if (Path(folder) / "calibration.json").is_file():
            return Path(folder) / "calibration.json"
    return Path(__file__).resolve().parents[2] / "reports" / "workprecision" / "calibration.json"


@dataclass
class Calibration:
    """The calibration's data (see the module docstring) with lookups; ``path`` for messages."""

    data: dict = field(default_factory=lambda: {"format": FORMAT, "cases": {}})
    path: str = "(in memory)"

    @property
    def cases(self) -> dict:
        return self.data.setdefault("cases", {})

    def has(self, case: str, engine: str, line: str) -> bool:
        return bool(self.cases.get(case, {}).get("engines", {}).get(engine, {}).get(line))

    def case(self, case: str) -> dict:
        try:
            return self.cases[case]
        except KeyError:
            raise CalibrationError(f"calibration {self.path}: no case {case!r} (run `mbxval calibrate` "
                                   "for it, or compare a calibrated case)") from None

    def floor(self, case: str, quantity: str, t: float | None = None) -> float:
        """The case's arithmetic floor of ``quantity`` up to time t (default: the whole run):
        the running maximum of the reference's spread over its arithmetic variants."""
        curve = self.case(case).get("floor", {}).get(quantity)
        if curve is None:
            return 0.0
        if isinstance(curve, (int, float)):
            return float(curve)
        ts, vs = curve["t"], curve["max"]
        if not ts:
            return 0.0
        if t is None or not math.isfinite(t):
            return float(vs[-1])
        k = int(np.searchsorted(ts, float(t) + 1e-12, side="right")) - 1
        return float(vs[k]) if k >= 0 else 0.0

    def facts(self, case: str) -> dict:
        return dict(self.case(case).get("facts", {}))

    def line(self, case: str, engine: str, line: str) -> dict:
        entry = self.case(case).get("engines", {}).get(engine, {}).get(line)
        if not entry:
            raise CalibrationError(f"calibration {self.path}: no law {line!r} of engine {engine!r} on case "
                                   f"{case!r} (run `mbxval calibrate` for it)")
        return entry

    def fit(self, case: str, engine: str, line: str, quantity: str) -> LawFit:
        entry = self.line(case, engine, line)
        return law_fit(entry["points"], quantity, entry["order"], lambda t: self.floor(case, quantity, t))

    def t_valid(self, case: str, engine: str, line: str, value: float) -> float:
        """The horizon the point nearest ``value`` (in log s) was measured up to (inf: unknown)."""
        pts = [p for p in self.line(case, engine, line)["points"] if p.get("t_valid") is not None]
        if not pts:
            return math.inf
        best = min(pts, key=lambda p: (abs(math.log(float(p["value"]) / value)), -float(p["value"])))
        return float(best["t_valid"])

    def merge(self, other: Calibration) -> None:
        """Add ``other``'s cases, floors, facts and lines (``other`` wins where both have one)."""
        for key, case in other.cases.items():
            mine = self.cases.setdefault(key, {})
            for part in ("scenario", "set", "t_end", "facts", "floor", "reference_options"):
                if part in case:
                    mine[part] = case[part]
            for engine, lines in case.get("engines", {}).items():
                mine.setdefault("engines", {}).setdefault(engine, {}).update(lines)

    def to_dict(self) -> dict:
        return self.data

    def write(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.data, indent=1, sort_keys=True, default=_jsonable) + "\n",
                       encoding="utf-8")
        tmp.replace(path)
        return path


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON: {type(v).__name__}")


def load_calibration(path=None) -> Calibration:
    """The calibration at ``path`` (default :func:`default_calibration_path`), validated; a
    missing file is an empty calibration, a damaged one a :class:`CalibrationError`."""
    path = Path(path) if path is not None else default_calibration_path()
    if not path.is_file():
        return Calibration(path=_shown(path))
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CalibrationError(f"calibration {path}: cannot be read: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(data.get("cases"), dict):
        raise CalibrationError(f"calibration {path}: not a calibration file of format {FORMAT} "
                               "(regenerate it with `mbxval calibrate`)")
    for key, case in data["cases"].items():
        for engine, lines in case.get("engines", {}).items():
            for line, entry in lines.items():
                if not isinstance(entry.get("points"), list) or "order" not in entry:
                    raise CalibrationError(f"calibration {path}: cases.{key}.engines.{engine}.{line}: "
                                           "expected 'order' and a list of 'points'")
    return Calibration(data=data, path=_shown(path))


def _shown(path: Path) -> str:
    """How a calibration file is named in messages and derivations (which go into reports):
    the committed one by its place in the checkout, another relative to the working directory
    where it lies below it, else as given -- no machine path for the committed file."""
    try:
        if path.resolve() == default_calibration_path().resolve() and not os.environ.get("MBXVAL_CALIBRATION"):
            return "reports/workprecision/calibration.json"
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return str(path)
