"""Comparison of one engine's run with the reference's: trajectories, impacts, attractors, spectra.

Everything here works on :class:`~mbxval.reference.results.Result` objects in
non-dimensional time (t = α1 τ, Eq. 16), whatever clock an engine integrated
in, so every pair of engines is compared on one clock.  Nothing here runs an
engine (that is :mod:`mbxval.comparisons.compare_cmd`).

The pieces, each a function that can be used on its own:

* **trajectories** (:func:`state_error`): on the common output grid, the
  error per sample e(t_k) = max_j |Δx_j(t_k)| over the six state components,
  angle differences wrapped to (-π, π] (ψ lives on a torus: a full turn is
  the same configuration).  Samples lying between the two engines' times of
  one matched impact are left out (widened by ``impact_exclusion``): there
  the velocity error is the jump of Eq. 22-23 times an impact-time error,
  which the impact comparison measures.
* **predictability horizon** (:func:`predictability_horizon`): two runs of a
  chaotic system that differ by δ0 drift apart like δ0 exp(λ1 t) (Eq. 28), so
  pointwise agreement to ``state_tol`` can only be asked for up to
  t_h = t_s + s ln(state_tol / δ0) / λ1.  The initial discrepancy δ0
  (:func:`initial_discrepancy`) is the largest error over the first
  ``initial_periods`` forcing periods [t0, t_s] (floored at ``delta_floor``):
  measured, not assumed, because two correct engines keep injecting their
  truncation and event-location errors, most of it at the first impacts, and
  a δ0 taken before any impact predicts a horizon far too long.  This cannot
  excuse a fault: [t0, t_s] is inside the horizon, so an error above
  ``state_tol`` there fails the pair.  s = ``horizon_safety`` < 1 leaves room
  for finite-time fluctuations of the exponent (with s = 1/2 the expected
  error at t_h is sqrt(δ0 state_tol)).  Without a positive λ1 (a regular run,
  or λ1 unknown) the horizon is the whole run.
* **attractor statistics** beyond the horizon (:func:`compare_statistics`):
  the stroboscopic Poincaré section at the forcing phase of t0 (the section
  of the paper's Figs. 5c, 7b/c), compared coordinate by coordinate with the
  two-sample Kolmogorov-Smirnov test; the impact rate with the exact
  conditional (binomial) test for two Poisson counts; the mean energy with
  Welch's t-test on batch means (the batches absorb the autocorrelation).
  The eight tests form one family at level ``alpha`` (Bonferroni: each at
  alpha / 8), so a correct engine fails with probability at most ``alpha``.
* **impacts** (:func:`match_impacts`): sequences matched per constraint index
  (1, 2, 3 = O2, O3, O4, Eq. 36), monotone in time, pairs at most
  ``match_window`` apart, the most matches first and then the smallest total
  time error; missed (reference only) and spurious (engine only) impacts,
  the time error per matched impact, and the first divergence of the
  sequences.  Impacts slower than ``impact_speed_floor`` (|ḣ⁻| = |∇h·ψ̇⁻|,
  grazing or the tail of a rattling sequence) are ill-conditioned: whether
  they happen at all, and when, depends on δ like δ^(1/2); when unmatched
  they are counted as ``ignored`` and their time errors are not part of the
  maximum.
* **spectra** (:func:`compare_spectra`): per exponent |λa_i − λb_i| /
  sqrt(σa_i² + σb_i²), error bars floored at ``spectrum_floor``.

:func:`compare_pair` combines them under :class:`Tolerances` into a
:class:`PairComparison` whose :meth:`~PairComparison.to_dict` carries the keys
of ``mbxval compare --json``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from mbxval.reference.results import Result

__all__ = ["Tolerances", "Spectrum", "as_spectrum", "wrap_angle", "TrajectoryError", "state_error",
           "impact_speeds", "ImpactMatch", "match_impacts", "initial_discrepancy",
           "predictability_horizon", "poincare_section", "energy", "compare_statistics",
           "compare_spectra", "PairComparison", "compare_pair", "STAT_TESTS"]

#: the tests of :func:`compare_statistics` (one family, Bonferroni-corrected)
STAT_TESTS = ("ks_psi1", "ks_psi2", "ks_psi3", "ks_dpsi1", "ks_dpsi2", "ks_dpsi3",
              "impact_rate", "mean_energy")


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
    contact_time_tol: largest total duration (per constraint, summed) covered by a
        persistent-contact phase of one engine but not the other, up to the horizon.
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

    def updated(self, changes: dict | None, where: str = "tolerances") -> "Tolerances":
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


# ------------------------------------------------------------------ spectra --

@dataclass(frozen=True)
class Spectrum:
    """A Lyapunov spectrum: exponents (k,) in descending order with one-sigma error bars (k,).

    In nats per unit non-dimensional time (as
    :class:`mbxval.reference.lyapunov.Spectrum`, whose other fields are kept
    in ``details``).
    """

    exponents: np.ndarray
    errors: np.ndarray
    engine: str = ""
    method: str = ""
    details: dict = field(default_factory=dict, compare=False)
    #: (t (k,), G (k,)): the log-growth of the leading tangent direction from the
    #: window's start (G(t) = λ1(t) (t - t_transient), running estimate), if known
    growth: tuple | None = field(default=None, compare=False, repr=False)

    def to_dict(self) -> dict:
        return {"engine": self.engine, "method": self.method,
                "exponents": [float(v) for v in self.exponents],
                "errors": [float(v) for v in self.errors], "details": self.details}


def as_spectrum(obj, engine: str = "", method: str = "") -> Spectrum:
    """A :class:`Spectrum` from an engine's spectrum result.

    Accepts a :class:`Spectrum`, a mapping or an object with ``exponents`` and
    one of ``errors`` / ``stderr`` / ``std`` (missing error bars count as 0,
    i.e. only ``spectrum_floor`` is used).
    """
    if isinstance(obj, Spectrum):
        return obj
    get = obj.get if isinstance(obj, dict) else (lambda k, d=None: getattr(obj, k, d))
    exps = get("exponents")
    if exps is None:
        raise ValueError(f"spectrum of {engine or 'an engine'}: no 'exponents' in {type(obj).__name__}")
    exps = np.asarray(exps, dtype=float).ravel()
    errs = None
    for key in ("errors", "stderr", "std", "error"):
        errs = get(key)
        if errs is not None:
            break
    errs = np.zeros_like(exps) if errs is None else np.abs(np.asarray(errs, dtype=float).ravel())
    if errs.shape != exps.shape:
        raise ValueError(f"spectrum of {engine}: {errs.size} error bars for {exps.size} exponents")
    details = obj.to_dict() if hasattr(obj, "to_dict") else {}
    details = {k: v for k, v in details.items() if k not in ("exponents", "stderr", "history", "history_t")}
    growth = None
    hist_t, hist = get("history_t"), get("history")
    if hist_t is not None and hist is not None and np.size(hist_t) and get("t_transient") is not None:
        t_start = float(get("t_transient"))
        hist_t = np.asarray(hist_t, float)
        lead = np.asarray(hist, float).reshape(len(hist_t), -1).max(axis=1)
        growth = (np.r_[t_start, hist_t], np.r_[0.0, lead * (hist_t - t_start)])
    return Spectrum(exps, errs, engine=engine or str(get("engine", "") or ""),
                    method=str(get("method", "") or "") or method, details=details, growth=growth)


def compare_spectra(ref: Spectrum, other: Spectrum, *, floor: float = 1e-4) -> dict:
    """Per exponent difference in combined error bars; shapes (k,).

    sigma_i = |λ_i − λ'_i| / sqrt(max(σ_i, floor)² + max(σ'_i, floor)²); a missing
    (nan) error bar counts as ``floor``; equal exponents (also both -inf) give 0.
    """
    k = min(ref.exponents.size, other.exponents.size)
    if k == 0:
        raise ValueError("compare_spectra: an empty spectrum")
    a, b = ref.exponents[:k], other.exponents[:k]
    sa = np.maximum(np.nan_to_num(ref.errors[:k], nan=0.0), floor)
    sb = np.maximum(np.nan_to_num(other.errors[:k], nan=0.0), floor)
    with np.errstate(invalid="ignore"):
        sigma = np.abs(a - b) / np.sqrt(sa**2 + sb**2)
    sigma[a == b] = 0.0                     # also both -inf (a persistent-contact window)
    sigma[np.isnan(sigma)] = np.inf         # one finite, one not: no agreement
    return {"difference": (b - a).tolist(), "sigma": sigma.tolist(), "max_sigma": float(sigma.max()),
            "worst_index": int(np.argmax(sigma)) + 1, "reference": ref.to_dict(),
            "engine": other.to_dict()}


# ------------------------------------------------------------- trajectories --

def wrap_angle(a):
    """Angles mapped to (-π, π]; any shape."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


@dataclass(frozen=True)
class TrajectoryError:
    """Per-sample error on the common grid.

    t: (n,) common sample times; err: (n,) max_j |Δx_j|; psi, dpsi: (n,)
    max over angles / rates; excluded: (n,) bool, samples between two
    matched impact times (not part of the maxima).
    """

    t: np.ndarray
    err: np.ndarray
    psi: np.ndarray
    dpsi: np.ndarray
    excluded: np.ndarray

    def max_until(self, t_stop: float) -> tuple[float, float, float]:
        """(max state, max ψ, max ψ̇ error) over included samples with t <= t_stop."""
        sel = (self.t <= t_stop + 1e-12) & ~self.excluded
        if not np.any(sel):
            return 0.0, 0.0, 0.0
        return float(self.err[sel].max()), float(self.psi[sel].max()), float(self.dpsi[sel].max())


def _common_samples(ref: Result, other: Result):
    """(t, x_ref, x_other) on the reference's grid where both runs have samples."""
    if ref.t.size == 0 or other.t.size == 0:
        empty = np.zeros((0, 6))
        return np.zeros(0), empty, empty
    if ref.t.shape == other.t.shape and np.allclose(ref.t, other.t, rtol=0, atol=1e-9):
        return ref.t, ref.x, other.x
    # grids differ (an engine stopped early or wrote its own grid): use the
    # reference's samples inside the other run, the other's samples at the
    # same times (within 1e-9) -- no interpolation across possible impacts
    idx = np.searchsorted(other.t, ref.t)
    idx = np.clip(idx, 0, other.t.size - 1)
    left = np.clip(idx - 1, 0, other.t.size - 1)
    pick = np.where(np.abs(other.t[left] - ref.t) < np.abs(other.t[idx] - ref.t), left, idx)
    ok = np.abs(other.t[pick] - ref.t) <= 1e-9 * max(1.0, float(np.abs(ref.t).max()))
    return ref.t[ok], ref.x[ok], other.x[pick[ok]]


def state_error(ref: Result, other: Result, *, exclude: list[tuple[float, float]] = ()) -> TrajectoryError:
    """The error of ``other`` against ``ref`` on their common grid.

    exclude: time intervals (a, b) whose samples are left out of the maxima
    (the intervals between the two times of each matched impact).
    """
    t, xa, xb = _common_samples(ref, other)
    d = xb - xa
    d[:, :3] = wrap_angle(d[:, :3])
    d = np.abs(d)
    excluded = np.zeros(t.shape, dtype=bool)
    for a, b in exclude:
        lo, hi = min(a, b), max(a, b)
        excluded |= (t >= lo - 1e-12) & (t <= hi + 1e-12)
    return TrajectoryError(t=t, err=d.max(axis=1) if d.size else np.zeros(0),
                           psi=d[:, :3].max(axis=1) if d.size else np.zeros(0),
                           dpsi=d[:, 3:].max(axis=1) if d.size else np.zeros(0), excluded=excluded)


def initial_discrepancy(err: TrajectoryError, t0: float, t_stop: float, floor: float) -> float:
    """δ0: the largest error over (t0, t_stop] (the first periods), at least ``floor``."""
    sel = (err.t > t0) & (err.t <= t_stop + 1e-12) & ~err.excluded
    observed = float(err.err[sel].max()) if np.any(sel) else 0.0
    return max(observed, floor)


def predictability_horizon(lambda1: float | None, delta0: float, tol: float, t_start: float,
                           t_end: float, *, safety: float = 0.5, lambda_chaos: float = 1e-3,
                           growth: tuple | None = None) -> float:
    """Where δ0 amplified by the tangent flow reaches (tol/δ0)^safety δ0; capped at t_end.

    With ``growth`` = (t (k,), G (k,)), the reference's finite-time log-growth
    G(t) of the leading tangent direction (Eq. 26-28, increasing through
    impacts by Eq. 32): the first t >= t_start with G(t) − G(t_start) >=
    safety ln(tol/δ0), G interpolated linearly.  Without it, G = λ1 t:
    t_h = t_start + safety ln(tol / δ0) / λ1.  The local growth along an orbit
    can be several times λ1 for a while (near-grazing impacts), which the
    curve follows and the average does not.

    Returns t_end when λ1 is None or at most ``lambda_chaos`` (a regular run);
    t_start when δ0 >= tol already.
    """
    if lambda1 is None or not math.isfinite(lambda1) or lambda1 <= lambda_chaos:
        return float(t_end)
    if delta0 >= tol:
        return float(min(t_start, t_end))
    need = safety * math.log(tol / delta0)
    if growth is not None and len(growth[0]) >= 2:
        tg, g = (np.asarray(v, float) for v in growth)
        rise = g - np.interp(t_start, tg, g)
        after = np.nonzero((tg > t_start) & (rise >= need))[0]
        if after.size == 0:
            if tg[-1] >= t_end:
                return float(t_end)
            # beyond the curve: continue at the average rate
            return float(min(t_end, tg[-1] + (need - rise[-1]) / lambda1))
        k = after[0]
        t_prev, r_prev = max(tg[k - 1], t_start), max(rise[k - 1], 0.0)
        frac = (need - r_prev) / (rise[k] - r_prev) if rise[k] > r_prev else 1.0
        return float(min(t_end, t_prev + frac * (tg[k] - t_prev)))
    return float(min(t_end, t_start + need / lambda1))


# ------------------------------------------------------------------ impacts --

def impact_speeds(impacts, params) -> np.ndarray:
    """|ḣ⁻| = |∇h_i(ψ) · ψ̇⁻| of each impact (Eq. 36: ∂h_i/∂ψ_k = λ_k sin ψ_k, k <= i); shape (k,)."""
    lam = np.array([1.0, params.lambda2, params.lambda3])
    out = np.empty(len(impacts))
    for n, imp in enumerate(impacts):
        i = int(imp.constraint)
        grad = lam[:i] * np.sin(np.asarray(imp.psi, float)[:i])
        out[n] = abs(float(grad @ np.asarray(imp.dpsi_minus, float)[:i]))
    return out


@dataclass
class ImpactMatch:
    """Result of :func:`match_impacts`.

    pairs: (i_ref, i_other) index pairs into the two impact lists;
    dt: (len(pairs),) time errors t_other − t_ref; missed / spurious: indices
    of unmatched reference / other impacts (above the speed floor, before the
    stop time); ignored: unmatched impacts below the speed floor;
    first_divergence: the earliest disagreement or None.
    """

    pairs: list
    dt: np.ndarray
    missed: list
    spurious: list
    ignored: dict
    slow_pairs: list
    first_divergence: dict | None
    max_time_error: float

    @property
    def matched(self) -> int:
        return len(self.pairs)


def _monotone_match(a: np.ndarray, b: np.ndarray, window: float):
    """Best monotone matching of sorted times a, b with |a_i − b_j| <= window.

    Most matches first, then the smallest total |Δt|.  Exact dynamic
    programme on each cluster (a maximal run of events closer than the
    window: no pair can straddle a larger gap); a greedy scan for clusters
    of more than 400 events on a side (long rattling sequences).
    """
    events = sorted([(t, 0, i) for i, t in enumerate(a)] + [(t, 1, j) for j, t in enumerate(b)])
    pairs = []
    start = 0
    for k in range(1, len(events) + 1):
        if k == len(events) or events[k][0] - events[k - 1][0] > window:
            ia = [e[2] for e in events[start:k] if e[1] == 0]
            ib = [e[2] for e in events[start:k] if e[1] == 1]
            if ia and ib:
                pairs.extend(_match_cluster(a, b, ia, ib, window))
            start = k
    return sorted(pairs)


def _match_cluster(a, b, ia, ib, window):
    if len(ia) > 400 or len(ib) > 400:
        out, j = [], 0
        for i in ia:
            while j < len(ib) and b[ib[j]] < a[i] - window:
                j += 1
            if j < len(ib) and abs(b[ib[j]] - a[i]) <= window:
                out.append((i, ib[j]))
                j += 1
        return out
    n, m = len(ia), len(ib)
    # score[p][q] = (matches, -total |dt|) for prefixes ia[:p], ib[:q]
    score = [[(0, 0.0)] * (m + 1) for _ in range(n + 1)]
    move = [[0] * (m + 1) for _ in range(n + 1)]
    for p in range(1, n + 1):
        for q in range(1, m + 1):
            best, mv = score[p - 1][q], 1
            if score[p][q - 1] > best:
                best, mv = score[p][q - 1], 2
            d = abs(a[ia[p - 1]] - b[ib[q - 1]])
            if d <= window:
                s = score[p - 1][q - 1]
                cand = (s[0] + 1, s[1] - d)
                if cand > best:
                    best, mv = cand, 3
            score[p][q], move[p][q] = best, mv
    out, p, q = [], n, m
    while p > 0 and q > 0:
        mv = move[p][q]
        if mv == 3:
            out.append((ia[p - 1], ib[q - 1]))
            p, q = p - 1, q - 1
        elif mv == 1:
            p -= 1
        else:
            q -= 1
    return out


def match_impacts(ref_impacts, other_impacts, *, window: float, params,
                  speed_floor: float = 0.0, time_tol: float = math.inf,
                  t_stop: float = math.inf) -> ImpactMatch:
    """Match two impact sequences by constraint index and time (see the module docstring).

    Impacts after ``t_stop`` (the horizon) are matched -- so one just before
    it finds its partner just after -- but never counted as missed or
    spurious.  ``time_tol`` only decides the first divergence.
    """
    ref_impacts, other_impacts = list(ref_impacts), list(other_impacts)
    sa, sb = impact_speeds(ref_impacts, params), impact_speeds(other_impacts, params)
    pairs = []
    for c in (1, 2, 3):
        ia = [i for i, imp in enumerate(ref_impacts) if int(imp.constraint) == c]
        ib = [j for j, imp in enumerate(other_impacts) if int(imp.constraint) == c]
        ta = np.array([ref_impacts[i].t for i in ia])
        tb = np.array([other_impacts[j].t for j in ib])
        for p, q in _monotone_match(ta, tb, window):
            pairs.append((ia[p], ib[q]))
    pairs.sort(key=lambda pq: ref_impacts[pq[0]].t)
    matched_a = {p for p, _ in pairs}
    matched_b = {q for _, q in pairs}
    dt = np.array([other_impacts[q].t - ref_impacts[p].t for p, q in pairs])
    slow = [k for k, (p, q) in enumerate(pairs) if max(sa[p], sb[q]) < speed_floor]
    slow_set = set(slow)
    fast_dt = np.array([abs(dt[k]) for k in range(len(pairs)) if k not in slow_set
                        and ref_impacts[pairs[k][0]].t <= t_stop + 1e-12])
    missed, spurious = [], []
    ignored = {"reference": [], "engine": []}
    for i, imp in enumerate(ref_impacts):
        if i not in matched_a and imp.t <= t_stop + 1e-12:
            (missed if sa[i] >= speed_floor else ignored["reference"]).append(i)
    for j, imp in enumerate(other_impacts):
        if j not in matched_b and imp.t <= t_stop + 1e-12:
            (spurious if sb[j] >= speed_floor else ignored["engine"]).append(j)
    events = []
    for i in missed:
        events.append((ref_impacts[i].t, "missed", ref_impacts[i].constraint, i, None))
    for j in spurious:
        events.append((other_impacts[j].t, "spurious", other_impacts[j].constraint, j, None))
    for k, (p, q) in enumerate(pairs):
        if k not in slow_set and abs(dt[k]) > time_tol and ref_impacts[p].t <= t_stop + 1e-12:
            events.append((ref_impacts[p].t, "time_error", ref_impacts[p].constraint, p, float(dt[k])))
    first = None
    if events:
        t, kind, c, idx, d = min(events, key=lambda e: e[0])
        first = {"t": float(t), "kind": kind, "constraint": int(c), "index": int(idx)}
        if d is not None:
            first["dt"] = d
    return ImpactMatch(pairs=pairs, dt=dt, missed=missed, spurious=spurious, ignored=ignored,
                       slow_pairs=slow, first_divergence=first,
                       max_time_error=float(fast_dt.max()) if fast_dt.size else 0.0)


def _contact_mismatch(ref: Result, other: Result, t_stop: float) -> float:
    """Summed duration (per constraint) covered by one run's contact phases but not the other's."""
    total = 0.0
    for c in (1, 2, 3):
        cuts = sorted({0.0, t_stop} | {min(v, t_stop) for r in (ref, other) for ph in r.contacts
                                       if ph.constraint == c for v in (ph.t_start, ph.t_end)})

        def inside(r, t):
            return any(ph.constraint == c and ph.t_start <= t <= ph.t_end for ph in r.contacts)
        for lo, hi in zip(cuts[:-1], cuts[1:]):
            mid = 0.5 * (lo + hi)
            if hi > lo and inside(ref, mid) != inside(other, mid):
                total += hi - lo
    return total


# --------------------------------------------------------------- statistics --

def energy(x: np.ndarray, params) -> np.ndarray:
    """Non-dimensional energy E = ½ ψ̇ᵀ M(ψ) ψ̇ − (cos ψ1 + μ2 cos ψ2 + μ3 cos ψ3); x (n, 6) -> (n,).

    M is Eq. 4; the potential is that of D (Eq. 7 with μ, erratum E2).
    """
    x = np.atleast_2d(x)
    p1, p2, p3 = x[:, 0], x[:, 1], x[:, 2]
    w1, w2, w3 = x[:, 3], x[:, 4], x[:, 5]
    kin = 0.5 * (w1**2 + params.beta2 * w2**2 + params.beta3 * w3**2) \
        + params.nu12 * np.cos(p1 - p2) * w1 * w2 + params.nu13 * np.cos(p1 - p3) * w1 * w3 \
        + params.nu23 * np.cos(p2 - p3) * w2 * w3
    return kin - (np.cos(p1) + params.mu2 * np.cos(p2) + params.mu3 * np.cos(p3))


def poincare_section(result: Result, t0: float, period: float, t_from: float, t_to: float) -> np.ndarray:
    """States at t_k = t0 + k·period in [t_from, t_to]; shape (k, 6), angles wrapped.

    Interpolated between output samples (cubic Hermite for ψ with ψ̇ as slope,
    linear for ψ̇); a section time whose bracketing samples enclose an impact
    or a contact phase boundary is skipped (the state is not smooth there).
    """
    t, x = result.t, result.x
    if t.size < 2:
        return np.zeros((0, 6))
    k0 = math.ceil((max(t_from, t[0]) - t0) / period - 1e-9)
    k1 = math.floor((min(t_to, t[-1]) - t0) / period + 1e-9)
    if k1 < k0:
        return np.zeros((0, 6))
    ts = t0 + period * np.arange(k0, k1 + 1)
    jumps = np.sort(np.r_[result.impact_times,
                          [v for ph in result.contacts for v in (ph.t_start, ph.t_end)]])
    j = np.clip(np.searchsorted(t, ts, side="right"), 1, t.size - 1)
    lo, hi = t[j - 1], t[j]
    exact = np.isclose(ts, lo, rtol=0, atol=1e-12)
    n_jumps = np.searchsorted(jumps, hi, side="left") - np.searchsorted(jumps, lo, side="right")
    keep = exact | (n_jumps == 0)
    ts, j, lo, hi, exact = ts[keep], j[keep], lo[keep], hi[keep], exact[keep]
    xa, xb = x[j - 1], x[j]
    h = (hi - lo)[:, None]
    s = ((ts - lo) / (hi - lo))[:, None]
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    psi = h00 * xa[:, :3] + h10 * h * xa[:, 3:] + h01 * xb[:, :3] + h11 * h * xb[:, 3:]
    dpsi = (1 - s) * xa[:, 3:] + s * xb[:, 3:]
    out = np.hstack([psi, dpsi])
    out[exact] = xa[exact]
    out[:, :3] = wrap_angle(out[:, :3])
    return out


def compare_statistics(ref: Result, other: Result, params, *, t0: float, period: float,
                       t_from: float, t_to: float, tol: Tolerances) -> dict:
    """The attractor tests on [t_from, t_to] (see the module docstring).

    Returns a dict with ``evaluated`` (False and a ``reason`` when a run has
    fewer than ``min_section_points`` section points there), per-test
    statistics and p-values, ``alpha_per_test`` and ``passed``.
    """
    from scipy import stats

    out = {"t_from": float(t_from), "t_to": float(t_to), "alpha": tol.alpha,
           "alpha_per_test": tol.alpha / len(STAT_TESTS), "tests": {}}
    sa = poincare_section(ref, t0, period, t_from, t_to)
    sb = poincare_section(other, t0, period, t_from, t_to)
    out["section_points"] = [int(len(sa)), int(len(sb))]
    if min(len(sa), len(sb)) < tol.min_section_points:
        out.update(evaluated=False, passed=True,
                   reason=f"fewer than {tol.min_section_points} Poincaré points beyond the horizon "
                          f"({len(sa)} reference, {len(sb)} engine): statistics not evaluated")
        return out
    out["evaluated"] = True
    level = out["alpha_per_test"]
    for j, name in enumerate(STAT_TESTS[:6]):
        res = stats.ks_2samp(sa[:, j], sb[:, j])
        out["tests"][name] = {"test": "two-sample Kolmogorov-Smirnov", "statistic": float(res.statistic),
                              "p": float(res.pvalue), "passed": bool(res.pvalue >= level)}
    speeds = (impact_speeds(ref.impacts, params), impact_speeds(other.impacts, params))
    counts = [int(np.sum((r.impact_times > t_from) & (r.impact_times <= t_to) & (s >= tol.impact_speed_floor)))
              if len(r.impacts) else 0 for r, s in zip((ref, other), speeds)]
    span = t_to - t_from
    if sum(counts) == 0:
        p_rate = 1.0
    else:
        p_rate = float(stats.binomtest(counts[0], sum(counts), 0.5).pvalue)
    out["tests"]["impact_rate"] = {"test": "exact conditional test of two Poisson rates",
                                   "rates": [c / span for c in counts], "counts": counts,
                                   "p": p_rate, "passed": bool(p_rate >= level)}
    means, p_e = [], 1.0
    batches = []
    for r in (ref, other):
        sel = (r.t >= t_from) & (r.t <= t_to)
        e = energy(r.x[sel], params)
        means.append(float(e.mean()) if e.size else float("nan"))
        nb = tol.energy_batches
        batches.append(np.array([b.mean() for b in np.array_split(e, nb) if b.size]) if e.size >= nb else e)
    if min(len(b) for b in batches) >= 2:
        if np.allclose(batches[0], batches[1], rtol=0, atol=1e-15):
            p_e = 1.0
        else:
            p_e = float(stats.ttest_ind(batches[0], batches[1], equal_var=False).pvalue)
            p_e = 1.0 if math.isnan(p_e) else p_e
    out["tests"]["mean_energy"] = {"test": f"Welch t-test on {tol.energy_batches} batch means",
                                   "means": means, "p": p_e, "passed": bool(p_e >= level)}
    out["passed"] = all(v["passed"] for v in out["tests"].values())
    return out


# --------------------------------------------------------------------- pairs --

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
    statistics: dict | None
    spectrum: dict | None
    tolerances: Tolerances
    error: TrajectoryError = field(repr=False)
    first_state_exceedance: float | None = None
    status: tuple = ("SUCCESS", "SUCCESS")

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
            "statistics": self.statistics,
            "spectrum_max_sigma": None if self.spectrum is None else self.spectrum["max_sigma"],
            "spectrum": self.spectrum,
            "status": {"reference": self.status[0], "engine": self.status[1]},
            "tolerances": self.tolerances.to_dict(),
            "passed": self.passed, "reasons": list(self.reasons),
        }
        if series:
            d["impact_time_errors"] = m.dt.tolist()
        return d


def compare_pair(ref: Result, other: Result, scenario, tol: Tolerances, *,
                 lambda1: float | None = None, lambda1_source: str = "unknown",
                 growth: tuple | None = None, spectra: tuple | None = None) -> PairComparison:
    """Compare ``other`` with ``ref`` for ``scenario`` under ``tol``.

    lambda1: the largest exponent for the horizon (None: the whole run is
    compared pointwise); growth: the finite-time growth curve that refines it
    (see :func:`predictability_horizon`).  spectra: (reference, engine) spectra (anything
    :func:`as_spectrum` takes) or None.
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
    contact = _contact_mismatch(ref, other, min(horizon, t_end)) if (ref.contacts or other.contacts) else 0.0
    if contact > tol.contact_time_tol:
        reasons.append(f"persistent-contact phases differ for {contact:.3g} > contact_time_tol "
                       f"{tol.contact_time_tol:.3g}")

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
        spectrum = compare_spectra(as_spectrum(spectra[0], ref.engine), as_spectrum(spectra[1], other.engine),
                                   floor=tol.spectrum_floor)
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
        contact_mismatch=contact, statistics=statistics, spectrum=spectrum, tolerances=tol, error=err,
        first_state_exceedance=first_exceed, status=status)
