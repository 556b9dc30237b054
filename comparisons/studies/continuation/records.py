"""Typed records of the continuation study (:mod:`.continuation`).

Frozen dataclasses of plain data; ``to_dict()`` gives the JSON that
``mbxval continuation --json`` prints and the figures
(:mod:`mbxval.comparisons.report.continuation_figures`) read.  Multipliers are
complex: their JSON form is a list of ``[re, im]`` pairs (by decreasing
modulus), next to ``multipliers_abs``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["KINDS", "OrbitPoint", "LocatedBifurcation", "BranchSeed", "Branch",
           "ContinuationResult", "complex_pairs"]

#: the kinds of located bifurcations
KINDS = ("fold", "period-doubling", "neimark-sacker", "grazing")


def complex_pairs(mu) -> list[list[float]]:
    """Complex numbers as ``[re, im]`` pairs (the JSON form)."""
    return [[float(complex(m).real), float(complex(m).imag)] for m in mu]


def _abs(mu) -> list[float]:
    return [float(abs(complex(m))) for m in mu]


def _finite_or_none(v):
    return None if v is None or v != v or v in (float("inf"), float("-inf")) else float(v)


@dataclass(frozen=True)
class OrbitPoint:
    """One periodic orbit of a continued branch.

    value: the parameter; s: arclength along the branch (scaled units of
    :class:`~mbxval.comparisons.studies.continuation.continuation.ContinuationSettings`: one unit is at most one
    ``step`` in the parameter or ``max_state_step`` in the state); state: x on
    the section (t = 0 mod kT); section: the k section points x(jT);
    multipliers: eigenvalues of the monodromy matrix DP^k; stable: all
    |μ| < 1; impacts_per_period: impacts per forcing period; gap_margin: the
    smallest non-impact local minimum of a gap over the orbit (Eq. 36), on
    ``gap_margin_constraint``; min_impact_speed: the smallest |dh_i/dt| before
    an impact (None without impacts); residual, newton_iterations: of the
    corrector; dvalue_ds: the tangent's parameter component (its sign
    changes at a fold).
    """

    value: float
    s: float
    state: tuple[float, ...]
    section: tuple
    multipliers: tuple[complex, ...]
    stable: bool
    impacts_per_period: float
    gap_margin: float
    gap_margin_constraint: int
    min_impact_speed: float | None
    residual: float
    newton_iterations: int
    dvalue_ds: float

    def to_dict(self) -> dict:
        return {"value": self.value, "s": self.s, "multipliers_abs": _abs(self.multipliers),
                "multipliers": complex_pairs(self.multipliers), "stable": self.stable,
                "impacts_per_period": self.impacts_per_period,
                "gap_margin": _finite_or_none(self.gap_margin),
                "gap_margin_constraint": self.gap_margin_constraint,
                "min_impact_speed": self.min_impact_speed, "residual": self.residual,
                "newton_iterations": self.newton_iterations, "dvalue_ds": self.dvalue_ds,
                "state": list(self.state), "section": [list(r) for r in self.section]}


@dataclass(frozen=True)
class LocatedBifurcation:
    """A bifurcation located on a branch (:mod:`.located`).

    kind: one of :data:`KINDS`; value: the located parameter value; bracket:
    the parameter values of the last two branch points that bisection kept on
    either side of it (for a grazing that ends the branch: the last orbit and
    where the corrector fails, the value being the zero of the gap margin or of
    the squared impact rate extrapolated from the last orbits); precision: a
    bound on |value - true value| (for a fold, the parameter moves by at most
    |dp/ds| ds across the bracket; for an extrapolated grazing, the change of
    the extrapolation with a farther orbit);
    multipliers: at the located orbit; critical: the multiplier that crosses
    (+1, -1, a pair on |μ| = 1; None for grazing); sides: the two bracket
    ends (value, impacts per period, stable, |μ|); detail: words (the angle of
    a Neimark-Sacker pair in turns, the constraint of a grazing, whether
    +1 is a fold or a branch point); eigenvector: of the critical multiplier
    (a period doubling's, to switch branches).
    """

    kind: str
    value: float
    bracket: tuple[float, float]
    precision: float
    s: float
    state: tuple[float, ...]
    multipliers: tuple[complex, ...]
    critical: complex | None
    sides: tuple[dict, ...]
    detail: str = ""
    eigenvector: tuple[float, ...] | None = None
    period: int = 1

    def to_dict(self) -> dict:
        d: dict[str, Any] = {
            "kind": self.kind, "value": self.value, "bracket": list(self.bracket),
            "precision": self.precision, "s": self.s,
            "multipliers": complex_pairs(self.multipliers),
            "multipliers_abs": _abs(self.multipliers),
            "critical": None if self.critical is None else complex_pairs([self.critical])[0],
            "sides": [dict(sd) for sd in self.sides], "detail": self.detail,
            "period": self.period, "state": list(self.state)}
        if self.eigenvector is not None:
            d["eigenvector"] = list(self.eigenvector)
        return d


@dataclass(frozen=True)
class BranchSeed:
    """Where a branch started: ``origin`` 'scenario' (a scenario's state after a
    transient), 'sweep' (a periodic point of a bifurcation sweep), 'given' or
    'period-doubling' (switched at a located period doubling of ``parent``)."""

    label: str
    value: float
    state: tuple[float, ...]
    period: int = 1
    origin: str = "given"
    parent: str | None = None

    def to_dict(self) -> dict:
        d = {"label": self.label, "origin": self.origin, "value": self.value,
             "period": self.period, "state": list(self.state)}
        if self.parent is not None:
            d["parent"] = self.parent
        return d


@dataclass(frozen=True)
class Branch:
    """A continued branch of period-``period`` orbits: points and bifurcations ordered by s.

    ends: how each direction ended ({'direction', 'reason', 'value'}), e.g.
    'left the range', 'max points', 'corrector failed'.
    """

    name: str
    seed: BranchSeed
    period: int
    points: tuple[OrbitPoint, ...]
    bifurcations: tuple[LocatedBifurcation, ...]
    ends: tuple[dict, ...] = field(default=())

    def to_dict(self) -> dict:
        return {"name": self.name, "seed": self.seed.to_dict(), "period": self.period,
                "points": [p.to_dict() for p in self.points],
                "bifurcations": [b.to_dict() for b in self.bifurcations],
                "ends": [dict(e) for e in self.ends]}


@dataclass(frozen=True)
class ContinuationResult:
    """Branches continued in ``param`` over [lo, hi] (:func:`~mbxval.comparisons.studies.continuation.continuation.continuation`).

    skipped: seeds not continued (a seed on an already continued branch, a
    seed whose Newton shooting failed), with the reason; engine, options: what ran
    every period map (the settings say its integrator and tangent map).
    """

    param: str
    lo: float
    hi: float
    scenario: str
    branches: tuple[Branch, ...]
    settings: dict
    skipped: tuple[dict, ...] = ()
    wall_time: float = 0.0
    engine: str = "reference"
    options: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"param": self.param, "range": [self.lo, self.hi], "scenario": self.scenario,
                "engine": self.engine, "options": dict(self.options),
                "branches": [b.to_dict() for b in self.branches],
                "skipped": [dict(s) for s in self.skipped], "settings": dict(self.settings),
                "wall_time": self.wall_time}
