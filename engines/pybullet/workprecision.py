"""PyBullet's lines of the work-precision study (semi-implicit Euler, velocity-level contact:
defaults and corrected; fields: :class:`mbxval.comparisons.studies.Line`)."""
from ..plumbing import step_sizes

DEFAULTS = (
    dict(label="defaults", param="time_step", values=step_sizes(500, 1000, 2000, 4000),
         quick=step_sizes(1000), scenarios=("impacting",)),
)

CORRECTED = (
    dict(label="corrected", param="time_step", values=step_sizes(250, 500, 1000, 2000, 4000, 8000),
         quick=step_sizes(500, 1000, 2000), expected=1.0),
)
