"""Constructed results for the tests of the comparisons: impacts of a given normal speed and
Result objects around given arrays (no engine runs)."""
from __future__ import annotations

import numpy as np

from mbxval.reference import load_scenario
from mbxval.reference.results import Impact, Result, Status

SC = load_scenario("impacting-periodic")   # identical rods, eta = 2.5
P = SC.params


def impact(t, c, speed=1.0):
    """An impact on constraint c whose normal speed |∇h_c · ψ̇⁻| is ``speed``."""
    psi = np.array([0.5, 0.5, 0.5])
    grad = np.array([1.0, P.lambda2, P.lambda3])[:c] * np.sin(psi[:c])
    dpsi = np.zeros(3)
    dpsi[:c] = -speed * grad / (grad @ grad)
    return Impact(t=t, constraint=c, psi=psi, dpsi_minus=dpsi, dpsi_plus=-dpsi)


def result(t, x, impacts=(), engine="e", contacts=(), status=Status.SUCCESS):
    return Result(engine=engine, t=np.asarray(t, float), x=np.asarray(x, float), impacts=tuple(impacts),
                  t_final=float(t[-1]), x_final=np.asarray(x[-1], float), status=status,
                  contacts=tuple(contacts))
