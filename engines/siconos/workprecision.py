"""Siconos' lines of the work-precision study (event-driven LSODAR over rtol; Moreau-Jean
time-stepping over the step; fields: :class:`mbxval.comparisons.studies.Line`)."""
from ..plumbing import DECADES, steps

EVENT_DRIVEN = (
    dict(label="lsodar", param="rtol", values=DECADES[:7], quick=(1e-6, 1e-9),
         fixed={"integrator": "lsodar"}, cost="tol5"),
)

MOREAU_JEAN = (
    dict(label="moreau-jean", param="steps_per_period", values=steps(250, 500, 1000, 2000, 4000, 8000),
         quick=steps(500, 1000, 2000), fixed={"integrator": "moreau-jean"}, expected=1.0),
)
