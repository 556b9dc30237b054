"""The engine protocol: build from a scenario, simulate to a :class:`Result`.

An engine is a solver for a :class:`~mbxval.reference.scenario.Scenario`.  The
base class keeps the bookkeeping (output grid, wall time, provenance, error
wrapping) so an engine writes only :meth:`Engine._simulate_impl`; analysis code
(the perturbation spectrum, sweeps, comparisons) asks :attr:`capabilities`
and never tests an engine's name.

States handed to and returned by an engine are always non-dimensional
(x = (ψ, dψ/dt), shape (6,), time t = α1 τ), whatever the engine integrates
internally.
"""
from __future__ import annotations

import abc
import math
import time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from mbxval.reference.results import (ContactPhase, EngineError, Impact, Result,
                                      SimulationError, Status)
from mbxval.reference.scenario import Scenario

__all__ = ["Capabilities", "Engine", "RawRun", "output_grid"]


@dataclass(frozen=True)
class Capabilities:
    """What an engine supports.

    contact: wall models, from {'rigid', 'penalty'} ('rigid': event-driven
        generalised Newton rule, Eq. 22-23); integrators: names accepted by the
        ``integrator`` option; spectra: {'variational', 'perturbation'};
        restart: can :meth:`Engine.advance` from an arbitrary state (what the
        perturbation spectrum needs); persistent_contact: holds a resting
        point on the wall as a bilateral constraint instead of rattling.
    """

    contact: tuple[str, ...] = ("rigid",)
    integrators: tuple[str, ...] = ()
    spectra: tuple[str, ...] = ("perturbation",)
    restart: bool = True
    persistent_contact: bool = False
    coordinates: str = "minimal"
    time: str = "physical"  # the clock the engine integrates in

    def to_dict(self) -> dict:
        return {"contact": list(self.contact), "integrators": list(self.integrators),
                "spectra": list(self.spectra), "restart": self.restart,
                "persistent_contact": self.persistent_contact,
                "coordinates": self.coordinates, "time": self.time}


@dataclass
class RawRun:
    """What :meth:`Engine._simulate_impl` returns (non-dimensional)."""

    t: np.ndarray
    x: np.ndarray
    t_final: float
    x_final: np.ndarray
    impacts: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    stats: dict = field(default_factory=dict)
    status: Status = Status.SUCCESS
    message: str = ""


def output_grid(t0: float, t_end: float, dt_out: float) -> np.ndarray:
    """t0, t0 + dt_out, ..., up to t_end inclusive (t_end always last); shape (n,)."""
    if dt_out <= 0:
        return np.array([t0, t_end])
    n = int(math.floor((t_end - t0) / dt_out + 1e-9))
    grid = t0 + dt_out * np.arange(n + 1)
    if t_end - grid[-1] > 1e-9 * max(1.0, abs(t_end)):
        grid = np.append(grid, t_end)
    else:  # the last point is t_end up to rounding: make it exactly t_end
        grid[-1] = t_end
    return grid


class Engine(abc.ABC):
    """Base class of every engine.

    Subclasses set ``name`` and ``capabilities``, build their model in
    ``__init__(scenario, **options)`` (calling ``super().__init__``) and write
    :meth:`_simulate_impl`.
    """

    name: ClassVar[str] = "engine"
    capabilities: ClassVar[Capabilities] = Capabilities()

    def __init__(self, scenario: Scenario, **options):
        self.scenario = scenario
        self.options = dict(options)

    # -- declared by each engine -------------------------------------------
    @classmethod
    @abc.abstractmethod
    def version(cls) -> str:
        """Version string of the engine's underlying library."""

    @abc.abstractmethod
    def _simulate_impl(self, x0: np.ndarray, t0: float, grid: np.ndarray, t_end: float) -> RawRun:
        """Integrate from (x0, t0) to t_end, sampling on ``grid`` (shape (n,))."""

    # -- shared bookkeeping --------------------------------------------------
    def simulate(self, *, t_end: float | None = None, dt_out: float | None = None,
                 x0=None, t0: float | None = None) -> Result:
        """Run the scenario (or from ``x0`` at ``t0``) and return a frozen :class:`Result`."""
        sc = self.scenario
        x0 = np.array(sc.x0 if x0 is None else x0, dtype=float)
        t0 = sc.t0 if t0 is None else float(t0)
        t_end = sc.run.t_end if t_end is None else float(t_end)
        dt_out = sc.run.dt_out if dt_out is None else float(dt_out)
        if x0.shape != (6,) or not np.all(np.isfinite(x0)):
            raise SimulationError(f"{self.name}: initial state must be 6 finite numbers, got {x0}")
        grid = output_grid(t0, t_end, dt_out)
        start = time.perf_counter()
        try:
            raw = self._simulate_impl(x0, t0, grid, t_end)
        except (SimulationError, EngineError):
            raise
        except Exception as exc:  # an engine failing mid-run
            raise EngineError(f"engine {self.name} failed on scenario {sc.name!r}: "
                              f"{type(exc).__name__}: {exc}") from exc
        wall = time.perf_counter() - start
        stats = dict(raw.stats)
        stats.setdefault("impacts", len(raw.impacts))
        stats["wall_time"] = wall
        return Result(
            engine=self.name, t=np.asarray(raw.t, float), x=np.asarray(raw.x, float).reshape(-1, 6),
            impacts=tuple(raw.impacts), contacts=tuple(raw.contacts), t_final=float(raw.t_final),
            x_final=np.asarray(raw.x_final, float), status=raw.status, message=raw.message,
            stats=stats, provenance={"engine": self.name, "version": self.version(),
                                     "options": {k: v for k, v in self.options.items()
                                                 if isinstance(v, (int, float, str, bool))}},
        )

    def advance(self, x: np.ndarray, t0: float, t1: float) -> np.ndarray:
        """The state at t1 of the trajectory through (x, t0); shape (6,).

        The restart primitive of the perturbation spectrum: each call starts
        afresh from ``x`` and goes through its own impacts.
        """
        raw = self._simulate_impl(np.asarray(x, float), float(t0), np.array([float(t1)]), float(t1))
        if not raw.status.ok:
            raise SimulationError(f"{self.name}: {raw.message or raw.status.message}")
        return np.asarray(raw.x_final, float)

    def lyapunov(self, **kwargs):
        """Variational spectrum, where ``'variational' in capabilities.spectra``."""
        raise NotImplementedError(f"engine {self.name} has no variational spectrum; "
                                  "use mbxval.comparisons.spectrum.perturbation_spectrum")

    @classmethod
    def describe(cls) -> dict:
        try:
            version = cls.version()
        except Exception as exc:  # library missing
            version = f"unavailable ({exc})"
        return {"name": cls.name, "version": version, "capabilities": cls.capabilities.to_dict(),
                "doc": (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""}
