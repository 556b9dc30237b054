"""A plug-in engine as a third party would write one: outside mbxval, registered by an entry
point, using only mbxval's public engine seam (``mbxval.engines``).

``demo-pinocchio-rk45`` is a real engine: Pinocchio's rigid-body algorithms and event loop (the
built-in adapter's), run with scipy's RK45 instead of DOP853 by default, under its own name,
colour and work-precision line.  What it exercises is the seam (registration, declarations,
conformance, comparisons), not new mechanics.
"""
from mbxval.engines.pinocchio import PinocchioEngine

__all__ = ["DemoPinocchioRK45"]


class DemoPinocchioRK45(PinocchioEngine):
    """Pinocchio with scipy's RK45 (a plug-in engine of mbxval's tests)."""

    name = "demo-pinocchio-rk45"
    label = "Pinocchio RK45 (plug-in)"
    color = "tab:gray"
    default_integrator = "rk45"
    work_precision = (dict(label="rk45", param="rtol", values=(1e-5, 1e-7, 1e-9), quick=(1e-5, 1e-7),
                           fixed={"integrator": "rk45"}, cost="tol5"),)
    findings = {}

    def __init__(self, scenario, **options):
        options.setdefault("integrator", "rk45")
        super().__init__(scenario, **options)
