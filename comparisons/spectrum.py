"""Lyapunov spectra without Jacobians: perturbed trajectories through their own impacts.

The Jacobian-free counterpart of Müller's rule (Eq. 29-35), written once for
every engine that can restart from a state (``capabilities.restart``): the
tangent map of one forcing period applied to an orthonormal basis Q is
estimated column by column from perturbed copies of the orbit,

    Φ q_j ≈ (φ_T(x + ε q_j) - φ_T(x)) / ε          (forward, 7 trajectories)
    Φ q_j ≈ (φ_T(x + ε q_j) - φ_T(x - ε q_j)) / 2ε  (central, 13 trajectories)

where φ_T is the engine's own flow map over the period (``Engine.advance``),
so each copy meets its own impacts at its own times and the saltation algebra
is never used: agreement with the variational method checks it.  Then QR as
in :mod:`mbxval.reference.lyapunov` (same accumulator, same
:class:`~mbxval.reference.lyapunov.Spectrum`).

Limits: a copy that grazes the wall where the nominal orbit does not (or the
reverse) sees a different number of impacts in that period and the finite
difference of that period is meaningless; such periods are rare on the
paper's attractors and are counted in ``extra["mismatched_periods"]``
(the period is still used: dropping it would bias the estimate).
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np

from mbxval.reference.lyapunov import SpectrumAccumulator, qr_positive

__all__ = ["perturbation_spectrum"]


def perturbation_spectrum(engine, *, t_transient: float | None = None, t_end: float | None = None,
                          x0=None, t0: float | None = None, eps: float = 1e-7,
                          scheme: str = "forward", stop_stderr: float | None = None,
                          blocks: int = 20, min_periods: int = 200, progress: bool = False):
    """Spectrum of ``engine``'s scenario from finite differences of its period map.

    Args:
        engine: any :class:`~mbxval.engines.Engine` with ``capabilities.restart``.
        t_transient, t_end: averaging window (absolute non-dimensional times;
            default: the scenario's ``[lyapunov]`` table).
        x0, t0: start (default: the scenario's initial state).
        eps: perturbation size (non-dimensional state units).
        scheme: 'forward' (7 trajectories per period) or 'central' (13).
        stop_stderr: stop once every standard error is below this (nats).
    Returns:
        :class:`~mbxval.reference.lyapunov.Spectrum` with method 'perturbation'.
    """
    if not engine.capabilities.restart:
        raise ValueError(f"engine {engine.name}: cannot restart from a state, so it has no "
                         "perturbation spectrum")
    if scheme not in ("forward", "central"):
        raise ValueError(f"scheme: expected 'forward' or 'central', got {scheme!r}")
    if not (eps > 0 and math.isfinite(eps)):
        raise ValueError(f"eps: must be a positive number, got {eps}")
    sc = engine.scenario
    period = sc.period
    t0 = sc.t0 if t0 is None else float(t0)
    t_transient = sc.lyapunov.t_transient if t_transient is None else float(t_transient)
    t_end = sc.lyapunov.t_end if t_end is None else float(t_end)
    if not (t0 <= t_transient < t_end):
        raise ValueError(f"t_end: need t0 <= t_transient < t_end, got {t0}, {t_transient}, {t_end}")
    x = np.array(sc.x0 if x0 is None else x0, dtype=float)
    if t_transient > t0:
        x = engine.advance(x, t0, t_transient)
    n_periods = max(1, int(round((t_end - t_transient) / period)))
    acc = SpectrumAccumulator(t_transient)
    q = np.eye(6)
    mismatched = 0
    stopped = False
    last = time.perf_counter()
    for k in range(n_periods):
        ta = t_transient + k * period
        tb = ta + period
        nominal = engine.advance(x, ta, tb)
        cols = np.empty((6, 6))
        for j in range(6):
            plus = engine.advance(x + eps * q[:, j], ta, tb)
            if scheme == "central":
                minus = engine.advance(x - eps * q[:, j], ta, tb)
                cols[:, j] = (plus - minus) / (2 * eps)
            else:
                cols[:, j] = (plus - nominal) / eps
        if np.abs(cols).max() > 1e4:  # a copy met a different impact sequence in this period
            mismatched += 1
        q, r = qr_positive(cols)
        with np.errstate(divide="ignore"):
            acc.add(np.log(r), period)
        x = nominal
        if progress and time.perf_counter() - last > 2.0:
            last = time.perf_counter()
            print(f"lyapunov[{engine.name}, perturbation]: {100 * (k + 1) / n_periods:5.1f}% "
                  f"t = {tb:.6g}, lambda1 = {acc.estimate().max():.5f} nats", file=sys.stderr,
                  flush=True)
        if k % 50 == 49 and acc.should_stop(stop_stderr, blocks=blocks, min_periods=min_periods):
            stopped = True
            break
    return acc.result(method="perturbation", t_transient=t_transient, blocks=blocks,
                      stopped_early=stopped,
                      extra={"engine": engine.name, "eps": eps, "scheme": scheme,
                             "mismatched_periods": mismatched})
