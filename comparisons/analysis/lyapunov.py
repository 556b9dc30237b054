"""Lyapunov spectra of the impacting pendulum (Section 4 of the paper) and their statistics.

Units.  Exponents are reported in **nats per unit non-dimensional time**
(natural logarithm, t = α1 τ of Eq. 16) and, alongside, in **bits per unit
non-dimensional time** (log2, λ_bits = λ_nats / ln 2), the unit of Wolf et
al. (1985), the paper's reference for the algorithm.  Which of the two Table 1
uses is for the validation to decide; every :class:`Spectrum` carries both.

The 7-D cocycle and the trivial exponent.  The paper's state (Eq. 24) appends
the forcing phase x7 = ω1 t to (ψ, ψ̇), making the system autonomous with
x7' = ω1.  Its Jacobian is block upper-triangular,

    F = [[A(x, x7), ∂f/∂x7], [0, 0]],

because x7' does not depend on anything, and so is every transition matrix of
the tangent flow, including Müller's saltation matrix at an impact (Eq. 32-35):
the gaps (Eq. 36) and the impact map (Eq. 22-23) do not involve x7, so H has a
zero in the x7 slot, g leaves x7 unchanged and the x7 row of S stays (0, ..., 0, 1).
A product of block-triangular matrices [[Φ, v], [0, 1]] is block-triangular
with diagonal blocks (Φ_total, 1), and the Lyapunov exponents of such a
cocycle are those of its diagonal blocks: the six exponents of the 6-D
non-autonomous tangent flow dΦ/dt = A(x(t), t) Φ with Φ ← S Φ at impacts, plus
exactly 0 from the scalar block.  So the 6-D computation plus the trivial 0 is
exact, not an approximation; the off-diagonal column v only couples the phase
perturbation into (ψ, ψ̇) and cannot change an exponent.

Algorithm (Benettin et al. / Wolf et al.): propagate Φ over one forcing
period 2π/ω1 from an orthonormal Q, factor Φ = Q' R (QR with diag R > 0),
accumulate ln R_ii, restart from Q'.  Per-period logs feed a
:class:`SpectrumAccumulator`, which gives the running estimates, a standard
error per exponent (batch means over contiguous blocks of periods), an
optional stopping rule and the Kaplan-Yorke dimension.

One QR loop, two tangent maps (as ChaosTools' ``lyapunovspectrum`` is written
once against a tangent system): :func:`lyapunov_spectrum` asks the engine for
a :class:`~mbxval.engines.TangentFlow` (:meth:`Engine.tangent`) and runs the
loop above on it, whatever the method behind it:

* ``variational`` (the reference engine): Φ from dΦ/dt = A Φ (Eq. 26-27) with
  Φ ← S Φ at impacts (Müller's saltation matrix, Eq. 32-35);
* ``perturbation`` (every restartable engine): Φ q_j from finite differences of
  perturbed restarts, each copy through its own impacts, so the saltation
  algebra is never used and agreement with the variational method checks it.
  A copy that grazes the wall where the nominal orbit does not (or the reverse)
  makes that period's difference meaningless; such periods are rare on the
  paper's attractors and are counted in ``extra["mismatched_periods"]`` (the
  period is still used: dropping it would bias the estimate).

Sum rule.  Σ λ_i = lim (1/T) ln |det Φ_total| = <tr A> + (ln |det S| per unit
time); with det S = e² at every impact (Eq. 32-33: det G = e² and the rank-one
correction keeps it, see the tests) the time average of the phase-space
contraction rate is (∫ tr A dt + 2 N ln e) / T, which
:attr:`Spectrum.contraction_rate` reports next to :attr:`Spectrum.exponent_sum`.
Persistent contact.  The entry into a persistent-contact phase maps every
perturbation onto the tangent space of {h_i = 0, ḣ_i = 0}: its saltation
matrix is singular and two directions collapse for good (the product of the
window's tangent maps has rank 4); with k points held at once, 2k directions
collapse (rank 6 - 2k).  So a window with contact phases has exactly 2k
exponents of -inf, k the most collapsed constraints held at once in it (reported
by the engine's tangent steps as ``max_held``; 1 if an engine does not say), a sum of
-inf and a contraction rate of -inf; the QR columns of the collapsed directions
only carry round-off, and are reported as -inf (:attr:`Spectrum.collapsed` =
2k) rather than as the large finite numbers their logarithms happen to give, so
that the sum and the contraction rate are counted on the same footing (the sum
rule then holds trivially, -inf = -inf, and says nothing:
:attr:`Spectrum.sum_rule_applies`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from mbxval.reference import clock
from mbxval.reference.geometry import LN2
from mbxval.reference.results import RunStopped, SimulationError

__all__ = ["Spectrum", "SpectrumAccumulator", "qr_positive", "kaplan_yorke", "batch_stderr",
           "lyapunov_spectrum", "compare_spectra", "UNIT_NATS", "UNIT_BITS"]

UNIT_NATS = "nats per unit non-dimensional time"
UNIT_BITS = "bits per unit non-dimensional time"


# ------------------------------------------------------------ statistics --

def qr_positive(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """QR of a square matrix with diag(R) >= 0: returns (Q (n, n), diag R (n,))."""
    q, r = np.linalg.qr(m)
    d = np.diag(r).copy()
    sign = np.where(d < 0.0, -1.0, 1.0)
    return q * sign, np.abs(d)


def kaplan_yorke(exponents) -> float:
    """Kaplan-Yorke dimension of a spectrum (any order; sorted here).

    D = k + (λ1 + ... + λk) / |λ_{k+1}| with k the largest index whose partial
    sum is >= 0; 0 if λ1 < 0; the full dimension if every partial sum is >= 0.
    """
    lam = np.sort(np.asarray(exponents, dtype=float))[::-1]
    if lam.size == 0 or not np.isfinite(lam[0]) or lam[0] < 0.0:
        return 0.0
    csum = np.cumsum(lam)
    k = int(np.max(np.nonzero(csum >= 0.0)[0])) + 1
    if k >= lam.size:
        return float(lam.size)
    if not np.isfinite(lam[k]):
        return float(k)
    return float(k + csum[k - 1] / abs(lam[k]))


def batch_stderr(logs: np.ndarray, dts: np.ndarray, blocks: int = 20) -> np.ndarray:
    """Standard error of the exponents by batch means.

    Args:
        logs: per-period ln R_ii, shape (n, d); dts: period durations, shape (n,).
        blocks: number of contiguous blocks (reduced to n // 2 if n is small).
    Returns: shape (d,); the standard deviation of the block estimates
    (Σ logs / Σ dt within each block) divided by sqrt(number of blocks); nan if n < 4.
    """
    logs = np.asarray(logs, dtype=float)
    dts = np.asarray(dts, dtype=float)
    n = logs.shape[0]
    d = logs.shape[1] if logs.ndim == 2 else 0
    nb = min(int(blocks), n // 2)
    if nb < 2:
        return np.full(d, np.nan)
    edges = np.linspace(0, n, nb + 1).astype(int)
    est = np.array([logs[a:b].sum(axis=0) / dts[a:b].sum() for a, b in zip(edges[:-1], edges[1:])])
    with np.errstate(invalid="ignore"):
        return est.std(axis=0, ddof=1) / math.sqrt(nb)


@dataclass(frozen=True)
class Spectrum:
    """A Lyapunov spectrum (frozen).

    Attributes:
        exponents: (6,) the non-trivial exponents, descending, in nats per unit
            non-dimensional time (the 7-D spectrum of Eq. 24 is these plus
            ``trivial_exponent`` = 0, see :attr:`spectrum7`).
        exponents_bits: (6,) the same in bits per unit non-dimensional time.
        stderr: (6,) standard errors (nats), batch means; same order.
        history_t: (k,) times of the running estimates; history: (k, 6) the
            running estimates (nats, descending per row).
        kaplan_yorke: Kaplan-Yorke dimension of the 7-D spectrum.
        impacts: impacts in the averaging window [t_transient, t_end].
        t_transient, t_end: averaging window (non-dimensional; t_end is where
            the run stopped if the stopping rule fired).
        method: 'variational' or 'perturbation'.
        contraction_rate: time average of the phase-space contraction rate
            (∫ tr A dt + 2 N ln e) / T (nan if the method does not know it).
        exponent_sum: sum of ``exponents``.
        periods: number of re-orthonormalisation intervals averaged.
        blocks: number of blocks of the standard error.
        stopped_early: the stopping rule on the standard error ended the run.
        contact_phases: persistent-contact phases entered in the window.
        engine: the engine that computed it.
        collapsed: directions collapsed by persistent contact (their exponents are -inf).
    """

    exponents: np.ndarray
    exponents_bits: np.ndarray
    stderr: np.ndarray
    history_t: np.ndarray
    history: np.ndarray
    kaplan_yorke: float
    impacts: int
    t_transient: float
    t_end: float
    method: str
    contraction_rate: float = math.nan
    exponent_sum: float = math.nan
    periods: int = 0
    blocks: int = 0
    stopped_early: bool = False
    contact_phases: int = 0
    unit: str = UNIT_NATS
    trivial_exponent: float = 0.0
    extra: dict = field(default_factory=dict)
    engine: str = ""
    collapsed: int = 0

    @property
    def sum_rule_applies(self) -> bool:
        """Whether Σλ = mean contraction rate is a real check (no direction collapsed)."""
        return self.collapsed == 0 and math.isfinite(self.contraction_rate)

    @property
    def spectrum7(self) -> np.ndarray:
        """(7,) the 7-D spectrum of Eq. 24 (the six plus the trivial 0), descending."""
        return np.sort(np.append(self.exponents, self.trivial_exponent))[::-1]

    @property
    def stderr_bits(self) -> np.ndarray:
        return self.stderr / LN2

    @property
    def growth(self) -> tuple | None:
        """(t (k,), G (k,)): log-growth of the leading tangent direction from the window's
        start, G(t) = λ1(t) (t - t_transient) of the running estimate; None without history."""
        if self.history_t.size == 0 or self.history.size == 0:
            return None
        lead = np.asarray(self.history, float).reshape(len(self.history_t), -1).max(axis=1)
        return (np.r_[self.t_transient, self.history_t],
                np.r_[0.0, lead * (self.history_t - self.t_transient)])

    @classmethod
    def from_dict(cls, d: dict, engine: str = "") -> Spectrum:
        """A spectrum from a mapping with ``exponents`` and optionally ``stderr`` (as JSON holds it)."""
        if "exponents" not in d:
            raise ValueError(f"spectrum of {engine or d.get('engine') or 'an engine'}: no "
                             f"'exponents' in {sorted(d)}")
        lam = np.asarray(d["exponents"], dtype=float).ravel()
        se = np.abs(np.asarray(d.get("stderr", np.zeros_like(lam)), dtype=float).ravel())
        if se.shape != lam.shape:
            raise ValueError(f"spectrum of {engine}: {se.size} error bars for {lam.size} exponents")
        t0, t1 = float(d.get("t_transient", 0.0)), float(d.get("t_end", 0.0))
        return cls(exponents=lam, exponents_bits=lam / LN2, stderr=se,
                   history_t=np.asarray(d.get("history_t", []), float),
                   history=np.asarray(d.get("history", []), float),
                   kaplan_yorke=kaplan_yorke(np.append(lam, 0.0)), impacts=int(d.get("impacts", 0)),
                   t_transient=t0, t_end=t1, method=str(d.get("method", "")),
                   engine=engine or str(d.get("engine", "")))

    def to_dict(self, *, history: bool = False) -> dict:
        d = {"exponents": self.exponents.tolist(), "exponents_bits": self.exponents_bits.tolist(),
             "stderr": self.stderr.tolist(), "stderr_bits": self.stderr_bits.tolist(),
             "unit": self.unit, "unit_bits": UNIT_BITS,
             "trivial_exponent": self.trivial_exponent, "spectrum7": self.spectrum7.tolist(),
             "kaplan_yorke": self.kaplan_yorke, "impacts": int(self.impacts),
             "t_transient": self.t_transient, "t_end": self.t_end, "method": self.method,
             "contraction_rate": self.contraction_rate, "exponent_sum": self.exponent_sum,
             "periods": self.periods, "blocks": self.blocks, "stopped_early": self.stopped_early,
             "contact_phases": self.contact_phases, "engine": self.engine,
             "collapsed": self.collapsed, "sum_rule_applies": self.sum_rule_applies}
        d.update(self.extra)
        if history:
            d["history_t"] = self.history_t.tolist()
            d["history"] = self.history.tolist()
        return d


class SpectrumAccumulator:
    """Collects per-interval ln R_ii and turns them into a :class:`Spectrum`.

    Usage (any method that re-orthonormalises once per interval)::

        acc = SpectrumAccumulator(t_start)
        for each interval of length dt ending at time t:
            Q, r = qr_positive(Phi)          # Phi: tangent map applied to the previous Q
            acc.add(np.log(r), dt, impacts=n_new_impacts, divergence=int_trA)
            if acc.should_stop(1e-3): break
        spectrum = acc.result(method="perturbation", t_transient=t_start)

    Args:
        t_start: start of the averaging window.
        dim: number of exponents (6).
        history_points: at most this many running estimates are kept (evenly
            thinned as the run grows).
    """

    def __init__(self, t_start: float, dim: int = 6, history_points: int = 2000):
        self.t_start = float(t_start)
        self.dim = dim
        self._logs: list[np.ndarray] = []
        self._dts: list[float] = []
        self._sum = np.zeros(dim)
        self.elapsed = 0.0
        self.impacts = 0
        self.contact_phases = 0
        self.max_held = 0
        self.divergence = 0.0
        self.log_det_jumps = 0.0
        self._hist_t: list[float] = []
        self._hist: list[np.ndarray] = []
        self._hist_every = 1
        self._history_points = int(history_points)

    @property
    def periods(self) -> int:
        return len(self._dts)

    def add(self, log_r, dt: float, *, impacts: int = 0, divergence: float = math.nan,
            log_det_jumps: float = 0.0, contact_phases: int = 0, max_held: int | None = None):
        """One interval: log_r (dim,) = ln diag R, its length dt, impacts and ∫ tr A in it.

        ``log_det_jumps`` is Σ ln|det S| of its impacts (2 ln e each); ``max_held``: in an
        interval with contact phases, the most constraints held at once whose entry
        collapsed two directions each (None, an engine that does not say: 1).
        """
        log_r = np.asarray(log_r, dtype=float).reshape(self.dim)
        self._logs.append(log_r)
        self._dts.append(float(dt))
        self._sum += log_r
        self.elapsed += float(dt)
        self.impacts += int(impacts)
        self.contact_phases += int(contact_phases)
        if contact_phases:
            self.max_held = max(self.max_held, 1 if max_held is None else int(max_held))
        self.divergence += float(divergence)
        self.log_det_jumps += float(log_det_jumps)
        if (self.periods - 1) % self._hist_every == 0:
            self._hist_t.append(self.t_start + self.elapsed)
            self._hist.append(self.estimate())
            if len(self._hist) > self._history_points:  # thin by 2
                self._hist_t = self._hist_t[::2]
                self._hist = self._hist[::2]
                self._hist_every *= 2

    def estimate(self) -> np.ndarray:
        """Current estimate (dim,), in interval (QR column) order."""
        with np.errstate(invalid="ignore"):
            return self._sum / self.elapsed if self.elapsed > 0 else np.full(self.dim, np.nan)

    def stderr(self, blocks: int = 20) -> np.ndarray:
        if not self._logs:
            return np.full(self.dim, np.nan)
        return batch_stderr(np.array(self._logs), np.array(self._dts), blocks)

    def should_stop(self, tol: float | None, *, blocks: int = 20, min_periods: int = 200) -> bool:
        """The stopping rule: every finite exponent's standard error below ``tol`` (nats)."""
        if tol is None or self.periods < max(min_periods, 2 * blocks):
            return False
        se = self.stderr(blocks)
        est = self.estimate()
        finite = np.isfinite(est)
        return bool(np.all(se[finite] < tol))

    def result(self, *, method: str, t_transient: float | None = None, blocks: int = 20,
               e: float | None = None, stopped_early: bool = False, extra: dict | None = None,
               engine: str = "") -> Spectrum:
        """The :class:`Spectrum` (exponents sorted descending; stderr and history follow).

        ``e``: restitution coefficient, for the contraction rate (∫ tr A + 2 N ln e) / T;
        if not given, ``log_det_jumps`` as accumulated is used; nan if the
        divergence is unknown.
        """
        est = self.estimate()
        order = np.argsort(-np.nan_to_num(est, nan=-np.inf, neginf=-np.inf), kind="stable")
        lam = est[order]
        se = self.stderr(blocks)[order]
        hist = np.array(self._hist).reshape(-1, self.dim)
        hist = -np.sort(-hist, axis=1) if hist.size else hist
        if e is not None:
            jumps = 2.0 * self.impacts * math.log(e) if e > 0 else (-math.inf if self.impacts else 0.0)
        else:
            jumps = self.log_det_jumps
        with np.errstate(invalid="ignore"):
            rate = (self.divergence + jumps) / self.elapsed if self.elapsed > 0 else math.nan
        collapsed = 0
        if self.contact_phases:  # two directions per held point collapse at the entry
            rate = -math.inf
            collapsed = min(2 * self.max_held, lam.size)
            lam = lam.copy()
            lam[lam.size - collapsed:] = -math.inf
            se = se.copy()
            se[se.size - collapsed:] = 0.0
        nb = min(int(blocks), self.periods // 2)
        return Spectrum(
            exponents=lam, exponents_bits=lam / LN2, stderr=se, history_t=np.array(self._hist_t),
            history=hist, kaplan_yorke=kaplan_yorke(np.append(lam, 0.0)), impacts=self.impacts,
            t_transient=self.t_start if t_transient is None else float(t_transient),
            t_end=self.t_start + self.elapsed, method=method, contraction_rate=float(rate),
            exponent_sum=float(np.sum(lam)), periods=self.periods, blocks=nb if nb >= 2 else 0,
            stopped_early=stopped_early, contact_phases=self.contact_phases, extra=extra or {},
            engine=engine, collapsed=collapsed)


# ------------------------------------------------------------- the QR loop --

def lyapunov_spectrum(engine, *, method: str | None = None, t_transient: float | None = None,
                      t_end: float | None = None, x0=None, t0: float | None = None,
                      stop_stderr: float | None = None, blocks: int = 20, min_periods: int = 200,
                      progress: bool = False, history_points: int = 2000, eps: float = 1e-7,
                      scheme: str = "forward") -> Spectrum:
    """Lyapunov spectrum of ``engine``'s scenario (Section 4), by either tangent map.

    Integrates from (x0, t0) (default: the scenario's initial state) through the
    transient to ``t_transient`` without the tangent part, then propagates the
    tangent map over one forcing period at a time from an orthonormal Q,
    re-orthonormalising by QR, up to ``t_end`` (both default to the scenario's
    ``[lyapunov]`` table; absolute non-dimensional times).  With ``stop_stderr``
    (nats) the run stops once every standard error is below it (checked every 50
    periods after ``min_periods``).

    method: 'variational', 'perturbation' or None (the best the engine declares,
    :func:`mbxval.engines.spectrum_method`); eps, scheme: of the perturbation method.
    Returns a :class:`Spectrum`; raises :class:`SimulationError` naming the period if
    the run stops (impact accumulation, non-finite state).
    """
    sc = engine.scenario
    t0 = sc.t0 if t0 is None else float(t0)
    t_transient = sc.lyapunov.t_transient if t_transient is None else float(t_transient)
    t_end = sc.lyapunov.t_end if t_end is None else float(t_end)
    if not (t0 <= t_transient < t_end):
        raise ValueError(f"t_end: need t0 <= t_transient < t_end, got {t0}, {t_transient}, {t_end}")
    period = sc.period
    n_periods = max(1, int(round((t_end - t_transient) / period)))
    flow = engine.tangent(sc.x0 if x0 is None else x0, t0, method=method, eps=eps, scheme=scheme)
    bar = tqdm(total=n_periods, desc=f"lyapunov {engine.name} ({flow.method})", unit="period",
               disable=None if progress else True, leave=False)
    try:
        while flow.t < t_transient:
            try:
                flow.advance(min(t_transient, flow.t + 100 * period))
            except SimulationError as exc:
                raise RunStopped(f"lyapunov: transient stopped: {exc}", _status(exc)) from None
        acc = SpectrumAccumulator(flow.t, history_points=history_points)
        q = np.eye(6)
        start = flow.t
        stopped = False
        mismatched = 0
        with np.errstate(divide="ignore"):
            for k in range(n_periods):
                clock.check(f"at period {k + 1} of {n_periods} of the spectrum", flow.t)
                try:
                    step = flow.advance(start + (k + 1) * period, q)
                except SimulationError as exc:
                    raise RunStopped(f"lyapunov: run stopped at period {k + 1}: {exc}",
                                     _status(exc)) from None
                mismatched += int(step.mismatched)
                q, r = qr_positive(step.phi)
                acc.add(np.log(r), period, impacts=step.impacts, divergence=step.divergence,
                        contact_phases=step.contact_phases,
                        max_held=getattr(step, "max_held", None))
                bar.update()
                if k % 50 == 49:
                    bar.set_postfix_str(f"λ1 = {acc.estimate().max():.5f} nats")
                    if acc.should_stop(stop_stderr, blocks=blocks, min_periods=min_periods):
                        stopped = True
                        break
    finally:
        bar.close()
    extra = dict(flow.describe())
    if flow.method == "perturbation":
        extra["mismatched_periods"] = mismatched
    return acc.result(method=flow.method, t_transient=t_transient, blocks=blocks,
                      e=sc.params.e if flow.method == "variational" else None,
                      stopped_early=stopped, extra=extra, engine=engine.name)


def _status(exc):
    return getattr(exc, "status", None)


def compare_spectra(ref: Spectrum, other: Spectrum, *, floor: float = 1e-4) -> dict:
    """Per exponent difference in combined error bars; shapes (k,).

    sigma_i = |λ_i − λ'_i| / sqrt(max(σ_i, floor)² + max(σ'_i, floor)²); a missing
    (nan) error bar counts as ``floor``; equal exponents (also both -inf) give 0.
    """
    k = min(ref.exponents.size, other.exponents.size)
    if k == 0:
        raise ValueError("compare_spectra: an empty spectrum")
    a, b = ref.exponents[:k], other.exponents[:k]
    sa = np.maximum(np.nan_to_num(ref.stderr[:k], nan=0.0), floor)
    sb = np.maximum(np.nan_to_num(other.stderr[:k], nan=0.0), floor)
    with np.errstate(invalid="ignore"):
        sigma = np.abs(a - b) / np.sqrt(sa**2 + sb**2)
    sigma[a == b] = 0.0                     # also both -inf (a persistent-contact window)
    sigma[np.isnan(sigma)] = np.inf         # one finite, one not: no agreement
    return {"difference": (b - a).tolist(), "sigma": sigma.tolist(), "max_sigma": float(sigma.max()),
            "worst_index": int(np.argmax(sigma)) + 1, "reference": ref.to_dict(),
            "engine": other.to_dict()}
