"""Pinocchio's lines of the work-precision study (ABA + scipy integrators, event-driven rigid
wall; fields: :class:`mbxval.comparisons.studies.Line`)."""
from ..plumbing import DECADES

LINES = (
    dict(label="dop853", param="rtol", values=DECADES, quick=(1e-5, 1e-8, 1e-11),
         fixed={"integrator": "dop853"}, cost="tol8", hyperchaotic=(1e-10,), spectrum=(1e-10,),
         dynamics=(1e-8, 1e-10, 1e-12)),
    dict(label="rk45", param="rtol", values=DECADES[:7], quick=(1e-5, 1e-7),
         fixed={"integrator": "rk45"}, cost="tol5"),
    dict(label="radau", param="rtol", values=DECADES[:7], quick=(1e-5, 1e-7),
         fixed={"integrator": "radau"}, cost="tol5"),
)
