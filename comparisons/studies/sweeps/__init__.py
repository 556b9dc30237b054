"""The brute-force studies on the section: bifurcation diagrams by sweeping a parameter
(bifurcation, Fig. 4), basins of attraction on a grid of initial states (basins, Figs. 5a, 6a),
Poincaré maps and the exponent against the step (poincare, Figs. 5-8).

Private: the public names are re-exported by :mod:`mbxval.comparisons.studies`.
"""
