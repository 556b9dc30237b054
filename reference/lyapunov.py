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
optional stopping rule and the Kaplan-Yorke dimension; the Jacobian-free
perturbation method (``mbxval.comparisons.spectrum``) uses the same
accumulator so that both methods return the same :class:`Spectrum`.

Sum rule.  Σ λ_i = lim (1/T) ln |det Φ_total| = <tr A> + (ln |det S| per unit
time); with det S = e² at every impact (Eq. 32-33: det G = e² and the rank-one
correction keeps it, see the tests) the time average of the phase-space
contraction rate is (∫ tr A dt + 2 N ln e) / T, which
:attr:`Spectrum.contraction_rate` reports next to :attr:`Spectrum.exponent_sum`.
A persistent-contact phase collapses two directions (its entry map is
singular), so a window containing one has exponents of -inf and a contraction
rate of -inf.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .results import SimulationError

__all__ = ["Spectrum", "SpectrumAccumulator", "qr_positive", "kaplan_yorke", "batch_stderr",
           "variational_spectrum", "UNIT_NATS", "UNIT_BITS"]

UNIT_NATS = "nats per unit non-dimensional time"
UNIT_BITS = "bits per unit non-dimensional time"
LN2 = math.log(2.0)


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

    @property
    def spectrum7(self) -> np.ndarray:
        """(7,) the 7-D spectrum of Eq. 24 (the six plus the trivial 0), descending."""
        return np.sort(np.append(self.exponents, self.trivial_exponent))[::-1]

    @property
    def stderr_bits(self) -> np.ndarray:
        return self.stderr / LN2

    def to_dict(self, *, history: bool = False) -> dict:
        d = {"exponents": self.exponents.tolist(), "exponents_bits": self.exponents_bits.tolist(),
             "stderr": self.stderr.tolist(), "stderr_bits": self.stderr_bits.tolist(),
             "unit": self.unit, "unit_bits": UNIT_BITS,
             "trivial_exponent": self.trivial_exponent, "spectrum7": self.spectrum7.tolist(),
             "kaplan_yorke": self.kaplan_yorke, "impacts": int(self.impacts),
             "t_transient": self.t_transient, "t_end": self.t_end, "method": self.method,
             "contraction_rate": self.contraction_rate, "exponent_sum": self.exponent_sum,
             "periods": self.periods, "blocks": self.blocks, "stopped_early": self.stopped_early,
             "contact_phases": self.contact_phases}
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
            log_det_jumps: float = 0.0, contact_phases: int = 0):
        """One interval: log_r (dim,) = ln diag R, its length dt, impacts and ∫ tr A in it.

        ``log_det_jumps`` is Σ ln|det S| of its impacts (2 ln e each).
        """
        log_r = np.asarray(log_r, dtype=float).reshape(self.dim)
        self._logs.append(log_r)
        self._dts.append(float(dt))
        self._sum += log_r
        self.elapsed += float(dt)
        self.impacts += int(impacts)
        self.contact_phases += int(contact_phases)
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
               e: float | None = None, stopped_early: bool = False, extra: dict | None = None
               ) -> Spectrum:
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
        if self.contact_phases:
            rate = -math.inf
        nb = min(int(blocks), self.periods // 2)
        return Spectrum(
            exponents=lam, exponents_bits=lam / LN2, stderr=se, history_t=np.array(self._hist_t),
            history=hist, kaplan_yorke=kaplan_yorke(np.append(lam, 0.0)), impacts=self.impacts,
            t_transient=self.t_start if t_transient is None else float(t_transient),
            t_end=self.t_start + self.elapsed, method=method, contraction_rate=float(rate),
            exponent_sum=float(np.sum(lam)), periods=self.periods, blocks=nb if nb >= 2 else 0,
            stopped_early=stopped_early, contact_phases=self.contact_phases, extra=extra or {})


# ------------------------------------------------------------ variational --

class _Progress:
    def __init__(self, enabled: bool, label: str, every: float = 2.0):
        self.enabled, self.label, self.every = enabled, label, every
        self.last = time.perf_counter()

    def __call__(self, frac: float, text: str = "", force: bool = False):
        if not self.enabled:
            return
        now = time.perf_counter()
        if force or now - self.last >= self.every:
            self.last = now
            print(f"{self.label}: {100 * frac:5.1f}% {text}", file=sys.stderr, flush=True)


def variational_spectrum(scenario, *, options=None, t_transient: float | None = None,
                         t_end: float | None = None, x0=None, t0: float | None = None,
                         stop_stderr: float | None = None, blocks: int = 20,
                         min_periods: int = 200, progress: bool = False,
                         history_points: int = 2000) -> Spectrum:
    """Lyapunov spectrum from the variational equations with Müller's rule (Section 4).

    Integrates the scenario from (x0, t0) (default: its initial state) through
    the transient to ``t_transient`` without the tangent part, then
    propagates Φ (Eq. 26-27, Φ ← S Φ at impacts, Eq. 32-35) over one forcing
    period at a time from an orthonormal Q, re-orthonormalising by QR, up to
    ``t_end`` (both default to the scenario's ``[lyapunov]`` table; absolute
    non-dimensional times).  With ``stop_stderr`` (nats) the run stops early
    once every standard error is below it (checked after ``min_periods``).

    Returns a :class:`Spectrum` (method 'variational').  Raises
    :class:`~mbxval.reference.results.SimulationError` if the run stops
    (accumulation, non-finite state).
    """
    from .integrator import Flow, IntegratorOptions

    params = scenario.params
    options = options or IntegratorOptions.from_run(scenario.run)
    t0 = scenario.t0 if t0 is None else float(t0)
    t_transient = scenario.lyapunov.t_transient if t_transient is None else float(t_transient)
    t_end = scenario.lyapunov.t_end if t_end is None else float(t_end)
    if not (t0 <= t_transient < t_end):
        raise ValueError(f"t_end: need t0 <= t_transient < t_end, got {t0}, {t_transient}, {t_end}")
    period = 2.0 * math.pi / params.omega1
    n_periods = max(1, int(round((t_end - t_transient) / period)))
    show = _Progress(progress, "lyapunov")

    flow = Flow(params, scenario.x0 if x0 is None else x0, t0, options=options)
    chunk = 100 * period
    while flow.t < t_transient:
        span = flow.advance(min(t_transient, flow.t + chunk))
        if not span.status.ok:
            raise SimulationError(f"lyapunov: transient stopped: {span.message}")
        show(0.0, f"transient t = {flow.t:.6g}")
    vflow = flow
    vflow.enable_variational()
    acc = SpectrumAccumulator(vflow.t, history_points=history_points)
    q = np.eye(6)
    stopped = False
    start = vflow.t
    with np.errstate(divide="ignore"):
        for k in range(n_periods):
            vflow.reset_tangent(q)
            imp0, cp0 = vflow.impacts_total, vflow.stats["contact_phases"]
            span = vflow.advance(start + (k + 1) * period)
            if not span.status.ok:
                raise SimulationError(f"lyapunov: run stopped at period {k + 1}: {span.message}")
            q, r = qr_positive(vflow.phi)
            acc.add(np.log(r), period, impacts=vflow.impacts_total - imp0,
                    divergence=vflow.divergence_integral,
                    contact_phases=vflow.stats["contact_phases"] - cp0)
            if k % 50 == 49:
                show((k + 1) / n_periods, f"t = {vflow.t:.6g}, lambda1 = {acc.estimate().max():.5f} nats")
                if acc.should_stop(stop_stderr, blocks=blocks, min_periods=min_periods):
                    stopped = True
                    break
    show(1.0, "done", force=True)
    return acc.result(method="variational", t_transient=t_transient, blocks=blocks,
                      e=params.e, stopped_early=stopped,
                      extra={"integrator": options.integrator,
                             "steps_per_period": options.steps_per_period,
                             "backend": options.backend})
