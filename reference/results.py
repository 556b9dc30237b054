"""Frozen result types shared by every engine (the reference defines the yardstick format).

All times are non-dimensional (t = α1 τ, Eq. 16) and all rates are dψ/dt, so
results of engines that integrate in physical time compare on one clock.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Status", "Impact", "ContactPhase", "Span", "Result", "EngineError", "SimulationError",
           "RunStopped", "STATE_NAMES"]


class EngineError(RuntimeError):
    """An engine failed; the message names the engine and the cause."""


class SimulationError(RuntimeError):
    """A run cannot start or continue (a state that penetrates the wall, non-finite, ...)."""


class RunStopped(SimulationError):
    """A run that had to go on stopped early with a named :class:`Status` (e.g. inside a spectrum)."""

    def __init__(self, message: str, status: Status | None = None):
        super().__init__(message)
        self.status = status if status is not None else Status.ENGINE_FAILURE


class Status(enum.Enum):
    """How a run ended; each member carries its code and its message.

    The codes are the run statuses of every engine; the reference engine's C
    driver uses the same numbers (its header is generated from this enum).
    """

    SUCCESS = (0, "reached t_end")
    IMPACT_ACCUMULATION = (1, "impacts accumulated (Zeno) and persistent contact was not possible")
    NONFINITE = (2, "the state became non-finite")
    MAX_EVENTS = (3, "too many events in one step")
    ENGINE_FAILURE = (8, "the engine failed")
    TIME_LIMIT = (9, "the run reached its wall-clock limit")

    def __init__(self, code: int, message: str):
        self.code = code
        self._message = message

    @property
    def message(self) -> str:
        return self._message

    @property
    def ok(self) -> bool:
        return self is Status.SUCCESS

    @classmethod
    def from_code(cls, code: int) -> Status:
        for member in cls:
            if member.code == code:
                return member
        raise ValueError(f"status code {code!r}: unknown")


@dataclass(frozen=True)
class Impact:
    """One impact: time, constraint (1, 2, 3 as in Eq. 36), velocities (shape (3,))."""

    t: float
    constraint: int
    psi: np.ndarray
    dpsi_minus: np.ndarray
    dpsi_plus: np.ndarray

    def to_dict(self) -> dict:
        return {"t": float(self.t), "constraint": int(self.constraint),
                "psi": [float(v) for v in self.psi],
                "dpsi_minus": [float(v) for v in self.dpsi_minus],
                "dpsi_plus": [float(v) for v in self.dpsi_plus]}


@dataclass(frozen=True)
class ContactPhase:
    """A persistent-contact phase: gap ``constraint`` held at zero on [t_start, t_end].

    ``force_t``, ``force``: samples of the wall's normal force on the point during the
    phase, where the engine exposes it (non-dimensional, units of M1/l1: the multiplier
    Λ of the constraint h_i = 0, whose generalised force is Λ ∇h_i); empty otherwise.
    """

    t_start: float
    t_end: float
    constraint: int
    force_t: tuple = field(default=(), compare=False)
    force: tuple = field(default=(), compare=False)

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start

    def to_dict(self) -> dict:
        d = {"t_start": float(self.t_start), "t_end": float(self.t_end),
             "constraint": int(self.constraint)}
        if self.force:
            d["force_t"] = [float(v) for v in self.force_t]
            d["force"] = [float(v) for v in self.force]
        return d


@dataclass
class Span:
    """What one advance of a trajectory (a flow, see :mod:`mbxval.engines`) produced.

    t (k,), x (k, 6): the samples reached (all requested ones unless the run stopped);
    impacts, contacts: events of this span (a contact phase appears when it ends);
    status, message: Status.SUCCESS or why the run stopped (time, constraint).
    """

    t: np.ndarray
    x: np.ndarray
    impacts: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    status: Status = Status.SUCCESS
    message: str = ""


@dataclass(frozen=True)
class Result:
    """What an engine returns for one scenario.

    Attributes:
        engine: engine name.
        t: sample times, shape (n,), non-dimensional.
        x: samples, shape (n, 6), time-major, columns (ψ1, ψ2, ψ3, ψ̇1, ψ̇2, ψ̇3).
        impacts: impact records in time order.
        contacts: persistent-contact phases.
        t_final, x_final: where the run ended (shape (6,)).
        status: :class:`Status`; ``message`` adds detail (time, constraint).
        stats: counters (steps, rhs evaluations, impacts, ...) and wall_time [s].
        provenance: versions, options.
    """

    engine: str
    t: np.ndarray
    x: np.ndarray
    impacts: tuple[Impact, ...]
    t_final: float
    x_final: np.ndarray
    status: Status = Status.SUCCESS
    message: str = ""
    contacts: tuple[ContactPhase, ...] = ()
    stats: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)

    @property
    def psi(self) -> np.ndarray:
        return self.x[:, :3]

    @property
    def dpsi(self) -> np.ndarray:
        return self.x[:, 3:]

    @property
    def impact_times(self) -> np.ndarray:
        return np.array([i.t for i in self.impacts], dtype=float)

    @property
    def impact_constraints(self) -> np.ndarray:
        return np.array([i.constraint for i in self.impacts], dtype=int)

    def to_dict(self, *, samples: bool = True) -> dict:
        d = {
            "engine": self.engine,
            "time_unit": "non-dimensional (t = alpha1 * tau, Eq. 16)",
            "status": self.status.name,
            "message": self.message or self.status.message,
            "impacts": [i.to_dict() for i in self.impacts],
            "contacts": [c.to_dict() for c in self.contacts],
            "final": {"t": float(self.t_final), "psi": [float(v) for v in self.x_final[:3]],
                      "dpsi": [float(v) for v in self.x_final[3:]]},
            "stats": {k: (float(v) if isinstance(v, (float, np.floating)) else v)
                      for k, v in self.stats.items()},
            "provenance": self.provenance,
        }
        if samples:
            d["t"] = [float(v) for v in self.t]
            d["x"] = [[float(v) for v in row] for row in self.x]
        return d

    def to_xarray(self):
        """The run as an :class:`xarray.Dataset` (NetCDF-writable: ``ds.to_netcdf(path)``).

        * ``x`` (t, state): the samples, ``state`` = :data:`STATE_NAMES` (ψ1 ψ2 ψ3 ψ̇1 ψ̇2 ψ̇3;
          ``ds.x.sel(state="psi1")``), ``t`` non-dimensional; ``x_final`` (state) where the run ended;
        * impacts along ``impact``: ``impact_t``, ``impact_constraint`` (1, 2, 3 of Eq. 36),
          ``impact_psi``, ``impact_dpsi_minus``, ``impact_dpsi_plus`` (impact, joint);
        * contact phases along ``contact``: ``contact_t_start``, ``contact_t_end``,
          ``contact_constraint``; their wall-force samples along ``force_sample``:
          ``contact_force_t``, ``contact_force`` and ``contact_force_phase`` (the phase's index);
        * attrs: ``engine``, ``status`` (its name), ``status_code``, ``message``, ``t_final``,
          ``time_unit``, and ``stats``, ``provenance`` as JSON text.
        """
        import json

        import xarray as xr

        joint = [1, 2, 3]
        imp = self.impacts
        per_impact = lambda f: np.array([f(i) for i in imp], float).reshape(len(imp), 3)  # noqa: E731
        phases = self.contacts
        f_phase = np.array([k for k, c in enumerate(phases) for _ in c.force], int)
        data = {
            "x": (("t", "state"), np.asarray(self.x, float).reshape(-1, 6)),
            "x_final": ("state", np.asarray(self.x_final, float)),
            "impact_t": ("impact", np.array([i.t for i in imp], float)),
            "impact_constraint": ("impact", np.array([i.constraint for i in imp], int)),
            "impact_psi": (("impact", "joint"), per_impact(lambda i: i.psi)),
            "impact_dpsi_minus": (("impact", "joint"), per_impact(lambda i: i.dpsi_minus)),
            "impact_dpsi_plus": (("impact", "joint"), per_impact(lambda i: i.dpsi_plus)),
            "contact_t_start": ("contact", np.array([c.t_start for c in phases], float)),
            "contact_t_end": ("contact", np.array([c.t_end for c in phases], float)),
            "contact_constraint": ("contact", np.array([c.constraint for c in phases], int)),
            "contact_force_t": ("force_sample", np.array([v for c in phases for v in c.force_t], float)),
            "contact_force": ("force_sample", np.array([v for c in phases for v in c.force], float)),
            "contact_force_phase": ("force_sample", f_phase),
        }
        unit = "non-dimensional (t = alpha1 * tau, Eq. 16)"
        ds = xr.Dataset(data, coords={"t": np.asarray(self.t, float), "state": list(STATE_NAMES),
                                      "joint": joint},
                        attrs={"engine": self.engine, "status": self.status.name,
                               "status_code": self.status.code, "message": self.message or self.status.message,
                               "t_final": float(self.t_final), "time_unit": unit,
                               "stats": json.dumps(self.stats, default=_json_default),
                               "provenance": json.dumps(self.provenance, default=_json_default)})
        ds["t"].attrs["units"] = unit
        ds["x"].attrs["long_name"] = "state (psi: absolute angles [rad], dpsi: d psi / dt)"
        ds["contact_force"].attrs["long_name"] = "wall's normal force (units of M1/l1)"
        return ds


#: the names of a state's components, in the order of ``Result.x``'s columns (as the studies
#: and figures name them: ψ1 ψ2 ψ3, then their rates ψ̇ = dψ/dt)
STATE_NAMES = ("psi1", "psi2", "psi3", "dpsi1", "dpsi2", "dpsi3")


def _json_default(v):
    """NumPy scalars and arrays (and anything else, as text) for :func:`json.dumps`."""
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)
