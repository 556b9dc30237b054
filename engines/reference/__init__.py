"""The reference engine: the hand-derived model on its compiled event-driven driver."""
from .engine import ARITHMETIC_VARIANTS, CONVERGED, CONVERGED_CHECK, ReferenceEngine

__all__ = ["ReferenceEngine", "CONVERGED", "CONVERGED_CHECK", "ARITHMETIC_VARIANTS"]
