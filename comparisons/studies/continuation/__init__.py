"""Periodic orbits continued through impacts: period maps and their monodromy on any engine's
flow and tangent (orbits), pseudo-arclength continuation (arclength, continuation), located
folds, period doublings, Neimark-Sacker points and grazings (located), the transition table of
Section 5 (transition_table), and the records they produce (records).

Private: the public names are re-exported by :mod:`mbxval.comparisons.studies`.
"""
