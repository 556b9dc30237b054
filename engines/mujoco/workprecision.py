"""MuJoCo's lines of the work-precision study (fixed steps, soft contact from e and a contact
duration T; fields: :class:`mbxval.comparisons.studies.Line`)."""
from ..plumbing import step_sizes, steps

_INTEGRATORS = ("rk4", "euler", "implicit", "implicitfast")
_T = (1e-2, 3e-3, 1e-3)  # contact durations T (soft-wall stiffness ∝ 1/T²)

LINES = (
    *(dict(label=integ, param="timestep", values=step_sizes(250, 500, 1000, 2000, 4000, 8000),
           quick=step_sizes(500, 1000, 2000), fixed={"integrator": integ}, scenarios=("smooth",),
           expected=4.0 if integ == "rk4" else 1.0)
      for integ in _INTEGRATORS),
    *(dict(label=f"{integ} T={T:g}", param="steps_per_contact", values=steps(5, 10, 20, 40),
           quick=steps(10, 20) if (integ == "rk4" and T == 3e-3) else (), scenarios=("impacting",),
           fixed={"integrator": integ, "contact_time": T},
           hyperchaotic=steps(20) if (integ == "rk4" and T == 3e-3) else (),
           spectrum=steps(10) if (integ == "rk4" and T == 1e-2) else ())
      for integ in _INTEGRATORS for T in _T),
    # how the forcing reaches MuJoCo: a zero-order hold of the control limits RK4 to order 1
    dict(label="rk4 forcing=hold", param="timestep", values=step_sizes(250, 500, 1000, 2000, 4000),
         fixed={"integrator": "rk4", "forcing": "hold"}, scenarios=("smooth",), expected=1.0),
    dict(label="rk4 20 steps/contact", param="contact_time", values=(3e-2, 1e-2, 3e-3, 1e-3, 3e-4),
         quick=(1e-2, 3e-3), fixed={"integrator": "rk4", "steps_per_contact": 20},
         scenarios=("impacting",), expected=1.0, order_scenario="paper-q07885-blue", cost="step"),
)
