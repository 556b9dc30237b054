"""Shared fixtures and markers.

Markers: ``slow`` (more than a few seconds; `-m "not slow"` skips them), and one per optional
engine library -- ``exudyn``, ``pinocchio``, ``mujoco``, ``drake``, ``pybullet`` -- on tests that need it;
such a test is skipped, with the reason, when its library is not installed.
"""
from __future__ import annotations

import importlib.util

import pytest

#: marker -> importable module of the engine library it needs
ENGINE_LIBRARIES = {"exudyn": "exudyn", "pinocchio": "pinocchio", "mujoco": "mujoco",
                    "drake": "pydrake", "pybullet": "pybullet"}


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: takes more than a few seconds")
    for name in ENGINE_LIBRARIES:
        config.addinivalue_line("markers", f"{name}: needs the {name} engine library")


def pytest_collection_modifyitems(config, items):
    missing = {m: importlib.util.find_spec(mod) is None for m, mod in ENGINE_LIBRARIES.items()}
    for item in items:
        for marker, absent in missing.items():
            if absent and marker in item.keywords:
                item.add_marker(pytest.mark.skip(reason=f"the {marker} library is not installed"))


@pytest.fixture(scope="session")
def report_profile_text() -> str:
    """A two-check profile (a physical wall case and a smooth case with spectra and Table 1)
    for the tests of `mbxval report`."""
    return """
description = "test profile"

[tolerances]
state_tol = 1e-5
impact_time_tol = 1e-5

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
