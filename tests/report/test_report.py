"""`mbxval report`: a self-contained HTML page and summary.json; checked in a headless browser if one exists."""
import base64
import json
import re
import shutil
import subprocess

import pytest

from mbxval.comparisons.cli import main


@pytest.fixture(scope="module")
def report(tmp_path_factory, report_profile_text):
    tmp = tmp_path_factory.mktemp("report")
    prof = tmp / "rep.toml"
    prof.write_text(report_profile_text)
    out = tmp / "reports" / "test"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MBXVAL_RESULTS", str(tmp / "results"))     # the raw runs
        rc = main(["report", "--profile", str(prof), "--out", str(out), "--crosscheck-states", "3",
                   "--workers", "2"])
    assert (tmp / "results" / "report").is_dir()
    return rc, out


def test_report_files_and_verdict(report):
    rc, out = report
    page = (out / "index.html").read_text()
    summary = json.loads((out / "summary.json").read_text())
    assert rc == 0 and summary["passed"]
    assert [s["check"] for s in summary["scenarios"]] == ["walls", "spectra"]
    assert {"crosscheck", "errata", "provenance", "engines"} <= set(summary)
    assert summary["crosscheck"]["passed"] and len(summary["errata"]) >= 8
    assert summary["provenance"]["versions"]["exudyn"] and summary["provenance"]["host"]["cpus"]
    # the verdict comes before the first section
    assert page.index("class='verdict pass'") < page.index("<h2")
    assert "PASS: 2 of 2 engine comparisons agree" in page


def test_report_shows_the_committed_dynamics_study(report):
    """The report reads `mbxval dynamics`'s committed summary (it does not run the study): one
    row per engine, each transition's value and its difference from the reference's as the
    summary has them."""
    import json
    from pathlib import Path
    _, out = report
    page = (out / "index.html").read_text()
    summary = json.loads((Path(__file__).resolve().parents[2] / "reports" / "dynamics"
                          / "summary.json").read_text())
    section = page[page.index("<h2 id='dynamics'>"):]
    section = section[:section.index("</table>")]
    for engine, e in summary["engines"].items():
        assert f"<tr><td>{engine}</td>" in section
        for t in e["transitions"]:
            if t.get("value") is not None:
                assert f"{t['value']:.9f} ({t['difference']:+.1e})" in section


def test_report_is_self_contained(report):
    _, out = report
    page = (out / "index.html").read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page), "no network resources"
    assert "<link" not in page and "@import" not in page
    imgs = re.findall(r'<img alt="([^"]*)" src="data:image/png;base64,([^"]+)"', page)
    # walls: psi, error, impacts; spectra: psi, error, impacts, spectra; plus the study figures
    # (the paper's, alt "Fig. ...", and the others: the parameter map)
    from mbxval.comparisons.report.html import STUDY_FIGURES
    others = sum(not alt.startswith("Fig.") for _, alt in STUDY_FIGURES)
    assert len(imgs) == page.count("<img")
    assert len([alt for alt, _ in imgs if not alt.startswith("Fig.")]) == 7 + others
    for alt, b64 in imgs:
        assert base64.b64decode(b64)[:8] == b"\x89PNG\r\n\x1a\n", alt
    assert (out / "index.html").stat().st_size < 3_000_000


def test_report_shows_spectra_table1_crosscheck_errata(report):
    _, out = report
    page = (out / "index.html").read_text()
    summary = json.loads((out / "summary.json").read_text())
    spectra = summary["scenarios"][1]["spectra"]
    assert set(spectra) == {"reference", "pinocchio"}
    assert spectra["reference"]["method"] == "variational" and spectra["pinocchio"]["method"] == "perturbation"
    assert summary["scenarios"][1]["pairs"][0]["spectrum_max_sigma"] is not None
    assert "Table 1, 5d" in page and "-2.4" in page          # the printed column
    assert "Model crosscheck" in page and "E3" in page and "Provenance" in page
    assert summary["scenarios"][0]["pairs"][0]["impacts_matched"] > 0


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.mark.skipif(_chromium() is None, reason="no headless browser (chromium) installed; "
                                                "`apt-get install chromium` enables this test")
def test_report_renders_in_a_headless_browser_without_network(report, tmp_path):
    _, out = report
    # a dead proxy: any network request would fail, so every figure must come from the page itself
    cmd = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--proxy-server=127.0.0.1:9",
           f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=10000", "--dump-dom",
           (out / "index.html").resolve().as_uri()]
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=120).stdout
    m = re.search(r'data-figures-loaded="(\d+)/(\d+)"', dom)
    assert m, "the page's load script did not run"
    assert m.group(1) == m.group(2) == str((out / "index.html").read_text().count("<img"))
    assert re.search(r"<div id=.broken. hidden", dom), "the broken-figure banner stays hidden"


def test_report_has_an_audit_beside_each_verdict(report):
    """Every engine's run audited (mbxval audit): the column beside the verdicts and summary.json.
    The walls check (unequal-rods, rigid, e = 0.8): the event-driven engines keep out of the wall
    to their event location (|ḣ| event_tol ~ 1e-12, tests/analysis/test_audit.py) and give e to
    round-off at these impact speeds."""
    _, out = report
    page = (out / "index.html").read_text()
    summary = json.loads((out / "summary.json").read_text())
    assert "<th>verdict</th><th>audit</th>" in page and page.count("|e<sub>eff</sub>−e|") >= 2
    walls = summary["scenarios"][0]["audits"]
    assert set(walls) == {"reference", "pinocchio"}
    for a in walls.values():
        assert a["wall"] == "rigid" and a["source"] == "the run's samples" and a["impacts"] > 0
        assert a["penetration_max"] < 1e-10 and a["restitution_worst"] < 1e-12 and a["tension_max"] == 0.0


@pytest.mark.exudyn
def test_compliance_section_shows_the_penalty_wall_converging_as_k_to_the_minus_half():
    """The page's "compliant walls against their stiffness" for the engines the checks run: the
    penalty wall's depth and |e_eff − e| fall as k^(-1/2) (README: order -0.501; the issue's
    acceptance for that order: within 0.05)."""
    import types

    from mbxval.comparisons.report.build import compliance_rows
    from mbxval.comparisons.report.html import _compliance_section
    assert compliance_rows([types.SimpleNamespace(engines=["pinocchio"], timeout=None)]) is None
    comp = compliance_rows([types.SimpleNamespace(engines=["exudyn-penalty"], timeout=300)], workers=1,
                           progress=False)
    assert [r["engine"] for r in comp["rows"]] == ["exudyn-penalty"] * 3
    html = _compliance_section(comp)
    m = re.search(r"depth ∝ stiffness\^(-?[\d.]+), \|e_eff − e\| ∝ stiffness\^(-?[\d.]+)", html)
    assert m and abs(float(m.group(1)) + 0.5) <= 0.05 and abs(float(m.group(2)) + 0.5) <= 0.05
