"""What Section 5 of the paper reports for the bifurcation diagram of Fig. 4 (for comparison)."""
from __future__ import annotations

__all__ = ["PAPER_TRANSITIONS", "PAPER_WINDOWS"]

#: Section 5 of the paper: where the branches of Fig. 4 change (q1, decreasing)
PAPER_TRANSITIONS = (
    {"what": "red branch (periodic, impacts) vanishes", "value": 0.788106},
    {"what": "blue branch: periodic -> quasi-periodic", "value": 0.788232},
    {"what": "blue branch: transition to chaos", "value": 0.7715},
    {"what": "blue branch: periodic domain begins", "value": 0.7700},
    {"what": "blue branch: periodic domain ends (hyperchaos below)", "value": 0.7659},
)
#: the narrow periodic windows inside the hyperchaotic range
PAPER_WINDOWS = ((0.7530, 0.7543), (0.7566, 0.7576))
