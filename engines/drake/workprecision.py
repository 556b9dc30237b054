"""Drake's lines of the work-precision study (compliant point contact: continuous
error-controlled, or discrete; fields: :class:`mbxval.comparisons.studies.Line`)."""
from ..plumbing import step_sizes

CONTINUOUS = (
    # resting contact costs explicit schemes steps ∝ the contact's period: fewer values there
    dict(label="runge_kutta3 k=1e6", param="accuracy", values=(1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9),
         quick=(1e-4, 1e-6, 1e-8), fixed={"integrator": "runge_kutta3", "stiffness": 1e6}, cost="tol3",
         hyperchaotic=(1e-4, 1e-6), spectrum=(1e-4,),
         per_scenario={"unequal-rods-collapse": ((1e-3, 1e-4, 1e-5, 1e-6), (1e-4,))}),
    dict(label="runge_kutta5 k=1e6", param="accuracy", values=(1e-4, 1e-6, 1e-8, 1e-10),
         fixed={"integrator": "runge_kutta5", "stiffness": 1e6}, cost="tol5",
         per_scenario={"unequal-rods-collapse": ((1e-4, 1e-6), ())}),
    # Drake's other error-controlled schemes, on smooth flight (error ∝ accuracy)
    *(dict(label=f"{integ} k=1e6", param="accuracy", values=(1e-4, 1e-6, 1e-8),
           fixed={"integrator": integ, "stiffness": 1e6}, scenarios=("smooth",), cost="tol3")
      for integ in ("bogacki_shampine3", "radau3", "implicit_euler")),
    dict(label="runge_kutta3 accuracy=1e-8", param="stiffness", values=(1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10),
         quick=(1e4, 1e6, 1e8), fixed={"integrator": "runge_kutta3", "accuracy": 1e-8},
         scenarios=("paper-q07885-blue",), expected=-0.5, order_scenario="paper-q07885-blue",
         cost="flat"),
    dict(label="runge_kutta3 accuracy=1e-5", param="stiffness", values=(1e4, 1e5, 1e6, 1e7, 1e8),
         quick=(1e4, 1e6), fixed={"integrator": "runge_kutta3", "accuracy": 1e-5},
         scenarios=("unequal-rods-collapse",), cost="sqrtk"),
)

DISCRETE = (
    dict(label="k=1e6", param="time_step", values=step_sizes(250, 500, 1000, 2000, 4000, 8000),
         quick=step_sizes(500, 1000, 2000), fixed={"stiffness": 1e6}, expected=1.0,
         hyperchaotic=step_sizes(2000)),
    dict(label="k=1e4", param="time_step", values=step_sizes(500, 1000, 2000, 4000, 8000, 16000),
         quick=step_sizes(1000, 4000), fixed={"stiffness": 1e4}, scenarios=("impacting",)),
)
