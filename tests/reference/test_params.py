"""Conversion physical <-> non-dimensional (Eq. 9-18, 37-39) and parameter validation.

Every value compared here is a closed formula of a few operations on the parameters (Eq. 9-18),
so they agree to round-off: FEW = 16 EPS relative for one formula, ROUND_TRIP = 64 EPS for a
realisation and its conversion back (square roots and quotients, ~50 operations); any CPU
rounds within these.
"""
import math

import numpy as np
import pytest

from mbxval.reference import (
    NONDIM_FIELDS,
    NondimParams,
    ParameterError,
    PhysicalParams,
    identical_rods,
    paper_parameters,
    realize,
    scaling,
    to_nondim,
)

#: every test asserts round-off bounds
pytestmark = pytest.mark.tight

EPS = float(np.finfo(float).eps)
FEW = 16 * EPS
ROUND_TRIP = 64 * EPS


def test_identical_rods_give_eq39():
    nd = to_nondim(identical_rods(mass=2.3, length=0.7, gravity=9.81))
    expected = dict(beta2=4 / 7, beta3=1 / 7, mu2=3 / 5, mu3=1 / 5, nu12=9 / 14, nu13=3 / 14,
                    nu23=3 / 14, lambda2=1.0, lambda3=1.0)
    for k, v in expected.items():
        assert getattr(nd, k) == pytest.approx(v, rel=FEW), k


def test_paper_parameters_are_section5():
    nd = paper_parameters(0.7885)
    assert (nd.c1, nd.c2, nd.c3) == pytest.approx((0.1, 0.1, 0.1), rel=FEW)
    assert nd.q1 == pytest.approx(0.7885, rel=FEW)
    assert nd.omega1 == pytest.approx(1.0, rel=FEW)
    assert nd.eta == pytest.approx(2.5, rel=FEW)
    assert nd.beta2 == pytest.approx(4 / 7, rel=FEW)


def test_time_scale_eq16():
    ph = identical_rods(mass=1.0, length=1.0, gravity=9.81)
    sc = scaling(ph)
    # B1 = 7/3 m l^2, M1 = 5/2 m g l
    assert sc.B1 == pytest.approx(7 / 3, rel=FEW)
    assert sc.M1 == pytest.approx(2.5 * 9.81, rel=FEW)
    assert sc.alpha1 == pytest.approx(math.sqrt(2.5 * 9.81 * 3 / 7), rel=FEW)
    assert sc.to_physical_time(sc.to_nondim_time(1.7)) == pytest.approx(1.7, rel=FEW)


def test_unequal_rods_eq12_uses_m2_plus_m3():
    ph = PhysicalParams(mass=(1.0, 2.0, 3.0), length=(1.0, 0.5, 0.25), com=(0.4, 0.2, 0.1),
                        inertia=(0.1, 0.05, 0.01))
    sc = scaling(ph)
    assert sc.B1 == pytest.approx(0.1 + 0.16 * 1.0 + 1.0 * (2.0 + 3.0), rel=FEW)
    assert sc.M1 == pytest.approx(9.81 * (0.4 + 5.0), rel=FEW)


@pytest.mark.parametrize("nd", [paper_parameters(0.75), paper_parameters(0.786, c=0.05, e=0.7)])
def test_round_trip_nondim_physical(nd):
    back = to_nondim(realize(nd, length1=0.8, gravity=3.0, mass_scale=2.0))
    for k in NONDIM_FIELDS:
        assert getattr(back, k) == pytest.approx(getattr(nd, k), rel=ROUND_TRIP), k


def test_round_trip_physical_nondim_physical_invariants():
    from mbxval.reference import load_scenario
    ph = load_scenario("unequal-rods").physical
    nd = to_nondim(ph)
    # two identities every rod chain satisfies (see realize)
    assert nd.nu23 == pytest.approx(nd.lambda2 * nd.nu13, rel=FEW)
    assert nd.nu12 / nd.mu2 == pytest.approx(nd.nu13 / nd.mu3, rel=FEW)
    # a realization with mid-length centres of mass need not exist for these rods;
    # when it does it reproduces nd exactly
    try:
        again = to_nondim(realize(nd))
    except ParameterError as exc:
        assert "mid-length" in str(exc)
    else:
        assert again.beta2 == pytest.approx(nd.beta2, rel=ROUND_TRIP)


@pytest.mark.parametrize("field,value,match", [
    # per-rod fields are named as a scenario file spells them
    ("mass", (1.0, 0.0, 1.0), r"rods\[1\]\.mass: must be positive"),
    ("mass", (1.0, -2.0, 1.0), r"rods\[1\]\.mass: must be positive"),
    ("length", (1.0, 1.0, float("nan")), r"rods\[2\]\.length: must be finite"),
    ("inertia", (0.0, 1.0, 1.0), r"rods\[0\]\.inertia: must be positive"),
    ("com", (0.5, 1.5, 0.5), r"rods\[1\]\.com: the centre of mass must lie on the rod"),
    ("restitution", 1.5, r"restitution coefficient must lie in \[0, 1\]"),
    ("restitution", -0.1, r"restitution coefficient must lie in \[0, 1\]"),
    ("gravity", float("inf"), "gravity: must be finite"),
    ("joint_damping", (0.1, -0.1, 0.0), r"joint_damping\[1\]: must be non-negative"),
    ("mass", (1.0, 1.0), "mass: expected 3 values"),
])
def test_bad_physical_parameters(field, value, match):
    kw = dict(mass=(1.0,) * 3, length=(1.0,) * 3, com=(0.5,) * 3, inertia=(0.1,) * 3)
    kw[field] = value
    with pytest.raises(ParameterError, match=match):
        PhysicalParams(**kw)


def test_bad_nondim_parameters():
    base = paper_parameters().as_dict()
    with pytest.raises(ParameterError, match="e: restitution"):
        NondimParams(**{**base, "e": 2.0})
    with pytest.raises(ParameterError, match="beta2: must be positive"):
        NondimParams(**{**base, "beta2": -1.0})
    with pytest.raises(ParameterError, match="q1: must be finite"):
        NondimParams(**{**base, "q1": float("nan")})
    with pytest.raises(ParameterError, match="not positive definite"):
        NondimParams(**{**base, "nu12": 2.0})


def test_realize_rejects_non_chain():
    nd = paper_parameters().replace(nu23=0.2)
    with pytest.raises(ParameterError, match="nu23"):
        realize(nd)
