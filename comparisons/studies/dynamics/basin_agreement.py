"""Whether an engine's basins of attraction are the reference's (paper Figs. 5a, 6a).

Two basin maps on the same grid of initial states (:func:`~mbxval.comparisons.studies.sweeps.basins.basins`)
are compared attractor by attractor: each of the engine's attractors is matched to the
reference's by :func:`~mbxval.comparisons.studies.sections.classify.same_attractor` (periodic:
same period, same impacts per cycle, cycles within ``match_tol``; non-periodic: impact rates
within 20 % + 0.05 per period), and the basin fractions (of the feasible cells) are compared.

The statistical bound.  A grid of N feasible cells samples each basin's true fraction p
(the area of Fig. 5a/6a it covers) as a binomial count; two maps with N_a and N_b cells
then differ by chance by up to k standard errors,

    SE = sqrt(p (1 - p) (1/N_a + 1/N_b)),

with p pooled (Agresti: (c_a + c_b + 1) / (N_a + N_b + 2), so that an attractor one map
misses still has an error bar).  On the same grid the two maps are not independent samples:
most cells agree and the difference comes from the cells near a basin boundary (whose label is
sensitive to the engine's discretisation error, expected of any correct engine; the basins of
Fig. 5a are riddled with such cells), which the binomial model over-counts, so the bound is
conservative for two engines on one grid and exact for two grids.  The committed figures'
fractions (:data:`FIGURE_FRACTIONS`) are printed to 1 %: their rounding (at most ±0.005) is
added to the standard error in quadrature (as if it were one, which over-states it by √3).  ``k`` is the two-sided
normal quantile at a family-wise 5 % level over the m attractors compared (Bonferroni:
k = Φ⁻¹(1 - 0.025 / m); m = 2: 2.24, m = 3: 2.39).  The engine agrees when every matched
fraction is within k·SE, every reference attractor with fraction above k·SE is found, and
every attractor the engine finds that the reference does not has a fraction within k·SE of 0.
The cells whose labels differ (after matching) are counted too (``disagreeing_cells``).
"""
from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

from .._records import FAILED, INFEASIBLE
from ..sections.classify import ClassifySettings, same_attractor

__all__ = ["FIGURE_FRACTIONS", "attractor_label", "fractions", "bonferroni_k", "binomial_se",
           "compare_basins", "compare_with_figure"]

#: the committed reference figures' legends (reports/figures/fig5a-basins-q0750-100x100 and
#: fig6a-basins-q07885-50x50, made by the reference engine): (kind class, period, impacts per
#: period, fraction of the feasible cells, rounded to 1 % as printed)
FIGURE_FRACTIONS = {
    "fig5a": {"resolution": [100, 100], "attractors": [("non-periodic", None, 4.2, 0.92),
                                                       ("periodic", 1, 0.0, 0.08)]},
    "fig6a": {"resolution": [50, 50], "attractors": [("periodic", 1, 4.0, 0.60),
                                                     ("periodic", 1, 2.0, 0.18),
                                                     ("periodic", 1, 0.0, 0.22)]},
}


def attractor_label(a) -> str:
    """A readable label: 'P1 0 imp/T' (periodic, period, impacts per period) or 'NP 4.3 imp/T'."""
    if a.kind == "periodic":
        return f"P{a.period} {a.impacts_per_period:.0f} imp/T"
    return f"NP {a.impacts_per_period:.1f} imp/T"


def fractions(result) -> tuple[int, dict[int, int]]:
    """(feasible cells, {attractor id: cells}) of a :class:`BasinsResult` (failed cells excluded)."""
    ids = np.asarray(result.labels, int).ravel()
    ok = ids[(ids != INFEASIBLE) & (ids != FAILED)]
    return int(ok.size), {a.id: int(np.sum(ok == a.id)) for a in result.attractors}


def bonferroni_k(m: int, alpha: float = 0.05) -> float:
    """Two-sided normal quantile at family-wise level ``alpha`` over ``m`` comparisons."""
    if m < 1:
        raise ValueError(f"m: need at least one comparison, got {m}")
    return NormalDist().inv_cdf(1.0 - alpha / (2 * m))


def binomial_se(c_a: int, n_a: int, c_b: int, n_b: int) -> float:
    """Standard error of a difference of two binomial fractions c/n (Agresti-pooled p)."""
    if n_a < 1 or n_b < 1:
        raise ValueError(f"n_a, n_b: need at least one cell each, got {n_a}, {n_b}")
    p = (c_a + c_b + 1) / (n_a + n_b + 2)
    return math.sqrt(p * (1 - p) * (1 / n_a + 1 / n_b))


def _match(engine_atts, reference_atts, match_tol: float) -> dict[int, int | None]:
    """engine attractor id -> reference attractor id (None: no counterpart); the first match
    in reference order, each reference attractor used once."""
    used, out = set(), {}
    for a in engine_atts:
        out[a.id] = next((b.id for b in reference_atts
                          if b.id not in used and same_attractor(a, b, match_tol)), None)
        if out[a.id] is not None:
            used.add(out[a.id])
    return out


def compare_basins(engine_result, reference_result,
                   settings: ClassifySettings | None = None) -> dict:
    """Attractor-by-attractor comparison of two basin maps (see the module docstring).

    Returns a JSON-able dict: ``fractions`` (label -> engine fraction), ``reference_fractions``,
    ``agreement`` (per reference attractor: difference, se, bound, within; the engine's extra
    attractors; ``k``, ``disagreeing_cells``, ``cells``, ``agrees``).
    """
    settings = settings or ClassifySettings()
    n_e, c_e = fractions(engine_result)
    n_r, c_r = fractions(reference_result)
    if n_e == 0 or n_r == 0:
        return {"fractions": {}, "reference_fractions": {},
                "agreement": {"agrees": False, "reason": "no feasible classified cells "
                              f"(engine {n_e}, reference {n_r})"}}
    match = _match(engine_result.attractors, reference_result.attractors, settings.match_tol)
    back = {r: e for e, r in match.items() if r is not None}
    extra = [a for a in engine_result.attractors if match[a.id] is None]
    k = bonferroni_k(len(reference_result.attractors) + len(extra))
    rows, agrees = [], True
    for b in reference_result.attractors:
        ce = c_e.get(back[b.id], 0) if b.id in back else 0
        se = binomial_se(ce, n_e, c_r[b.id], n_r)
        diff = ce / n_e - c_r[b.id] / n_r
        ok = abs(diff) <= k * se
        agrees &= ok
        rows.append({"attractor": attractor_label(b), "found": b.id in back,
                     "fraction": ce / n_e, "reference_fraction": c_r[b.id] / n_r,
                     "difference": diff, "se": se, "bound": k * se, "within": bool(ok)})
    extras = []
    for a in extra:
        se = binomial_se(c_e[a.id], n_e, 0, n_r)
        ok = c_e[a.id] / n_e <= k * se
        agrees &= ok
        extras.append({"attractor": attractor_label(a), "fraction": c_e[a.id] / n_e,
                       "se": se, "bound": k * se, "within": bool(ok)})
    # cell by cell, on the same grid (labels mapped onto the reference's ids)
    le = np.asarray(engine_result.labels, int)
    lr = np.asarray(reference_result.labels, int)
    disagree = None
    if le.shape == lr.shape:
        mapped = np.vectorize(lambda v: v if v < 0 else (-3 if match.get(v) is None else match[v]))(le)
        both = (lr >= 0) & (le >= 0)
        disagree = int(np.sum(mapped[both] != lr[both]))
    label_e = {a.id: attractor_label(a) for a in engine_result.attractors}
    return {"fractions": {label_e[i]: c / n_e for i, c in c_e.items()},
            "reference_fractions": {attractor_label(b): c_r[b.id] / n_r
                                    for b in reference_result.attractors},
            "agreement": {"k": k, "level": 0.05, "cells": n_e, "reference_cells": n_r,
                          "attractors": rows, "extra_attractors": extras,
                          "disagreeing_cells": disagree, "failed_cells": engine_result.failed,
                          "agrees": bool(agrees)}}


def compare_with_figure(result, figure: str) -> list[dict]:
    """The basin fractions of ``result`` next to the committed figure's (:data:`FIGURE_FRACTIONS`),
    with the binomial bound of the two grids' sizes (k over the figure's attractors)."""
    if figure not in FIGURE_FRACTIONS:
        raise ValueError(f"figure: expected one of {', '.join(FIGURE_FRACTIONS)}, got {figure!r}")
    fig = FIGURE_FRACTIONS[figure]
    n_fig = int(np.prod(fig["resolution"]))
    n, counts = fractions(result)
    k = bonferroni_k(len(fig["attractors"]))
    rows = []
    for kind, period, ipp, frac in fig["attractors"]:
        a = next((a for a in result.attractors
                  if (a.kind == "periodic") == (kind == "periodic")
                  and (kind != "periodic" or (a.period == period
                                              and round(a.impacts_per_period) == round(ipp)))),
                 None)
        c = counts.get(a.id, 0) if a is not None else 0
        # the printed fraction is rounded to 1 %: its count is known to ±0.005 n_fig
        se = math.hypot(binomial_se(c, n, round(frac * n_fig), n_fig), 0.005)
        rows.append({"attractor": f"{kind} {ipp:g} imp/T", "fraction": c / n if n else math.nan,
                     "figure_fraction": frac, "se": se, "bound": k * se,
                     "within": bool(n and abs(c / n - frac) <= k * se)})
    return rows
