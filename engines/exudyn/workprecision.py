"""Exudyn's lines of the work-precision study (minimal: KinematicTree; redundant: index-2
trapezoidal; the penalty wall; fields: :class:`mbxval.comparisons.studies.Line`)."""
from ..plumbing import DECADES, steps

MINIMAL = (
    dict(label="rk4", param="steps_per_period", values=steps(250, 500, 1000, 2000, 4000, 8000),
         quick=steps(250, 500, 1000), fixed={"integrator": "rk4"}, expected=4.0,
         hyperchaotic=steps(1000), spectrum=steps(1000)),
    # Exudyn's DOPRI5 steps at most the lattice step 2π/(ω1 steps_per_period): 32 per period
    # lets the tolerance decide (at the scenarios' 1000 every rtol above 1e-10 gives ~1e-11)
    dict(label="dopri5", param="rtol", values=DECADES, quick=(1e-5, 1e-8, 1e-11),
         fixed={"integrator": "dopri5", "steps_per_period": 32}, cost="tol5"),
)

REDUNDANT = (
    dict(label="trapezoidal", param="steps_per_period", values=steps(250, 500, 1000, 2000, 4000, 8000),
         quick=steps(250, 500, 1000), fixed={"integrator": "trapezoidal"}, expected=2.0,
         hyperchaotic=steps(2000), dynamics=steps(500, 1000, 2000)),
)

PENALTY = (
    # through the collapse and rest too (the penalty wall's resting contact: seconds per run)
    dict(label="dopri5", param="stiffness", values=(1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11),
         quick=(1e4, 1e5, 1e6, 1e7), scenarios=("impacting",), expected=-0.5,
         order_scenario="paper-q07885-blue", hyperchaotic=(1e6, 1e8), spectrum=(1e6,), cost="sqrtk",
         dynamics=(1e6, 1e7, 1e8),
         per_scenario={"unequal-rods-collapse": ((1e4, 1e5, 1e6, 1e7, 1e8, 1e9), (1e4, 1e6))}),
    dict(label="dopri5 k=1e8", param="rtol", values=(1e-6, 1e-8, 1e-10, 1e-12),
         fixed={"stiffness": 1e8}, scenarios=("paper-q07885-blue",), cost="tol5"),
)
