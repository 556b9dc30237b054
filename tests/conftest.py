"""Shared fixtures and markers.

Markers: ``slow`` (more than a few seconds; `-m "not slow"` skips them), ``tight`` (asserts a
tolerance below 1e-6 on a computed result: CI runs ``-m tight`` a second time with the reference
built portably, ``MBXVAL_CFLAGS`` without ``-march=native`` and with ``-ffp-contract=off``, and
``OPENBLAS_CORETYPE=Prescott``; both passes must pass), and one per optional engine library --
``exudyn``, ``pinocchio``, ``mujoco``, ``drake``, ``pybullet``, ``siconos`` -- on tests that need it;
such a test is skipped, with the reason, when its library is not installed (Siconos: when the
system Python cannot import it, with the install command).

Kinds of tolerance in the tests (each assertion says which it is):

* round-off of an identity evaluated in a few floating-point operations (a mass matrix, an
  impact map at one state): ``k · EPS · scale``, k the order of the operation count (and the
  conditioning); such bounds hold on any CPU;
* agreement of two integrations, or a value after a long run: the two solvers' error laws (a
  self-estimate from a second, finer run, or the law with a measured constant) plus, wherever
  that is below 1e-6 or the run passes impacts that accumulate or graze, the arithmetic floor
  ``FLOOR_SAFETY × arithmetic_spread(...)`` measured at test time on the machine that runs it;
* a convergence order: :func:`order_band` (the fitted order within its 95 % interval widened by
  the ladder's pre-asymptotic bend, a band that must still tell the order from its neighbours).
"""
from __future__ import annotations

import importlib.util

import pytest

#: marker -> importable module of the engine library it needs
ENGINE_LIBRARIES = {"exudyn": "exudyn", "pinocchio": "pinocchio", "mujoco": "mujoco",
                    "drake": "pydrake", "pybullet": "pybullet"}


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: takes more than a few seconds")
    config.addinivalue_line("markers", "tight: asserts a tolerance below 1e-6: run again with the reference "
                            "built portably")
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


from mbxval.comparisons.analysis.calibration import SHARP_BAND, order_band  # noqa: E402 - the one fit


def assert_order(xs, ys, theory: float, what: str = "") -> dict:
    """Assert the order of ``ys`` against ``xs`` is ``theory`` within :func:`order_band` (needs
    three points or more), and that the band is sharp (below :data:`SHARP_BAND`)."""
    b = order_band(xs, ys)
    assert len(ys) >= 3, "an order band needs three points"
    assert b["band"] < SHARP_BAND, f"{what}: band {b['band']:.3g} too wide to tell the order {theory:g} ({b})"
    assert abs(b["order"] - theory) <= b["band"], f"{what}: order {b['order']:.4g}, theory {theory:g} ({b})"
    return b


@pytest.fixture(scope="session")
def orders():
    """:func:`assert_order` for the tests (``orders(xs, ys, theory, what)``)."""
    return assert_order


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
