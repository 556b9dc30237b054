"""Error laws: how an engine's error depends on its settings (what its tolerances derive from).

Every engine declares, for a scenario and its options, the law its error against the exact
solution (the rigid wall's, as the converged reference computes it) follows:

    error_q ≈ C_q · s^p

s the setting the error is dominated by at these options (a fixed step h, a tolerance rtol,
a wall stiffness k, a contact duration T, ...), p its theoretical order, and C_q a constant
per quantity q (state, impact time, contact-phase times, contact force) that depends on
the scenario (how the orbit amplifies local errors) and is *measured*, never assumed: by
the calibration of the work-precision study (`mbxval calibrate`,
:mod:`mbxval.comparisons.studies.workprecision.calibration`), which runs the engine at s
and at neighbouring values (:meth:`ErrorLaw.options_at`) against the converged reference
and fits p and C.  The tolerances of a comparison are then computed from the laws of both
engines at the options actually used (:mod:`mbxval.comparisons.analysis.derivation`).

An engine's law lives in its own package (its ``error_law`` method); the helpers here only
spell the common kinds once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ErrorLaw", "step_law", "tolerance_law", "stiffness_law", "contact_time_law"]


@dataclass(frozen=True)
class ErrorLaw:
    """error ≈ C · s^order for one engine at one set of options (see the module docstring).

    line: the law's name within its engine (the calibration's key with the engine, the case
        and the quantity), e.g. 'rk4', 'dopri5', 'penalty';
    setting: the symbol of s ('h', 'rtol', 'k', 'T', 'accuracy', 'dt');
    value: s at these options (non-dimensional);
    order: the theoretical order p (error ∝ s^p; negative for a stiffness);
    option: the engine option that sets s;
    theory: why this order, in one line;
    steps_of: for a step set through a count, the span it divides (option = round(span / s),
        e.g. the forcing period for ``steps_per_period``); None: option = s;
    coupled: other options that scale with s, as (name, value at s) pairs (atol with rtol);
    ladder: the factor between the calibration's points (s·ladder, s, s/ladder).
    """

    line: str
    setting: str
    value: float
    order: float
    option: str
    theory: str
    steps_of: float | None = None
    coupled: tuple = ()
    ladder: float = 2.0

    def __post_init__(self):
        if not (math.isfinite(self.value) and self.value > 0):
            raise ValueError(f"error law {self.line}: setting {self.setting} must be a positive "
                             f"number, got {self.value!r}")
        if not (math.isfinite(self.order) and self.order != 0):
            raise ValueError(f"error law {self.line}: order must be a non-zero number, got {self.order!r}")
        if not self.ladder > 1:
            raise ValueError(f"error law {self.line}: ladder must exceed 1, got {self.ladder!r}")

    def options_at(self, value: float) -> dict:
        """The engine options that run this law's setting at ``value`` (and what scales with it)."""
        value = float(value)
        if self.steps_of is not None:
            opts = {self.option: max(4, int(round(self.steps_of / value)))}
            value = self.steps_of / opts[self.option]
        else:
            opts = {self.option: value}
        for name, v in self.coupled:
            opts[name] = float(v) * value / self.value
        return opts

    def value_of(self, options: dict) -> float:
        """The setting s that ``options`` (as made by :meth:`options_at`) run at."""
        v = float(options[self.option])
        return self.steps_of / v if self.steps_of is not None else v

    def ladder_values(self) -> tuple[float, float, float]:
        """The calibration's settings: coarser, this one, finer (in the direction of convergence)."""
        r = self.ladder if self.order > 0 else 1.0 / self.ladder
        return (self.value * r, self.value, self.value / r)

    def predict(self, constant: float, value: float | None = None) -> float:
        """C · s^p at ``value`` (default: this law's own setting)."""
        return float(constant) * (self.value if value is None else float(value)) ** self.order

    def to_dict(self) -> dict:
        return {"line": self.line, "setting": self.setting, "value": self.value, "order": self.order,
                "option": self.option, "theory": self.theory, "ladder": self.ladder}


def step_law(line: str, period: float, steps: int, order: float, theory: str, *,
             option: str = "steps_per_period") -> ErrorLaw:
    """A fixed step h = period / steps of a scheme of global order ``order`` (ladder 2)."""
    return ErrorLaw(line=line, setting="h", value=period / steps, order=order, option=option,
                    theory=theory, steps_of=period)


def tolerance_law(line: str, rtol: float, atol: float | None, theory: str = "", *,
                  option: str = "rtol", setting: str = "rtol") -> ErrorLaw:
    """An error-controlled scheme at tolerance ``rtol`` (atol scaled with it; ladder 10).

    Order 1: tolerance proportionality, the aim of every error controller (the calibration
    fits the order actually achieved and reports it)."""
    coupled = (("atol", atol),) if atol is not None else ()
    return ErrorLaw(line=line, setting=setting, value=rtol, order=1.0, option=option,
                    theory=theory or "error control: the global error is proportional to the tolerance",
                    coupled=coupled, ladder=10.0)


def stiffness_law(line: str, k: float, theory: str = "", *, option: str = "stiffness") -> ErrorLaw:
    """A compliant wall of stiffness k: each contact lasts ~π sqrt(m*/k), errors ∝ k^(-1/2) (ladder 4)."""
    return ErrorLaw(line=line, setting="k", value=k, order=-0.5, option=option,
                    theory=theory or "a contact lasts π sqrt(m*/k): the motion converges to the rigid "
                                     "wall's like the contact time, k^(-1/2)",
                    ladder=4.0)


def contact_time_law(line: str, duration: float, theory: str = "", *,
                     option: str = "contact_time") -> ErrorLaw:
    """A compliant wall whose contacts last T: errors ∝ T (ladder 2)."""
    return ErrorLaw(line=line, setting="T", value=duration, order=1.0, option=option,
                    theory=theory or "each contact lasts T: impact times and the states after them "
                                     "are off by O(T)")
