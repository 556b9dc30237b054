"""Shared fixtures and markers.

Markers: ``slow`` (more than a few seconds; `-m "not slow"` skips them), and one per optional
engine library -- ``exudyn``, ``pinocchio``, ``mujoco``, ``drake``, ``pybullet``, ``siconos`` -- on tests that
need it; such a test is skipped, with the reason, when its library is not installed (Siconos:
when the system Python cannot import it, with the install command).
"""
from __future__ import annotations

import importlib.util

import pytest

#: marker -> importable module of the engine library it needs
ENGINE_LIBRARIES = {"exudyn": "exudyn", "pinocchio": "pinocchio", "mujoco": "mujoco",
                    "drake": "pydrake", "pybullet": "pybullet"}


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: takes more than a few seconds")
    for name in (*ENGINE_LIBRARIES, "siconos"):
        config.addinivalue_line("markers", f"{name}: needs the {name} engine library")


def _siconos_missing() -> str | None:
    """Why Siconos cannot be used here (it lives under the system Python, not in this one)."""
    from mbxval.engines.siconos.client import siconos_version
    try:
        siconos_version()
    except ImportError as exc:
        return str(exc)
    return None


def pytest_collection_modifyitems(config, items):
    missing = {m: (f"the {m} library is not installed" if importlib.util.find_spec(mod) is None else None)
               for m, mod in ENGINE_LIBRARIES.items()}
    siconos = [item for item in items if item.get_closest_marker("siconos") is not None]
    why_siconos = _siconos_missing() if siconos else None
    for item in items:
        for marker, why in missing.items():
            if why and marker in item.keywords:
                item.add_marker(pytest.mark.skip(reason=why))
    for item in siconos if why_siconos else ():
        item.add_marker(pytest.mark.skip(reason=why_siconos))


@pytest.fixture(scope="session")
def report_profile_text() -> str:
    """A two-check profile (a physical wall case and a smooth case with spectra and Table 1)
    for the tests of `mbxval report`."""
    return """
description = "test profile"

[[check]]
name = "walls"
scenario = "unequal-rods"
set = ["run.t_end=3"]
engines = ["pinocchio"]

[[check]]
name = "spectra"
scenario = "smooth"
set = ["run.t_end=6"]
engines = ["pinocchio"]
spectra = true
spectrum = { t_transient = 0.0, t_end = 25.2 }
table1 = "5d"
"""
