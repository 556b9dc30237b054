"""Shared fixtures and markers.

Markers: ``slow`` (more than a few seconds; `-m "not slow"` skips them), ``tight`` (asserts a
tolerance below 1e-6 on a computed result: CI runs ``-m tight`` a second time with the reference
built portably, ``MBXVAL_CFLAGS`` without ``-march=native`` and with ``-ffp-contract=off``, and
``OPENBLAS_CORETYPE=Prescott``; both passes must pass), and one per engine family of the registry
(``exudyn``, ``pinocchio``, ``mujoco``, ``drake``, ``pybullet``, ``siconos``, and any plug-in's)
on tests that need it; such a test is skipped, with the reason and the install command, when
the family's library is unavailable here (Siconos: when the system Python cannot import it).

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

import pytest


def _families() -> dict[str, str]:
    """Engine family (a marker) -> an engine of it, from the registry: every registered engine
    that declares a family (``probe_family``), plug-ins included."""
    from mbxval.engines import engine_classes
    out: dict[str, str] = {}
    for name, cls in engine_classes().items():
        if cls.probe_family:
            out.setdefault(cls.probe_family, name)
    return out


FAMILIES = _families()


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: takes more than a few seconds")
    config.addinivalue_line("markers", "tight: asserts a tolerance below 1e-6: run again with the reference "
                            "built portably")
    for family in FAMILIES:
        config.addinivalue_line("markers", f"{family}: needs the {family} engine library")


def pytest_collection_modifyitems(config, items):
    """A test marked with an engine family is skipped, with the reason and the install command,
    where that family's library is unavailable (asked only for the families collected)."""
    from mbxval.engines import unavailable_reason
    used = {f for item in items for f in FAMILIES if item.get_closest_marker(f) is not None}
    missing = {f: unavailable_reason(FAMILIES[f]) for f in used}
    for item in items:
        for family, why in missing.items():
            if why and item.get_closest_marker(family) is not None:
                item.add_marker(pytest.mark.skip(reason=f"the {family} library is unavailable: {why}"))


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
