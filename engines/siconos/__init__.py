"""Siconos engines: the chain as a Siconos ``LagrangianDS`` with compiled plugins derived here
(:mod:`.equations`, :mod:`.plugins`), Siconos' event-driven and Moreau–Jean schemes run in a
persistent worker under the system Python (:mod:`.worker`, :mod:`.worker_runs`, :mod:`.connection`),
the adapters (:mod:`.engine`) and the model probes of ``mbxval crosscheck`` (:mod:`.probe`)."""
from .engine import SiconosEventDrivenEngine, SiconosMoreauJeanEngine

__all__ = ["SiconosEventDrivenEngine", "SiconosMoreauJeanEngine"]
