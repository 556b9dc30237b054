"""Known limitations and expected divergences: findings a profile states, checked as findings.

A profile's check may say of an engine that it *cannot* meet the comparison at any
feasible setting (``limitation``: the measured reason is stated), or that it is
*expected to diverge* from the reference at a measured exponential rate
(``divergence``: e.g. a compliant wall's phase lag amplified from impact to
impact).  Such a pair is never shown as PASS:

* a ``limitation`` that fails is a KNOWN LIMITATION; one that passes is a failure
  (the profile is out of date: remove the entry);
* a ``divergence`` is an EXPECTED DIVERGENCE when the state error leaves the
  tolerance and grows at a rate (:func:`~.trajectories.error_growth`: while it
  rises from GROWTH_FROM to GROWTH_TO, or over the stated ``window`` when the rate
  was derived over a known time window) inside the stated range; otherwise it fails,
  naming the rate measured.

Both outcomes count as met for the verdict of a report or a check, so a main job
passes when every other comparison passes and every stated finding is reproduced.
"""
from __future__ import annotations

from dataclasses import dataclass

from .trajectories import error_growth

__all__ = ["Expectation", "apply_expectation", "VERDICTS", "GROWTH_FROM", "GROWTH_TO"]

#: the error's growth is measured while it rises from GROWTH_FROM to GROWTH_TO: above round-off
#: and the engines' local errors, below the nonlinear saturation of a state difference
GROWTH_FROM, GROWTH_TO = 1e-6, 0.1

#: the verdicts a pair can have
VERDICTS = ("PASS", "FAIL", "KNOWN LIMITATION", "EXPECTED DIVERGENCE")


@dataclass(frozen=True)
class Expectation:
    """What a profile states about one engine on one check.

    kind: 'limitation' or 'divergence'; reason: the measured reason, shown in the report;
    growth_rate: (lo, hi), the range of the error's exponential growth rate per unit
    non-dimensional time ('divergence' only); window: (t_from, t_to), the time window
    the stated rate was derived over, and the one the error's growth is measured over
    (optional; default: while the error rises from GROWTH_FROM to GROWTH_TO).
    """

    engine: str
    kind: str
    reason: str
    growth_rate: tuple[float, float] | None = None
    window: tuple[float, float] | None = None

    def __post_init__(self):
        if self.kind not in ("limitation", "divergence"):
            raise ValueError(f"expect.{self.engine}.kind: expected 'limitation' or 'divergence', "
                             f"got {self.kind!r}")
        if not self.reason:
            raise ValueError(f"expect.{self.engine}.reason: state the measured reason")
        if self.kind == "divergence":
            g = self.growth_rate
            if g is None or len(g) != 2 or not 0 < g[0] < g[1]:
                raise ValueError(f"expect.{self.engine}.growth_rate: expected [lo, hi] with "
                                 f"0 < lo < hi, got {g!r}")
        w = self.window
        if w is not None and (self.kind != "divergence" or len(w) != 2 or not 0 <= w[0] < w[1]):
            raise ValueError(f"expect.{self.engine}.window: expected [t_from, t_to] with "
                             f"0 <= t_from < t_to on a divergence, got {w!r}")

    def to_dict(self) -> dict:
        return {"engine": self.engine, "kind": self.kind, "reason": self.reason,
                "growth_rate": list(self.growth_rate) if self.growth_rate else None,
                "window": list(self.window) if self.window else None}


def apply_expectation(pair, exp: Expectation | None) -> None:
    """Set ``pair.verdict`` (one of :data:`VERDICTS`) and, for a stated finding, ``pair.passed``
    (True when the finding is reproduced) and ``pair.finding``."""
    if exp is None:
        pair.verdict = "PASS" if pair.passed else "FAIL"
        return
    finding = exp.to_dict()
    if exp.kind == "limitation":
        if pair.passed:
            pair.reasons.append("passes although the profile lists it as a known limitation "
                                f"({exp.reason}): remove that entry")
            pair.passed, pair.verdict = False, "FAIL"
        else:
            finding["failures"] = list(pair.reasons)
            pair.passed, pair.verdict = True, "KNOWN LIMITATION"
    else:
        tol = pair.tolerances.state_tol
        growth = error_growth(pair.error, GROWTH_FROM, GROWTH_TO, window=exp.window)
        finding["measured"] = growth
        lo, hi = exp.growth_rate
        if pair.max_state_error <= tol:
            pair.reasons.append(f"expected to diverge ({exp.reason}) but stays within state_tol {tol:g}")
            pair.passed, pair.verdict = False, "FAIL"
        elif growth is None:
            pair.reasons.append("expected divergence: the error's growth could not be measured")
            pair.passed, pair.verdict = False, "FAIL"
        elif not lo <= growth["rate"] <= hi:
            pair.reasons.append(f"diverges at {growth['rate']:.3g} ± {growth['rate_stderr']:.2g} per unit "
                                f"time, outside the stated [{lo:g}, {hi:g}]")
            pair.passed, pair.verdict = False, "FAIL"
        else:
            finding["failures"] = list(pair.reasons)
            pair.passed, pair.verdict = True, "EXPECTED DIVERGENCE"
    pair.finding = finding
