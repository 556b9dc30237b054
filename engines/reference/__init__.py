"""The reference engine: the hand-derived model on its own compiled event-driven driver.

:mod:`.compiled` generates the model's C with CasADi and compiles it with the driver
(``solver.c`` the event loop and integrators, ``contact.c`` its contact rule);
:mod:`.flow` drives that library from Python (:class:`~.flow.Flow`: a trajectory advanced
span by span, optionally with its variational matrix); :mod:`.engine` is the adapter on
the engine seam.  The independent oracle the tests hold it against (scipy's DOP853 with
terminal events) lives with the tests (``tests/oracle.py``).
"""
from .engine import ARITHMETIC_VARIANTS, CONVERGED, CONVERGED_CHECK, ReferenceEngine

__all__ = ["ReferenceEngine", "CONVERGED", "CONVERGED_CHECK", "ARITHMETIC_VARIANTS"]
