"""One engine's run against the reference's: the pieces combined under :class:`Tolerances`.

Everything here works on :class:`~mbxval.reference.results.Result` objects in
non-dimensional time (t = α1 τ, Eq. 16), whatever clock an engine integrated
in, so every pair of engines is compared on one clock.  Nothing here runs an
engine (that is :mod:`mbxval.comparisons.runs.compare`).  The pieces, each usable
on its own:

* trajectories up to the predictability horizon (:mod:`.trajectories`);
* impacts and contact phases matched by constraint and time (:mod:`.impacts`);
* attractor statistics beyond the horizon (:mod:`.statistics`);
* spectra in combined error bars (:func:`~.lyapunov.compare_spectra`).

:func:`compare_pair` combines them under :class:`Tolerances` into a
:class:`PairComparison` whose :meth:`~PairComparison.to_dict` carries the keys
of ``mbxval compare --json``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mbxval.reference.results import Result

from .impacts import ContactMatch, ImpactMatch, contact_mismatch, match_contacts, match_impacts
from .lyapunov import compare_spectra
from .statistics import compare_statistics
from .tolerances import Tolerances
from .trajectories import TrajectoryError, initial_discrepancy, predictability_horizon, state_error

__all__ = ["PairComparison", "compare_pair"]


@dataclass
class PairComparison:
    """One engine against the reference; :meth:`to_dict` gives the ``pairs`` entry of the JSON."""

    engine: str
    reference: str
    passed: bool
    reasons: list
    max_state_error: float
    max_psi_error: float
    max_dpsi_error: float
    horizon: float
    t_end: float
    lambda1: float | None
    lambda1_source: str
    delta0: float
    growth: tuple | None
    impacts: ImpactMatch
    impact_counts: tuple
    contact_mismatch: float
    contacts: ContactMatch | None
    statistics: dict | None
    spectrum: dict | None
    tolerances: Tolerances
    error: TrajectoryError = field(repr=False)
    first_state_exceedance: float | None = None
    status: tuple = ("SUCCESS", "SUCCESS")
    #: PASS, FAIL, KNOWN LIMITATION or EXPECTED DIVERGENCE (see :mod:`.expectations`)
    verdict: str = ""
    #: the profile's stated finding for this engine and what was measured of it
    finding: dict | None = None
    #: the horizon the tolerances' laws were measured to (inf: the whole run)
    t_valid: float = float("inf")
    #: how the tolerances were obtained (:class:`~.derivation.DerivedTolerances`), or None
    derivation: object = None

    @property
    def chaotic(self) -> bool:
        return self.horizon < self.t_end

    def to_dict(self, *, series: bool = False) -> dict:
        m = self.impacts
        d = {
            "engine": self.engine, "reference": self.reference,
            "max_state_error": self.max_state_error, "max_psi_error": self.max_psi_error,
            "max_dpsi_error": self.max_dpsi_error, "horizon": self.horizon, "t_end": self.t_end,
            "chaotic": self.chaotic, "lambda1": self.lambda1, "lambda1_source": self.lambda1_source,
            "initial_discrepancy": self.delta0,
            "horizon_model": ("finite-time growth of the reference's tangent flow" if self.growth is not None
                              else "delta0 exp(lambda1 t)") if self.lambda1 is not None else "none",
            "first_state_exceedance": self.first_state_exceedance,
            "impacts_reference": self.impact_counts[0], "impacts_engine": self.impact_counts[1],
            "impacts_reference_in_horizon": self.impact_counts[2],
            "impacts_matched": self.impact_counts[3], "impacts_matched_total": m.matched,
            "impacts_missed": len(m.missed),
            "impacts_spurious": len(m.spurious),
            "impacts_ignored": len(m.ignored["reference"]) + len(m.ignored["engine"]),
            "max_impact_time_error": m.max_time_error,
            "first_divergence": m.first_divergence,
            "contact_mismatch": self.contact_mismatch,
            "contact_phases": None if self.contacts is None else self.contacts.to_dict(),
            "statistics": self.statistics,
            "spectrum_max_sigma": None if self.spectrum is None else self.spectrum["max_sigma"],
            "spectrum": self.spectrum,
            "status": {"reference": self.status[0], "engine": self.status[1]},
            "tolerances": self.tolerances.to_dict(),
            "t_valid": self.t_valid if self.t_valid != float("inf") else None,
            "derivation": None if self.derivation is None else self.derivation.to_dict(),
            "passed": self.passed, "reasons": list(self.reasons),
            "verdict": self.verdict or ("PASS" if self.passed else "FAIL"),
            "finding": self.finding,
        }
        if series:
            d["impact_time_errors"] = m.dt.tolist()
        return d


def compare_pair(ref: Result, other: Result, scenario, tol: Tolerances, *,
                 lambda1: float | None = None, lambda1_source: str = "unknown",
                 growth: tuple | None = None, spectra: tuple | None = None,
                 t_valid: float = float("inf")) -> PairComparison:
    """Compare ``other`` with ``ref`` for ``scenario`` under ``tol``.

    lambda1: the largest exponent for the horizon (None: the whole run is
    compared pointwise); growth: the finite-time growth curve that refines it
    (see :func:`predictability_horizon`).  spectra: (reference, engine) spectra (anything
    :func:`as_spectrum` takes) or None.  t_valid: the time the tolerances' error laws
    were measured up to (:mod:`.derivation`): the pointwise comparison stops there at the latest.
    """
    params = scenario.params
    t0, period = scenario.t0, scenario.period
    reasons = []
    status = (ref.status.name, other.status.name)
    if not ref.status.ok:
        reasons.append(f"reference run ended early at t={ref.t_final:.6g}: {ref.message or ref.status.message}")
    if not other.status.ok:
        reasons.append(f"{other.engine} run ended early at t={other.t_final:.6g}: "
                       f"{other.message or other.status.message}")
    t_end = float(min(ref.t_final, other.t_final))
    if t_end < scenario.run.t_end - 1e-9 and not reasons:
        reasons.append(f"runs end at t={t_end:.6g} before the scenario's t_end={scenario.run.t_end:.6g}")

    # δ0 over the first periods (samples between matched impact times left out)
    t_init = min(t0 + tol.initial_periods * period, t_end)
    full = match_impacts(ref.impacts, other.impacts, window=tol.match_window, params=params,
                         speed_floor=tol.impact_speed_floor, time_tol=tol.impact_time_tol)
    pad = tol.impact_exclusion
    exclude = [(min(ref.impacts[p].t, other.impacts[q].t) - pad, max(ref.impacts[p].t, other.impacts[q].t) + pad)
               for p, q in full.pairs]
    err = state_error(ref, other, exclude=exclude)
    delta0 = initial_discrepancy(err, t0, t_init, tol.delta_floor)
    horizon = predictability_horizon(lambda1, delta0, tol.state_tol, t_init, t_end,
                                     safety=tol.horizon_safety, lambda_chaos=tol.lambda_chaos,
                                     growth=growth)
    horizon = min(horizon, max(float(t_valid), t_init))
    match = match_impacts(ref.impacts, other.impacts, window=tol.match_window, params=params,
                          speed_floor=tol.impact_speed_floor, time_tol=tol.impact_time_tol,
                          t_stop=horizon)
    max_e, max_psi, max_dpsi = err.max_until(horizon)
    over = np.nonzero((err.err > tol.state_tol) & ~err.excluded & (err.t <= horizon + 1e-12))[0]
    first_exceed = float(err.t[over[0]]) if over.size else None

    if err.t.size == 0:
        reasons.append("no common output samples")
    if max_e > tol.state_tol:
        reasons.append(f"state error {max_e:.3g} > state_tol {tol.state_tol:.3g} (first at t={first_exceed:.6g})")
    if match.missed:
        reasons.append(f"{len(match.missed)} missed impact(s), first at t={ref.impacts[match.missed[0]].t:.6g}")
    if match.spurious:
        reasons.append(f"{len(match.spurious)} spurious impact(s), first at "
                       f"t={other.impacts[match.spurious[0]].t:.6g}")
    if match.max_time_error > tol.impact_time_tol:
        reasons.append(f"impact time error {match.max_time_error:.3g} > impact_time_tol {tol.impact_time_tol:.3g}")
    contact, cmatch = 0.0, None
    if ref.contacts or other.contacts:
        t_stop = min(horizon, t_end)
        contact = contact_mismatch(ref, other, t_stop)
        # forces are compared away from either run's force jumps (another point's impact) by
        # more than the two runs' largest impact-time difference: what the runs measure, so
        # the metric is the same whatever the tolerances (the calibration's are open)
        cmatch = match_contacts(ref.contacts, other.contacts, window=tol.match_window, t_stop=t_stop,
                                event_window=max(match.max_time_error, tol.impact_exclusion, 1e-12))
        if contact > tol.contact_time_tol:
            reasons.append(f"persistent-contact phases differ for {contact:.3g} > contact_time_tol "
                           f"{tol.contact_time_tol:.3g}")
        if cmatch.missed or cmatch.spurious:
            reasons.append(f"contact phases: {len(cmatch.missed)} missed, {len(cmatch.spurious)} "
                           "spurious (per constraint, starts within match_window)")
        if cmatch.max_time_error > tol.contact_time_tol:
            reasons.append(f"contact phase start/end error {cmatch.max_time_error:.3g} > "
                           f"contact_time_tol {tol.contact_time_tol:.3g}")
        if cmatch.max_force_error > tol.contact_force_tol:
            reasons.append(f"contact force error {cmatch.max_force_error:.3g} > contact_force_tol "
                           f"{tol.contact_force_tol:.3g} (relative to the reference's force)")

    statistics = None
    if horizon < t_end:
        statistics = compare_statistics(ref, other, params, t0=t0, period=period, t_from=horizon,
                                        t_to=t_end, tol=tol)
        if statistics["evaluated"] and not statistics["passed"]:
            bad = [k for k, v in statistics["tests"].items() if not v["passed"]]
            reasons.append(f"attractor statistics beyond the horizon differ: {', '.join(bad)} "
                           f"(p < {statistics['alpha_per_test']:.2g})")

    spectrum = None
    if spectra is not None and spectra[0] is not None and spectra[1] is not None:
        spectrum = compare_spectra(spectra[0], spectra[1], floor=tol.spectrum_floor)
        if spectrum["max_sigma"] > tol.spectrum_sigma:
            reasons.append(f"Lyapunov exponent {spectrum['worst_index']} differs by "
                           f"{spectrum['max_sigma']:.3g} sigma > spectrum_sigma {tol.spectrum_sigma:g}")

    return PairComparison(
        engine=other.engine, reference=ref.engine, passed=not reasons, reasons=reasons,
        max_state_error=max_e, max_psi_error=max_psi, max_dpsi_error=max_dpsi, horizon=horizon,
        t_end=t_end, lambda1=lambda1, lambda1_source=lambda1_source,
        delta0=delta0, growth=growth, impacts=match,
        impact_counts=(len(ref.impacts), len(other.impacts),
                       int(np.sum(ref.impact_times <= horizon + 1e-12)) if len(ref.impacts) else 0,
                       sum(1 for p, _ in match.pairs if ref.impacts[p].t <= horizon + 1e-12)),
        contact_mismatch=contact, contacts=cmatch, statistics=statistics, spectrum=spectrum, tolerances=tol, error=err,
        first_state_exceedance=first_exceed, status=status, t_valid=float(t_valid))

