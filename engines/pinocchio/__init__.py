"""Pinocchio engine: the chain as a Pinocchio model (ABA, frame Jacobians, contact impulses)
with its own event loop on scipy's steppers (see :mod:`.engine`)."""
from .engine import PinocchioChain, PinocchioEngine

__all__ = ["PinocchioEngine", "PinocchioChain"]
