"""PyBullet engines: the chain as a URDF generated from the physical parameters, stepped by
PyBullet (semi-implicit Euler, its velocity-level contact solver) at its defaults
(``pybullet``) and with corrected contact settings (``pybullet-corrected``); see :mod:`.engine`.
The modules import without PyBullet; the engines then report it as missing."""
from .engine import PyBulletCorrectedEngine, PyBulletEngine

__all__ = ["PyBulletEngine", "PyBulletCorrectedEngine"]
