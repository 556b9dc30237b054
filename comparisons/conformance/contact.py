"""The contact rule (the README's), checked on an engine that declares a rigid wall, at the engine's
own results against the rule rebuilt from the reference model (:mod:`.formulas`).

* one impact: at a state with one point on the wall moving in, one impact record whose
  ψ̇⁺ is the generalised Newton rule's (Eq. 20-23): M Δψ̇ = ∇hᵀ Λ with Λ > 0, ḣ⁺ = -e ḣ⁻,
  the kinetic energy lost ½(1 - e²) ḣ⁻² / (∇h M⁻¹ ∇hᵀ) -- to the round-off of those solves;
* simultaneous impacts (multi_contact): two points on the wall at once moving in make one
  impact on the active set (both records with the same ψ̇⁺), and a point whose percussion
  would be negative is dropped from the set;
* rest and lift-off (persistent_contact): two-point-contact holds O3 and the tip from t = 0
  (the complementarity problem's solution), O3 lifts off first where its force reaches zero,
  and the held points stay on the wall to the engine's gap_tol;
* accumulation: unequal-rods-collapse's impacts accumulate into a rest (persistent_contact) or
  the run stops with IMPACT_ACCUMULATION (persistent_contact = false).
"""
from __future__ import annotations

import numpy as np

from .contract import Context, Skip
from .formulas import V_PSI, VELOCITY_TOL, impact_state, newton_residuals, v_scenario

__all__ = ["CONTACT_RULE"]


def _rigid(ctx: Context) -> None:
    if "rigid" not in ctx.cls.capabilities.contact:
        raise Skip("declares no rigid wall (its compliant wall is held to its error law instead)")
    if ctx.cls.capabilities.impacts != "located":
        raise Skip("a time-stepping wall: impacts are resolved within a step, not at an instant")


def _impacts_at_start(ctx: Context, sc, x):
    res = ctx.build(sc).run(x, 0.0, [1e-3], 1e-3)
    assert res.status.ok, f"{res.status.name}: {res.message}"
    first = [i for i in res.impacts if abs(i.t) <= 1e-9]
    assert first, f"no impact at t = 0 (impacts at {[i.t for i in res.impacts][:3]})"
    return first


def _check_rule(sc, x, imps, active) -> None:
    assert sorted(i.constraint - 1 for i in imps) == sorted(active), \
        f"impact records on {[i.constraint for i in imps]}, the rule's active set is {[a + 1 for a in active]}"
    vp = np.asarray(imps[0].dpsi_plus, float)
    for i in imps[1:]:
        assert np.abs(np.asarray(i.dpsi_plus) - vp).max() <= VELOCITY_TOL, "one impact, two velocities"
    r = newton_residuals(sc, x, vp, active)
    scale = max(1.0, float(np.abs(x[3:]).max()))
    assert np.all(r["percussion"] > 0), f"percussion {r['percussion']} (the wall pulls)"
    assert r["percussion_residual"] <= VELOCITY_TOL * scale, f"Δψ̇ off the normals: {r['percussion_residual']:.3g}"
    assert r["restitution_residual"] <= VELOCITY_TOL * scale, f"ḣ⁺ + e ḣ⁻ = {r['restitution_residual']:.3g}"
    assert r["velocity_error"] <= VELOCITY_TOL * scale, f"ψ̇⁺ off the rule's by {r['velocity_error']:.3g}"


def _tip_on_wall(sc) -> np.ndarray:
    """A pose with O2 and O3 clear of the wall and the tip on it (h3 = 0, Eq. 36)."""
    lam = (1.0, sc.params.lambda2, sc.params.lambda3)
    eta = sc.params.eta
    for a in np.linspace(1.4, 0.05, 28):  # rods 1 and 2 at angle a from the vertical
        o3 = (lam[0] + lam[1]) * np.cos(a)
        if o3 < eta - 0.05 and o3 + lam[2] > eta:
            return np.array([a, a, np.arccos((eta - o3) / lam[2])])
    raise AssertionError(f"construction: no pose puts the tip alone on the wall at eta = {eta}")


def one_impact(ctx: Context) -> None:
    """The tip hits alone: one record, the generalised Newton rule's ψ̇⁺."""
    _rigid(ctx)
    from mbxval.reference import load_scenario
    sc = load_scenario("two-point-contact")
    psi = _tip_on_wall(sc)
    x = impact_state(sc, psi, [-0.5], [2])
    _check_rule(sc, x, _impacts_at_start(ctx, sc, x), [2])


def simultaneous(ctx: Context) -> None:
    """O2 and the tip hit together: one impact on both, or on one when the other's percussion would
    be negative (the rule drops it)."""
    _rigid(ctx)
    if not ctx.cls.capabilities.multi_contact:
        raise Skip("declares no multi-point contact")
    sc = v_scenario()
    for rates in ((-0.6, -0.4), (-0.6, -0.01)):
        x = impact_state(sc, V_PSI, list(rates), [0, 2])
        imps = _impacts_at_start(ctx, sc, x)
        active = sorted(i.constraint - 1 for i in imps)
        assert active in ([0, 2], [0], [2]), f"active set {active}"
        if active != [0, 2]:  # the rule's set: both percussions positive, else the one that is
            from .formulas import newton
            _, lam = newton(sc, x, [0, 2], sc.params.e)
            assert np.any(lam <= 0), f"dropped a point whose percussion {lam} is positive"
        _check_rule(sc, x, imps, active)


def rest_and_lift_off(ctx: Context) -> None:
    """two-point-contact: O3 and the tip held from t = 0, O3 lifts off first, its force falling to
    zero; held points within gap_tol of the wall."""
    _rigid(ctx)
    caps = ctx.cls.capabilities
    if not (caps.persistent_contact and caps.multi_contact):
        raise Skip("does not hold several resting points")
    from mbxval.engines.plumbing import GAP_TOL
    from mbxval.reference import load_scenario
    from mbxval.reference.geometry import gaps
    sc = load_scenario("two-point-contact", ["run.t_end=2"])
    res = ctx.build(sc).simulate()
    assert res.status.ok, res.message
    o3 = [c for c in res.contacts if c.constraint == 2]
    tip = [c for c in res.contacts if c.constraint == 3]
    assert o3 and tip, f"contact phases on {[c.constraint for c in res.contacts]}: expected O3 and the tip"
    assert o3[0].t_start <= 1e-9 and tip[0].t_start <= 1e-9, "not both held from t = 0"
    assert o3[0].t_end < tip[0].t_end, "O3 does not lift off first"
    if o3[0].force:
        f = np.asarray(o3[0].force, float)
        assert f[-1] <= 1e-3 * max(1.0, f.max()) and f[:-1].min() > 0, "O3's force does not fall to zero"
    held = (res.t > 0) & (res.t < o3[0].t_end)
    if held.any():
        h = gaps(sc.params, res.x[held])
        assert np.abs(h[:, 1:]).max() <= GAP_TOL, f"held points {np.abs(h[:, 1:]).max():.3g} off the wall"


def accumulation(ctx: Context) -> None:
    """unequal-rods-collapse: impacts accumulate into a rest (with persistent contact) or the run
    stops with IMPACT_ACCUMULATION (without)."""
    _rigid(ctx)
    from mbxval.reference import load_scenario
    from mbxval.reference.results import Status
    sc = load_scenario("unequal-rods-collapse", ["run.t_end=7"])
    if ctx.cls.capabilities.persistent_contact:
        res = ctx.build(sc).simulate()
        assert res.status.ok, res.message
        rests = [c for c in res.contacts if c.constraint == 3]
        assert rests and 5.9 < rests[0].t_start < 6.3, \
            f"the tip's rest starts at {[c.t_start for c in rests]}, the collapse ends near 6.075"
    try:
        res = ctx.build(sc, persistent_contact=False).simulate()
    except ValueError as exc:  # an engine without the option's choice says so
        raise Skip(f"persistent_contact = false not offered: {exc}") from None
    assert res.status is Status.IMPACT_ACCUMULATION, f"without persistent contact: {res.status.name}"


#: the contact rule's checks, in order (name, function)
CONTACT_RULE = (("one impact", one_impact), ("simultaneous impacts", simultaneous),
                ("rest and lift-off", rest_and_lift_off), ("accumulation", accumulation))
