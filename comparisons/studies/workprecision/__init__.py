"""The engine-choice study: the configuration matrix from the engines' own lines (matrix), the
errors of one run (errors), the fitted orders (fits), the text of its README (text), the study
on the sweep machinery (study).

Private: the public names are re-exported by :mod:`mbxval.comparisons.studies`.
"""
