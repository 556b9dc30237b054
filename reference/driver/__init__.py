"""The reference engine's own driver: CasADi-generated C with a hand-written event loop.

:mod:`.compiled` generates and compiles the C (``solver.c`` is the loop, ``contact.c``
its contact rule), :mod:`.flow` drives it from Python (:class:`~.flow.Flow`: a
trajectory advanced span by span, optionally with its variational matrix),
:mod:`.oracle` solves the same problem independently (scipy's DOP853 with terminal
events) as the yardstick of tests and of ``mbxval bench``.
"""
