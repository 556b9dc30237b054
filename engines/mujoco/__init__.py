"""MuJoCo engine: the chain as MJCF generated from the physical parameters, stepped by MuJoCo
(RK4, Euler, implicit, implicitfast) through ``mujoco.rollout``, with MuJoCo's soft contact
mapped from the restitution coefficient (see :mod:`.engine`, :mod:`.contact`)."""
from .engine import MuJoCoEngine, MuJoCoFlow

__all__ = ["MuJoCoEngine", "MuJoCoFlow"]
