"""The audit of a profile's runs (runs.audit.audit_records, the report's audit column): a rigid
wall's run audited on its own samples, a compliant wall's run again with dense windows around
its contacts -- which its own samples, 0.035 apart against contacts of ~3e-3, do not resolve."""
import pytest

from mbxval.comparisons.analysis.audit import audit_result
from mbxval.comparisons.runs.audit import audit_records
from mbxval.comparisons.runs.check import run_profile
from mbxval.comparisons.runs.profiles import load_profile

PROFILE = """
description = "audit test profile"
timeout = 300

[[check]]
name = "soft"
scenario = "unequal-rods"
set = ["run.t_end=1"]
engines = ["mujoco"]
"""


@pytest.mark.mujoco
def test_a_compliant_wall_is_rerun_with_windows_and_a_rigid_one_is_not(tmp_path):
    f = tmp_path / "audit.toml"
    f.write_text(PROFILE)
    records = run_profile(load_profile(str(f)), workers=1, progress=False)
    audits = audit_records(records, workers=1, progress=False)["soft"]
    ref, soft = audits["reference"], audits["mujoco"]
    assert ref["source"] == "the run's samples" and ref["audit"].wall == "rigid"
    assert soft["source"].startswith("rerun") and soft["error"] is None
    a = soft["audit"]
    res = records[0]["outcome"].results["mujoco"]
    sc = records[0]["outcome"].scenario
    # every contact of the rerun sampled at least 16 times: its depth within 0.5 % of the peak
    # (analysis.audit: 1 − cos(π/(2(n − 1))))
    assert a.penetration.min_samples_per_contact >= 16 and a.penetration.underestimate_bound < 5e-3
    # MuJoCo's own deepest step state (its stats) lies within that bound below the rerun's
    deepest = res.stats["max_penetration"]
    assert deepest * (1 - a.penetration.underestimate_bound) <= a.penetration.max * (1 + 1e-9)
    # the run's own samples leave some contact without two samples inside: the audit says so
    own = audit_result(res, sc).penetration
    assert own.min_samples_per_contact < 2 and own.underestimate_bound == 1.0
