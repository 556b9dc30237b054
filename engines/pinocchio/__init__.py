"""Pinocchio engine: the chain as a Pinocchio model (:mod:`.chain`: ABA, frame Jacobians,
contact impulses), its own event loop on scipy's steppers (:mod:`.loop`), the contact rule
(:mod:`.contact`: held sets and simultaneous impacts by enumeration of active sets), the adapter
(:mod:`.engine`) and the model probes of ``mbxval crosscheck`` (:mod:`.probe`)."""
from .chain import PinocchioChain
from .engine import PinocchioEngine

__all__ = ["PinocchioEngine", "PinocchioChain"]
