"""Siconos' model probe for ``mbxval crosscheck`` (:class:`~mbxval.engines.protocol.ModelProbe`).

Everything is computed by Siconos in the worker (``worker_runs.probe``) on the engine's own
model -- the ``LagrangianDS`` with the plugins of :mod:`.equations` in relative angles
θ = T ψ (T = :data:`mbxval.reference.geometry.RELATIVE`), physical time τ = t / α1, SI units -- and only then
mapped to the reference's non-dimensional absolute-angle terms with the scales of Eq. 12-17:

* ``mass_matrix``         Tᵀ M(θ) T / B1                           (``computeMass``, M of Eq. 4)
* ``velocity_terms``      Tᵀ F_gyr(θ, θ') / M1                      (``computeFGyr``, B ψ̇² of Eq. 5)
* ``gravity``             Tᵀ F_int(τ, θ, 0) / M1                    (``computeFInt`` at rest, D of Eq. 7)
* ``bias_forces``         velocity terms plus gravity
* ``generalized_forces``  Tᵀ (F_ext - F_gyr - F_int) / M1           (Eq. 2-8)
* ``accelerations``       T⁻¹ θ'' / α1², θ'' from ``computeRhs``    (ψ̈ of Eq. 2)
* ``gaps``, ``gap_gradients``, ``gap_rates``  y / l1, ∇h T / l1, ẏ / (α1 l1) of the
  ``LagrangianScleronomousR`` s (Eq. 36)
* ``impact``              T⁻¹ v⁺ / α1, v⁺ from the impact LCP solved by Siconos' Lemke solver
  with Siconos' M and ∇h (Eq. 20-23)

Nothing here evaluates the reference model.
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference.geometry import ABSOLUTE as T_ABS
from mbxval.reference.geometry import RELATIVE as T_REL
from mbxval.reference.params import PhysicalParams, scaling

from .connection import Worker, siconos_version
from .forcing import forcing_z
from .plugins import plugin_library

__all__ = ["SiconosProbe", "probes"]


class SiconosProbe:
    """The Siconos model of ``physical`` evaluated in the reference's terms (see the module)."""

    label = "siconos"
    quantities = ("mass_matrix", "velocity_terms", "gravity", "bias_forces", "generalized_forces",
                  "accelerations", "gaps", "gap_gradients", "gap_rates", "impact")
    methods = {"mass_matrix": "LagrangianDS.computeMass", "velocity_terms": "computeFGyr",
               "gravity": "computeFInt at rest", "bias_forces": "computeFGyr + computeFInt at rest",
               "generalized_forces": "fExt - fGyr - fInt", "accelerations": "LagrangianDS.computeRhs",
               "gaps": "LagrangianScleronomousR y", "gap_gradients": "LagrangianScleronomousR jachq",
               "gap_rates": "LagrangianScleronomousR y(1)", "impact": "impact LCP, Lemke"}

    def __init__(self, physical: PhysicalParams):
        sc = scaling(physical)
        self.B1, self.M1, self.alpha, self.l1 = sc.B1, sc.M1, sc.alpha1, sc.l1
        self.physical = physical
        self.library = plugin_library(physical)
        self.worker = Worker("siconos probe")
        self._cache: tuple | None = None

    def _evaluate(self, x, t) -> dict:
        key = (tuple(np.asarray(x, float)), float(t))
        if self._cache is None or self._cache[0] != key:
            x = np.asarray(x, float)
            q, v = (T_REL @ x[:3]).tolist(), (self.alpha * (T_REL @ x[3:])).tolist()
            ph = self.physical
            out = self.worker.call({"op": "probe", "library": self.library, "q": q, "v": v,
                                    "forcing": forcing_z(self.physical),
                                    "tau": float(t) / self.alpha, "wall": math.isfinite(ph.wall_depth),
                                    "restitution": float(ph.restitution)})
            self._cache = (key, {k: np.asarray(val, float) for k, val in out.items()})
        return self._cache[1]

    def evaluate(self, quantity: str, x, t: float, constraint: int = 1) -> np.ndarray:
        if quantity not in self.quantities:
            raise ValueError(f"siconos probe: quantity {quantity!r}: not offered "
                             f"(offered: {', '.join(self.quantities)})")
        d, T, a, l1 = self._evaluate(x, t), T_REL, self.alpha, self.l1
        if quantity == "mass_matrix":
            return T.T @ d["mass"] @ T / self.B1
        if quantity == "velocity_terms":
            return T.T @ d["fgyr"] / self.M1
        if quantity == "gravity":
            return T.T @ d["fint_at_rest"] / self.M1
        if quantity == "bias_forces":
            return T.T @ (d["fgyr"] + d["fint_at_rest"]) / self.M1
        if quantity == "generalized_forces":
            return T.T @ (d["fext"] - d["fgyr"] - d["fint"]) / self.M1
        if quantity == "accelerations":
            return T_ABS @ d["acceleration"] / a**2
        if "gaps" not in d:
            raise ValueError(f"siconos probe: quantity {quantity!r}: the scenario has no wall")
        if quantity == "gaps":
            return d["gaps"] / l1
        if quantity == "gap_gradients":
            return d["gap_jacobians"] @ T / l1
        if quantity == "gap_rates":
            return d["gap_rates"] / (a * l1)
        if constraint not in (1, 2, 3):
            raise ValueError(f"siconos probe: constraint must be 1, 2 or 3, got {constraint!r}")
        return T_ABS @ d["impact"][constraint - 1] / a


def probes(physical: PhysicalParams) -> list[SiconosProbe]:
    """The Siconos model probes of ``physical`` (one); ImportError where Siconos is missing."""
    siconos_version()
    return [SiconosProbe(physical)]
