"""Exudyn engines: minimal coordinates (KinematicTree), redundant coordinates (RigidBody2D +
joints) and a compliant (penalty) wall, each on Exudyn's own solvers (see :mod:`.engines`)."""
from .engines import ExudynMinimalEngine, ExudynPenaltyEngine, ExudynRedundantEngine

__all__ = ["ExudynMinimalEngine", "ExudynRedundantEngine", "ExudynPenaltyEngine"]
