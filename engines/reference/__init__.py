"""The reference engine: the hand-derived model on its compiled event-driven driver."""
from .engine import ReferenceEngine

__all__ = ["ReferenceEngine"]
