"""The section machinery every attractor study shares: Poincaré sections of a run (sections), the
classification of what a run settles on (classify), early stopping by recurrence (recurrence),
and the transitions between classified attractors along a parameter (transitions).

Private: the public names are re-exported by :mod:`mbxval.comparisons.studies`.
"""
