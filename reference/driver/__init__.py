"""The reference engine's own driver: CasADi-generated C with a hand-written event loop.

:mod:`.compiled` generates and compiles the C (``solver.c`` is the loop),
:mod:`.flow` drives it from Python (:class:`~.flow.Flow`: a trajectory advanced
span by span, optionally with its variational matrix).
"""
