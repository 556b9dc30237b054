"""Analysis: everything computed from results, written once for every engine.

Comparison metrics (:mod:`.trajectories`, :mod:`.impacts`, :mod:`.statistics`,
combined by :mod:`.compare` under :mod:`.tolerances`), Lyapunov spectra (one
QR loop over an engine's tangent map, :mod:`.lyapunov`), the model crosscheck
(:mod:`.crosscheck`), Table 1 with its Floquet analysis (:mod:`.table1`), and the physics
audit of one run judged without a reference (:mod:`.audit`: restitution achieved and the
generalised Newton rule's residuals, impact losses; penetration and the contact phases'
complementarity in :mod:`.penetration`, the energy balance in :mod:`.energy`).
"""
from .audit import Audit, audit_result
from .compare import PairComparison, compare_pair
from .impacts import ContactMatch, ImpactMatch, contact_mismatch, impact_speeds, match_contacts, match_impacts
from .lyapunov import (
                      Spectrum,
                      SpectrumAccumulator,
                      batch_stderr,
                      compare_spectra,
                      kaplan_yorke,
                      lyapunov_spectrum,
                      qr_positive,
)
from .statistics import STAT_TESTS, compare_statistics, poincare_section
from .tolerances import Tolerances
from .trajectories import TrajectoryError, initial_discrepancy, predictability_horizon, state_error

__all__ = ["Audit", "audit_result", "PairComparison", "compare_pair", "ContactMatch", "match_contacts", "ImpactMatch", "contact_mismatch", "impact_speeds",
           "match_impacts", "Spectrum", "SpectrumAccumulator", "batch_stderr", "compare_spectra",
           "kaplan_yorke", "lyapunov_spectrum", "qr_positive", "STAT_TESTS", "compare_statistics",
           "poincare_section", "Tolerances", "TrajectoryError", "initial_discrepancy",
           "predictability_horizon", "state_error"]
