"""The conformance suite on every registered engine (`mbxval conformance ENGINE`), and on engines
that break the contract on purpose: the suite finds each fault."""
import numpy as np
import pytest

from mbxval.comparisons.conformance import run_conformance
from mbxval.engines import ENGINES, unavailable_reason


@pytest.mark.parametrize("engine", list(ENGINES))
def test_every_registered_engine_conforms(engine):
    why = unavailable_reason(engine)
    if why:
        pytest.skip(f"{engine} unavailable here: {why}")
    report = run_conformance(engine)
    bad = [f"{o.check}: {o.detail}" for o in report.outcomes if not o.conforms]
    assert report.passed, bad
    # every check ran or said why it does not apply
    assert all(o.detail for o in report.outcomes if o.verdict in ("SKIP", "KNOWN"))


def _broken(base, **overrides):
    return type(f"Broken{base.__name__}", (base,), {"name": base.name, **overrides})


@pytest.mark.pinocchio
def test_a_wall_that_loses_restitution_fails_the_contact_rule():
    from mbxval.engines.pinocchio import PinocchioEngine

    class Lossy(PinocchioEngine):
        def __init__(self, scenario, **options):  # an engine bug: e applied as 0.9 e
            super().__init__(scenario.with_params(e=0.9 * scenario.params.e) if scenario.params.has_wall
                             else scenario, **options)
    report = run_conformance("pinocchio", cls=_broken(Lossy), only=["one impact", "simultaneous impacts"])
    assert not report.passed and all(o.verdict == "FAIL" for o in report.outcomes)
    assert "ḣ⁺ + e ḣ⁻" in report.outcomes[0].detail or "ψ̇⁺" in report.outcomes[0].detail


@pytest.mark.pinocchio
def test_a_history_dependent_engine_fails_advance_and_a_mute_option_fails_options():
    from mbxval.engines.pinocchio import PinocchioEngine

    class Drifting(PinocchioEngine):
        calls = 0

        def advance(self, x, t0, t1):  # a run that depends on the runs before it
            Drifting.calls += 1
            return super().advance(x, t0, t1) + 1e-9 * Drifting.calls

    report = run_conformance("pinocchio", cls=_broken(Drifting), only=["advance"])
    assert report.outcomes[0].verdict == "FAIL" and "advance differs" in report.outcomes[0].detail

    class Quiet(PinocchioEngine):
        def __init__(self, scenario, **options):  # swallows what it does not know
            super().__init__(scenario, **{k: v for k, v in options.items() if k != "no_such_option"})
    report = run_conformance("pinocchio", cls=_broken(Quiet), only=["options"])
    assert report.outcomes[0].verdict == "FAIL" and "accepted" in report.outcomes[0].detail


def test_a_stated_finding_that_no_longer_holds_is_a_failure():
    from mbxval.engines.reference import ReferenceEngine
    cls = _broken(ReferenceEngine, findings={"advance": "a finding that is not true"})
    (out,) = run_conformance("reference", cls=cls, only=["advance"]).outcomes
    assert out.verdict == "FAIL" and "remove that entry" in out.detail
    assert np.isfinite(out.seconds)
