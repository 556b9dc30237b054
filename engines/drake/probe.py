"""Model probes of the Drake engines for ``mbxval crosscheck``: Drake's own computations at a
state, mapped to the reference's non-dimensional absolute-angle terms.

The chain is the engines' (:func:`~.build.add_chain`): a continuous ``MultibodyPlant``
without geometry for the dynamics, and the engines' full diagram (half-space wall and
spheres, :func:`~.build.build_chain`) for the gaps, which come from Drake's geometry
engine as the sphere/half-space signed distance.  At x = (ψ, ψ̇), t the plant gets
q = θ = R ψ (R = :data:`~mbxval.reference.geometry.RELATIVE`), v = α1 R ψ̇, τ = t / α1
and the actuation q̄1 cos(ω̄1 τ).  Drake writes M(q) v̇ + C(q, v) v = τ_g(q) + τ_app, so
(Eq. 2-8, scales of Eq. 12-17):

* mass_matrix      Rᵀ ``CalcMassMatrix`` R / B1                         = M (Eq. 4)
* velocity_terms   Rᵀ ``CalcBiasTerm`` / M1                             = B ψ̇² (Eq. 5)
* gravity          -Rᵀ ``CalcGravityGeneralizedForces`` / M1            = D (Eq. 7, erratum E2)
* bias_forces      the sum of the two                                    = B ψ̇² + D
* generalized_forces  -Rᵀ ``CalcInverseDynamics``(v̇ = 0, force elements + joint damping +
  actuation) / M1                                                        = F - B ψ̇² - C ψ̇ - D
* accelerations    R⁻¹ v̇ / α1² with v̇ from ``EvalTimeDerivatives``      = ψ̈ (Eq. 2)
* acceleration_jacobian  the same on the plant's AutoDiffXd copy: R⁻¹ ∂v̇/∂(q, v) R (1/α1², 1/α1)
* points, point_jacobians  ``CalcPointsPositions`` / l1, x-y rows of
  ``CalcJacobianTranslationalVelocity`` R / l1 (O2, O3, O4)
* gaps             ``ComputeSignedDistancePairClosestPoints``(wall, sphere) / l1 = h (Eq. 36)
* gap_gradients, gap_rates  the y rows: J_y R / l1 = ∇h (Eq. 34), J_y v / (α1 l1) = ḣ

Nothing here evaluates the reference model.
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference.geometry import ABSOLUTE, RELATIVE
from mbxval.reference.params import PhysicalParams, scaling

from .build import build_chain, free_plant, quiet_drake

try:
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
    from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces
except ImportError:  # pragma: no cover - exercised only without drake
    pass

__all__ = ["DrakeProbe", "probes"]

_DYNAMICS = ("mass_matrix", "velocity_terms", "gravity", "bias_forces", "generalized_forces",
             "accelerations", "acceleration_jacobian", "points", "point_jacobians")
_WALL = ("gaps", "gap_gradients", "gap_rates")


class DrakeProbe:
    """The Drake model of ``physical`` evaluated at non-dimensional states (see the module docstring)."""

    label = "drake: MultibodyPlant"

    def __init__(self, physical: PhysicalParams):
        ph = physical
        sc = scaling(ph)
        self.B1, self.M1, self.alpha, self.l1 = sc.B1, sc.M1, sc.alpha1, sc.l1
        self.amplitude, self.omega = ph.forcing_amplitude, ph.forcing_frequency
        self.plant = free_plant(ph)
        self.context = self.plant.CreateDefaultContext()
        self.plant_ad = self.plant.ToAutoDiffXd()
        self.context_ad = self.plant_ad.CreateDefaultContext()
        self.frames = [self.plant.GetBodyByName(f"rod{i + 1}").body_frame() for i in range(3)]
        self.offsets = [np.array([[0.0], [-ph.length[i]], [0.0]]) for i in range(3)]
        self.quantities = _DYNAMICS
        self.wall = None
        if math.isfinite(ph.wall_depth):
            self.wall = build_chain(ph)
            with quiet_drake():
                self.wall_context = self.wall.diagram.CreateDefaultContext()
            self.wall_plant_context = self.wall.plant.GetMyMutableContextFromRoot(self.wall_context)
            self.quantities = _DYNAMICS + _WALL

    # -- Drake at a state --------------------------------------------------------
    def _set(self, x, t):
        x = np.asarray(x, float)
        q, v = RELATIVE @ x[:3], self.alpha * (RELATIVE @ x[3:])
        self.plant.SetPositions(self.context, q)
        self.plant.SetVelocities(self.context, v)
        u = np.array([self.amplitude * math.cos(self.omega * t / self.alpha)])
        self.plant.get_actuation_input_port().FixValue(self.context, u)
        return q, v, u

    def _jacobians(self):
        """Translational Jacobians (3, 3, 3) of O2, O3, O4 w.r.t. v, in world coordinates."""
        W = self.plant.world_frame()
        return np.array([self.plant.CalcJacobianTranslationalVelocity(
            self.context, JacobianWrtVariable.kV, f, p, W, W) for f, p in zip(self.frames, self.offsets)])

    def evaluate(self, quantity: str, x: np.ndarray, t: float, constraint: int = 1) -> np.ndarray:
        if quantity not in self.quantities:
            raise ValueError(f"quantity {quantity!r}: the Drake probe offers {', '.join(self.quantities)}")
        q, v, u = self._set(x, t)
        plant, ctx, R = self.plant, self.context, RELATIVE
        if quantity == "mass_matrix":
            return R.T @ plant.CalcMassMatrix(ctx) @ R / self.B1
        if quantity == "velocity_terms":
            return R.T @ plant.CalcBiasTerm(ctx) / self.M1
        if quantity == "gravity":
            return -R.T @ plant.CalcGravityGeneralizedForces(ctx) / self.M1
        if quantity == "bias_forces":
            return R.T @ (plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx)) / self.M1
        if quantity == "generalized_forces":
            forces = MultibodyForces(plant)
            plant.CalcForceElementsContribution(ctx, forces)  # gravity and joint damping
            forces.mutable_generalized_forces()[:] += plant.MakeActuationMatrix() @ u
            return -R.T @ plant.CalcInverseDynamics(ctx, np.zeros(3), forces) / self.M1
        if quantity == "accelerations":
            vdot = plant.EvalTimeDerivatives(ctx).get_vector().CopyToVector()[3:]
            return ABSOLUTE @ vdot / self.alpha**2
        if quantity == "acceleration_jacobian":
            return self._acceleration_jacobian(q, v, u)
        J = self._jacobians()
        if quantity == "points":
            W = plant.world_frame()
            return np.array([plant.CalcPointsPositions(ctx, f, p, W)[:2, 0]
                             for f, p in zip(self.frames, self.offsets)]) / self.l1
        if quantity == "point_jacobians":
            return np.array([Ji[:2] @ R for Ji in J]) / self.l1
        if quantity == "gap_gradients":
            return J[:, 1, :] @ R / self.l1
        if quantity == "gap_rates":
            return J[:, 1, :] @ v / (self.alpha * self.l1)
        # gaps: Drake's geometry engine, sphere to half-space signed distance
        wall = self.wall
        wall.plant.SetPositions(self.wall_plant_context, q)
        query = wall.plant.get_geometry_query_input_port().Eval(self.wall_plant_context)
        return np.array([query.ComputeSignedDistancePairClosestPoints(wall.wall, s).distance
                         for s in wall.spheres]) / self.l1

    def _acceleration_jacobian(self, q, v, u) -> np.ndarray:
        plant, ctx = self.plant_ad, self.context_ad
        z = InitializeAutoDiff(np.concatenate((q, v)))
        plant.SetPositionsAndVelocities(ctx, z)
        plant.get_actuation_input_port().FixValue(ctx, u)  # no derivative: u depends on t only
        xdot = plant.EvalTimeDerivatives(ctx).get_vector().CopyToVector()
        vdot = xdot[3:]
        grad = ExtractGradient(vdot)  # (3, 6): ∂θ̈/∂(θ, θ̇)
        R, Ri = RELATIVE, ABSOLUTE
        return np.hstack((Ri @ grad[:, :3] @ R / self.alpha**2, Ri @ grad[:, 3:] @ R / self.alpha))


def probes(physical: PhysicalParams) -> list[DrakeProbe]:
    """The Drake engines' model probes for ``physical`` (one: the plant both engines build)."""
    return [DrakeProbe(physical)]
