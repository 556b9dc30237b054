"""The dynamics study (``mbxval dynamics``, issue #21): Section 5's transitions on every engine
(:mod:`.transitions`: by continuation where an engine has a usable flow, by sweep where not, a
compliant wall at three stiffnesses with its order of convergence) and the attractors' part
(:mod:`.attractors`: basin fractions of Figs. 5a/6a and Table 1's spectra per engine),
orchestrated by :mod:`.study` into one engine × transition matrix.
"""
from .study import QUICK_SETTINGS, DynamicsResult, DynamicsSettings, dynamics
from .transitions import (
    QUICK,
    TRANSITIONS,
    TransitionSpec,
    convergence_order,
    engine_plan,
    locate,
    reference_orbit,
    transition_spec,
)

__all__ = ["dynamics", "DynamicsResult", "DynamicsSettings", "QUICK_SETTINGS", "TRANSITIONS", "QUICK",
           "TransitionSpec", "transition_spec", "engine_plan", "convergence_order", "locate",
           "reference_orbit"]
