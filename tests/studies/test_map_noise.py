"""A period map's noise (``map_noise``) and what shooting on it may ask (``noise_settings``):
the rules, the reference's smooth map keeping the defaults, and an error-controlled engine's
noise following its own accuracy.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mbxval.comparisons import studies
from mbxval.comparisons.studies.continuation.orbits import (
    TANGENT_CURVATURE,
    PeriodMaps,
    map_noise,
    noise_settings,
)
from mbxval.comparisons.studies.dynamics import TRANSITIONS
from mbxval.comparisons.studies.dynamics.transitions import reference_orbit
from mbxval.engines import available_engines

BLUE = next(t for t in TRANSITIONS if t.key == "blue NS")


def _bound(eps, noise):
    """The central perturbation tangent's error bound ε²/6 |∂³P| + δ/ε (``OrbitSettings``)."""
    return eps * eps / 6.0 * TANGENT_CURVATURE + noise / eps


@settings(max_examples=60, deadline=None)
@given(st.floats(min_value=0.0, max_value=1e-5, allow_nan=False))
def test_noise_settings_raise_to_what_the_noise_allows_and_never_lower(noise):
    base = studies.OrbitSettings()
    s = noise_settings(base, noise)
    assert s.newton_tol >= base.newton_tol and s.newton_tol >= 2.0 * noise
    assert s.tangent_eps >= base.tangent_eps
    assert (s.rtol, s.newton_max, s.tangent_scheme) == (base.rtol, base.newton_max, base.tangent_scheme)
    if s.tangent_eps > base.tangent_eps:     # the derived step: the bound's minimum
        for f in (0.8, 1.25):
            assert _bound(s.tangent_eps, noise) < _bound(f * s.tangent_eps, noise)
    else:                                     # the default is already past the minimum
        assert (3.0 * noise / TANGENT_CURVATURE) ** (1 / 3) <= base.tangent_eps


@pytest.mark.parametrize("bad", [-1e-9, math.nan, math.inf])
def test_noise_settings_reject_a_bad_noise(bad):
    with pytest.raises(ValueError, match="noise"):
        noise_settings(studies.OrbitSettings(), bad)


@pytest.mark.parametrize("bad", [-1e-9, math.nan, math.inf, "1e-9"])
def test_a_continuations_noise_is_checked(bad):
    with pytest.raises(ValueError, match="noise"):
        studies.ContinuationSettings(noise=bad)


@pytest.fixture(scope="module")
def blue():
    from mbxval.reference import load_scenario
    sc = load_scenario(BLUE.seed).with_params(q1=BLUE.start)
    return sc, np.asarray(reference_orbit(BLUE)["state"], float)


def test_the_references_map_is_smooth_enough_for_the_defaults(blue):
    """DOPRI5 at rtol 1e-12 on the reference: its noise leaves Newton's tolerance and the
    tangent's step where ``OrbitSettings`` derives them (a smooth map: no step of the probe
    sees a jump)."""
    sc, x = blue
    base = studies.OrbitSettings()
    noise = map_noise(sc.params, x, 1, base, maps=PeriodMaps(sc, "reference"))
    print(f"reference map noise {noise:.2e}")
    assert noise_settings(base, noise) == base
    # the reference's variational tangent differences nothing: its shooting is not probed
    assert studies.probed_settings(base, sc.params, x, 1, maps=PeriodMaps(sc, "reference")) \
        == (base, None)


@pytest.mark.skipif("drake" not in available_engines(), reason="needs Drake (pip install drake)")
def test_an_error_controlled_maps_noise_follows_its_accuracy(blue):
    """Drake's runge_kutta5 on blue's period map at accuracies 1e-7 and 1e-9 (stiffness 1e8):
    its accepted steps change with the start, so the map's noise is its error control's, not
    the probe's step: it falls with the accuracy at an order between 1/2 and 3/2 over the two
    decades (measured ~0.8 from 1e-10 to 1e-12, ``DrakeEngine.dynamics_options``) and stays
    far above the reference's smooth map (below 5e-11, the previous test)."""
    sc, x = blue
    base = studies.OrbitSettings()
    noise = {}
    for acc in (1e-7, 1e-9):
        maps = PeriodMaps(sc, "drake", {"integrator": "runge_kutta5", "accuracy": acc,
                                        "stiffness": 1e8})
        noise[acc] = map_noise(sc.params, x, 1, base, maps=maps)
    order = math.log10(noise[1e-7] / noise[1e-9]) / 2.0
    print(f"drake map noise {noise}, order {order:.2f}")
    assert 0.5 < order < 1.5
    assert noise[1e-9] > 100 * 5e-11

