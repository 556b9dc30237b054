"""The reference engine's lines of the work-precision study (see
:class:`mbxval.comparisons.studies.Line` for the fields)."""
from ..plumbing import DECADES, step_sizes, steps

LINES = (
    dict(label="rk4", param="steps_per_period", values=steps(125, 250, 500, 1000, 2000, 4000, 8000, 16000),
         quick=steps(250, 500, 1000, 2000), fixed={"integrator": "rk4"}, expected=4.0,
         hyperchaotic=steps(250, 1000, 4000), spectrum=steps(250, 1000, 4000)),
    dict(label="dopri5", param="rtol", values=DECADES, quick=(1e-5, 1e-8, 1e-11),
         fixed={"integrator": "dopri5"}, cost="tol5", hyperchaotic=(1e-6, 1e-10), spectrum=(1e-6, 1e-10)),
    # fixed steps from 2π/200: coarser ones are pre-asymptotic (local slopes 8-9 at 2π/50..2π/200)
    dict(label="dopri5-fixed", param="h", values=step_sizes(200, 280, 400, 560, 800, 1120),
         quick=step_sizes(200, 400, 800), fixed={"integrator": "dopri5"}, expected=5.0),
)
