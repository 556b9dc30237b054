"""An engine from a separately installed package (``tests/plugin/demo``: an entry point in the
group ``mbxval.engines``, no file of mbxval touched) appears in ``mbxval engines``, passes
``mbxval conformance`` and runs in ``mbxval compare``; a plug-in whose library is missing is
listed as unavailable with its install command and refused with it, never dropped silently.

The package is installed with pip into a temporary folder and put on the path of the mbxval
processes the test starts, as a user's ``pip install`` would put it into site-packages."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

DEMO = Path(__file__).resolve().parent / "demo"

pytestmark = [pytest.mark.pinocchio, pytest.mark.slow]


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    target = tmp_path_factory.mktemp("site")
    build = tmp_path_factory.mktemp("build")
    source = shutil.copytree(DEMO, build / "demo")  # pip builds in the source tree: not in the checkout's
    done = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                           "--no-build-isolation", "--no-cache-dir", "--target", str(target), str(source)],
                          capture_output=True, text=True, timeout=300, cwd=build,
                          env={**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1"})
    assert done.returncode == 0, done.stderr
    assert list(target.glob("mbxval_demo_engines-*.dist-info")), "pip wrote no metadata"
    return target


def mbxval(site: Path, *args, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "mbxval.comparisons.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


def test_a_plugin_engine_is_listed_with_its_package(site):
    done = mbxval(site, "engines", "--json")
    assert done.returncode == 0, done.stderr
    rows = {r["name"]: r for r in json.loads(done.stdout)}
    demo = rows["demo-pinocchio-rk45"]
    assert demo["available"] and demo["provided_by"] == "mbxval-demo-engines"
    assert demo["capabilities"]["contact"] == ["rigid"] and demo["version"] == rows["pinocchio"]["version"]
    assert rows["reference"]["provided_by"] == "mbxval"
    # without the package on the path: no trace of it
    plain = subprocess.run([sys.executable, "-m", "mbxval.comparisons.cli", "engines", "--json"],
                           capture_output=True, text=True, timeout=120)
    assert "demo-pinocchio-rk45" not in {r["name"] for r in json.loads(plain.stdout)}


def test_a_plugin_whose_library_is_missing_is_unavailable_with_its_install_command(site):
    rows = {r["name"]: r for r in json.loads(mbxval(site, "engines", "--json").stdout)}
    missing = rows["demo-missing"]
    assert not missing["available"] and "mbxval_demo_missing_library" in missing["unavailable_reason"]
    assert missing["install"] == "pip install mbxval-demo-missing-library"
    text = mbxval(site, "engines").stdout
    assert "demo-missing" in text and "pip install mbxval-demo-missing-library" in text
    refused = mbxval(site, "compare", "impacting-periodic", "--engines", "demo-missing")
    assert refused.returncode == 2 and "unavailable" in refused.stderr
    assert "pip install mbxval-demo-missing-library" in refused.stderr and len(refused.stderr.splitlines()) == 1


def test_a_plugin_engine_passes_conformance(site):
    done = mbxval(site, "conformance", "demo-pinocchio-rk45", "--json")
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr
    out = json.loads(done.stdout)
    assert out["passed"] and out["engine"] == "demo-pinocchio-rk45"
    verdicts = {c["check"]: c["verdict"] for c in out["checks"]}
    assert set(verdicts.values()) <= {"PASS", "SKIP"}, verdicts
    # the rigid-contact rule and the model probe of its family ran on it, not only declarations
    assert sum(v == "PASS" for v in verdicts.values()) >= 8, verdicts
    assert verdicts.get("model probe", verdicts.get("model_probe")) == "PASS", verdicts


def test_a_plugin_engine_runs_in_compare(site):
    done = mbxval(site, "compare", "impacting-periodic", "--set", "run.t_end=10", "--engines",
                  "demo-pinocchio-rk45", "--workers", "1", "--json")
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr
    out = json.loads(done.stdout)
    assert out["passed"], out
