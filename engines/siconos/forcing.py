"""The forcing as the Siconos dynamical system's parameters z: not compiled into the plugins
(:mod:`.plugins`), so that one library serves every q1 and ω1 of a continuation; the ``fext``
plugin (:mod:`.equations`) reads them, every run request carries them (:mod:`.engine`)."""
from __future__ import annotations

__all__ = ["FORCING_Z", "forcing_z"]

#: the DS's parameters z, read by the ``fext`` plugin: the forcing's amplitude q̄1 and
#: frequency ω̄1 (physical units)
FORCING_Z = ("forcing_amplitude", "forcing_frequency")


def forcing_z(physical) -> list[float]:
    """The DS's parameters z of ``physical``, in the order of :data:`FORCING_Z`."""
    return [float(getattr(physical, name)) for name in FORCING_Z]
