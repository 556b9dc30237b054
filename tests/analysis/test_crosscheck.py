"""`mbxval crosscheck`: every engine family's model probes (and the Lagrangian chain) against
the reference model on identical and unequal rods."""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from mbxval.comparisons import cli
from mbxval.comparisons.analysis import crosscheck as cc
from mbxval.comparisons.analysis.crosscheck import (
    DEFAULT_TOLERANCE,
    REFERENCES,
    CheckRecord,
    check_probe,
    parameter_sets,
    random_states,
    run_crosscheck,
    tolerance,
)
from mbxval.engines import PROBE_QUANTITIES, model_probes, probe_families

#: the crosscheck's tolerances (DEFAULT_TOLERANCE, or what a probe declares) are round-off
#: bounds of short, well-conditioned computations (1e-12 relative, 1e-11 for the redundant KKT
#: systems): they hold on any CPU, and every check here asserts them
pytestmark = pytest.mark.tight

KEYS = {"name", "max_abs_error", "max_rel_error", "tolerance", "passed", "states", "rods", "set",
        "worst_state", "engine", "quantity"}
#: probe label -> number of quantities it offers
QUANTITIES = {"pinocchio": 11, "exudyn KinematicTree": 8, "exudyn redundant": 2, "lagrangian": 5, "mujoco": 11, "drake": 12,
              "pybullet": 11}
try:  # Siconos lives under the system Python: where it is missing its probe is a note
    from mbxval.engines.siconos.connection import siconos_version
    siconos_version()
    QUANTITIES["siconos"] = 10
    SICONOS = True
except ImportError:
    SICONOS = False


@pytest.fixture(scope="module")
def result():
    return run_crosscheck(n_states=40, seed=1)


def test_crosscheck_passes_on_every_probe_and_set(result):
    checks = result["checks"]
    assert result["passed"], [c for c in checks if not c["passed"]]
    # no notes, but for Siconos where it is missing (skipped with the reason, never dropped)
    assert [n.split(":")[0] for n in result["notes"]] == ([] if SICONOS else ["siconos"])
    sets = {name for name, _, _ in parameter_sets()}
    for label, n in QUANTITIES.items():
        mine = [c for c in checks if c["name"].startswith(f"{label}:")]
        assert len(mine) == n * len(sets), label
        assert {c["set"] for c in mine} == sets and {c["rods"] for c in mine} == {"identical", "unequal"}
        assert len({(c["set"], c["quantity"]) for c in mine}) == len(mine)
    assert len(checks) == sum(QUANTITIES.values()) * len(sets)
    assert {c["engine"] for c in checks} == (set(probe_families()) - (set() if SICONOS else {"siconos"})) | {"lagrangian"}
    for c in checks:
        assert set(c) == KEYS
        assert c["quantity"] in PROBE_QUANTITIES and c["rods"] in ("identical", "unequal")
        assert c["states"] == 40 and 0 <= c["worst_state"] < 40
        assert 0.0 <= c["max_rel_error"] <= c["tolerance"] <= 1e-11
        assert c["tolerance"] == (1e-11 if c["name"].startswith("exudyn redundant") else 1e-12)
        assert c["name"].endswith(f"[{c['set']}]")


def test_one_tolerance_table_and_a_reference_for_every_quantity():
    assert set(REFERENCES) == set(PROBE_QUANTITIES)
    assert DEFAULT_TOLERANCE == 1e-12
    from mbxval.engines.exudyn.probe import RedundantProbe, TreeProbe
    assert tolerance(RedundantProbe, "impact") == tolerance(RedundantProbe, "accelerations") == 1e-11
    assert tolerance(TreeProbe, "mass_matrix") == DEFAULT_TOLERANCE


def test_hand_derived_equals_lagrangian():
    """Eq. 2-8 against the generic Lagrangian chain (n = 3) of every set at 100 states: M, h,
    ∂V/∂ψ, the dampers (in the generalized forces) and ψ̈."""
    rng = np.random.default_rng(1)
    for name, rods, ph in parameter_sets():
        states = random_states(rng, 100, 2 * math.pi)
        checks = check_probe(cc.LagrangianProbe(ph), ph, name, rods, states, engine="lagrangian")
        assert [c.quantity for c in checks] == list(cc.LagrangianProbe.quantities)
        for c in checks:
            assert c.passed and c.max_rel_error <= 1e-12, c


def test_unequal_sets_really_differ():
    """The unequal sets break every identity of identical rods (so misprints show)."""
    sets = {name: ph for name, _, ph in parameter_sets()}
    for name in ("unequal-rods", "lopsided"):
        ph = sets[name]
        assert len(set(ph.mass)) == 3 and len(set(ph.length)) == 3
        assert all(abs(e - length / 2) > 1e-3 for e, length in zip(ph.com, ph.length))


def _probe(family, ph, label=None):
    probes = model_probes(family, ph) if family != "lagrangian" else cc.lagrangian_probes(ph)
    return next(p for p in probes if label is None or p.label == label)


#: (family, probe label, what is wrong, a quantity that must fail)
@pytest.mark.parametrize("family,label,change,failing", [
    ("pinocchio", None, "swap masses", "mass_matrix"),
    ("pinocchio", None, "gravity", "accelerations"),
    ("pinocchio", None, "com", "mass_matrix"),
    ("exudyn", "exudyn KinematicTree", "swap masses", "mass_matrix"),
    ("exudyn", "exudyn redundant", "gravity", "accelerations"),
    ("exudyn", "exudyn KinematicTree", "damping", "generalized_forces"),
    ("lagrangian", None, "damping", "generalized_forces"),
])
def test_a_wrong_model_fails(family, label, change, failing):
    """A probe built from slightly wrong parameters fails the checks that see the change."""
    name, rods, ph = parameter_sets()[1]
    wrong = {"swap masses": lambda: ph.replace(mass=(ph.mass[1], ph.mass[0], ph.mass[2])),
             "gravity": lambda: ph.replace(gravity=ph.gravity * (1 + 1e-9)),
             "com": lambda: ph.replace(com=(ph.com[0], ph.com[1], ph.com[2] * 1.01)),
             "damping": lambda: ph.replace(joint_damping=tuple(c * 1.001 for c in ph.joint_damping))}[change]()
    states = random_states(np.random.default_rng(0), 10, 2 * math.pi)
    checks = check_probe(_probe(family, wrong, label), ph, name, rods, states, engine=family)
    bad = {c.quantity for c in checks if not c.passed}
    assert failing in bad, bad
    good = check_probe(_probe(family, ph, label), ph, name, rods, states, engine=family)
    assert all(c.passed for c in good)
    if change == "damping":  # dampers do not enter the mass matrix, gravity or the gaps
        assert not bad & {"mass_matrix", "gravity", "velocity_terms", "points", "gaps"}
    if change == "gravity":
        # a probe maps its results with its own scales: g enters D = (sin ψ1, μ2 sin ψ2,
        # μ3 sin ψ3) of Eq. 7 only through M1 ∝ g, so the non-dimensional gravity is unchanged;
        # what changes is α1 (Eq. 16), hence ω1, q1 and c_i: the accelerations see it
        assert not bad & {"gravity", "mass_matrix", "velocity_terms"}


def test_check_record_keeps_the_json_keys():
    rec = CheckRecord(name="x: y [paper]", engine="x", quantity="gaps", max_abs_error=1e-16,
                      max_rel_error=2e-16, tolerance=1e-12, passed=True, states=3, rods="identical",
                      set="paper", worst_state=2)
    assert set(rec.to_dict()) == KEYS and json.loads(json.dumps(rec.to_dict()))["worst_state"] == 2
    with pytest.raises(dataclasses.FrozenInstanceError):
        rec.passed = False  # type: ignore[misc]


def test_missing_library_fails_a_raising_probe_fails(tmp_path, monkeypatch):
    (tmp_path / "probe_needs_lib.py").write_text(
        "import no_such_library_xyz\ndef probes(physical):\n    return []\n")
    (tmp_path / "probe_raising.py").write_text(
        "class Boom:\n    label = 'boom'\n    quantities = ('gaps', 'mass_matrix')\n"
        "    def evaluate(self, quantity, x, t, constraint=1):\n"
        "        if quantity == 'gaps':\n            raise RuntimeError('boom')\n"
        "        return [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]\n"
        "def probes(physical):\n    return [Boom()]\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    def family(module):
        return lambda ph: importlib.import_module(module).probes(ph)
    monkeypatch.setattr(cc, "probe_families",
                        lambda: {"needs-lib": family("probe_needs_lib"), "raising": family("probe_raising")})
    out = run_crosscheck(n_states=3, seed=0)
    assert not out["passed"]
    lib = [c for c in out["checks"] if c["engine"] == "needs-lib"]
    assert len(lib) == 1 and not lib[0]["passed"]
    assert lib[0]["name"].startswith("needs-lib: unavailable (") and "no_such_library_xyz" in lib[0]["name"]
    raising = [c for c in out["checks"] if c["engine"] == "raising"]
    assert len(raising) == 2 * len(parameter_sets()) and not any(c["passed"] for c in raising)
    gaps = [c for c in raising if c["quantity"] == "gaps"]
    assert gaps and all("unavailable (RuntimeError: boom)" in c["name"] for c in gaps)
    assert all(c["max_rel_error"] > 1e-3 for c in raising if c["quantity"] == "mass_matrix")  # M != I
    assert out["notes"] == []
    json.dumps(out)


def _only_pinocchio(monkeypatch):
    monkeypatch.setattr(cc, "probe_families", lambda: {"pinocchio": lambda ph: model_probes("pinocchio", ph)})


def test_cli_json(capsys, monkeypatch):
    _only_pinocchio(monkeypatch)  # keep the CLI test fast
    code = cli.main(["crosscheck", "--json", "--states", "5", "--seed", "3"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["passed"] is True and out["seed"] == 3
    assert out["checks"] and all(set(c) == KEYS and c["states"] == 5 for c in out["checks"])


class _WrongMass:
    """A probe reporting the identity as the mass matrix: must fail."""

    label = "fake"
    quantities = ("mass_matrix",)

    def evaluate(self, quantity, x, t, constraint=1):
        return np.eye(3)


def test_cli_table_and_failure_exit(capsys, monkeypatch):
    monkeypatch.setattr(cc, "probe_families", lambda: {"fake": lambda ph: [_WrongMass()]})
    code = cli.main(["crosscheck", "--states", "3"])
    text = capsys.readouterr().out
    assert code == 1
    assert "fake: mass matrix vs M (Eq. 4) [paper]" in text and "FAIL" in text and "FAILED" in text


def test_bad_states(capsys):
    assert cli.main(["crosscheck", "--states", "0"]) == 2
    assert "--states" in capsys.readouterr().err
    with pytest.raises(ValueError, match="states"):
        run_crosscheck(n_states=0)
