"""Drake engines: the chain as a Drake ``MultibodyPlant`` with compliant point contact, continuous
(error-controlled integrators, witness functions) or discrete (Drake's contact solver); see
:mod:`.engine`.  The module imports without Drake; the engines then report it as missing."""
from .engine import DrakeDiscreteEngine, DrakeEngine

__all__ = ["DrakeEngine", "DrakeDiscreteEngine"]
