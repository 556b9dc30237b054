"""What "agrees with the reference" means: the tolerances of a comparison, validated."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

__all__ = ["Tolerances"]


@dataclass(frozen=True)
class Tolerances:
    """What "agrees with the reference" means; every field is a key of a profile's tolerances.

    state_tol: largest max_j |Δx_j| (angles wrapped) allowed up to the horizon.
    impact_time_tol: largest |Δt| of a matched impact (above the speed floor).
    match_window: impacts further apart than this are never matched (> impact_time_tol).
    impact_exclusion: samples this close to a matched impact are left out of the state
        error too (default 0: only those between the two impact times); for a compliant
        wall, whose contact lasts, at least the contact duration.
    impact_speed_floor: impacts with |ḣ⁻| below this may be missing on either side.
    contact_time_tol: largest start or end time error of a matched persistent-contact
        phase, and largest total duration (per constraint, summed) covered by a phase of
        one engine but not the other, up to the horizon.
    contact_force_tol: largest difference of the wall's impulse (∫ normal force dt) over the
        common part of matched contact phases, relative to the reference's (only where both
        engines expose their contact forces).
    horizon_safety: s in t_h = t_s + s ln(state_tol/δ0)/λ1, in (0, 1].
    initial_periods: forcing periods [t0, t_s] over which δ0 is measured.
    lambda_chaos: λ1 at or below this counts as regular (horizon = whole run).
    delta_floor: smallest initial discrepancy δ0 assumed.
    alpha: family-wise level of the statistical tests beyond the horizon.
    min_section_points: fewest Poincaré points per engine for the statistics to be run.
    energy_batches: batches of the batch-means test of the mean energy.
    spectrum_sigma: largest per-exponent difference in combined error bars.
    spectrum_floor: smallest error bar of an exponent.
    """

    state_tol: float = 1e-6
    impact_time_tol: float = 1e-6
    match_window: float = 0.05
    impact_exclusion: float = 0.0
    impact_speed_floor: float = 1e-4
    contact_time_tol: float = 1e-3
    contact_force_tol: float = 1e-3
    horizon_safety: float = 0.5
    initial_periods: int = 2
    lambda_chaos: float = 1e-3
    delta_floor: float = 1e-13
    alpha: float = 0.01
    min_section_points: int = 30
    energy_batches: int = 10
    spectrum_sigma: float = 3.0
    spectrum_floor: float = 1e-4

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def updated(self, changes: dict | None, where: str = "tolerances") -> Tolerances:
        """A copy with ``changes`` applied; unknown keys and bad values name the field."""
        if not changes:
            return self
        kw = {}
        for key, value in changes.items():
            if key not in self.keys():
                raise ValueError(f"{where}.{key}: unknown tolerance (known: {', '.join(self.keys())})")
            kind = type(getattr(self, key))
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{where}.{key}: expected a number, got {value!r}")
            if kind is int and (not float(value).is_integer() or value < 1):
                raise ValueError(f"{where}.{key}: expected a positive integer, got {value!r}")
            if not (value > 0 or (value == 0 and key == "impact_exclusion")) or not math.isfinite(value):
                raise ValueError(f"{where}.{key}: must be positive and finite, got {value!r}")
            kw[key] = kind(value)
        new = dataclasses.replace(self, **kw)
        if new.horizon_safety > 1.0:
            raise ValueError(f"{where}.horizon_safety: must lie in (0, 1], got {new.horizon_safety}")
        if new.alpha >= 1.0:
            raise ValueError(f"{where}.alpha: must lie in (0, 1), got {new.alpha}")
        return new

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

# --------------------------------------------------------------------- pairs --
