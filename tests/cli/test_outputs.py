"""Every output location is checked by creating it, before any work (a permission test passes
as root where nothing can be created, e.g. under /proc), and what the check made is removed;
an --out that holds an earlier run's files is never silently replaced."""
from __future__ import annotations

import contextlib
import io
import os

import pytest

from mbxval.comparisons.cli import main
from mbxval.comparisons.runs.outputs import check_output_dir, check_output_file, kernel_filesystem

GREEN = "paper-q07885-green"


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, err.getvalue()


@pytest.fixture
def no_work(monkeypatch):
    """Any engine run fails the test: the refusals must come before the work."""
    from mbxval.engines import protocol

    def run(*args, **kwargs):
        raise AssertionError("an engine ran before the output location was refused")
    monkeypatch.setattr(protocol.Engine, "run", run)


PROC = "/proc/mbxval-test-output"
CASES = [
    (["compare", "smooth", "--out", PROC], "--out"),
    (["check", "--out", PROC], "--out"),
    (["check", "--junit", PROC + "/j.xml"], "--junit"),
    (["check", "--junit", "/proc/sys/kernel/mbxval.xml"], "--junit"),
    (["report", "--out", PROC, "--no-crosscheck"], "--out"),
    (["workprecision", "--out", PROC], "--out"),
    (["workprecision", "--store", PROC + "/s.jsonl"], "--store"),
    (["basins", GREEN, "--store", PROC + "/s.jsonl"], "--store"),
    (["basins", GREEN, "--figure", PROC + "/f"], "--figure"),
    (["bifurcation", GREEN, "--range", "0.78:0.79", "--store", PROC + "/s.jsonl"], "--store"),
    (["bifurcation", GREEN, "--range", "0.78:0.79", "--figure", "/proc/self/f"], "--figure"),
    (["continuation", GREEN, "--range", "0.78:0.79", "--figure", PROC + "/f"], "--figure"),
    (["poincare", GREEN, "--figure", PROC + "/f"], "--figure"),
    (["poincare", GREEN, "--fig8", "--figure", "/sys/mbxval-f"], "--figure"),
]


@pytest.mark.parametrize("argv,flag", CASES, ids=[" ".join(c[0])[:50] for c in CASES])
def test_an_output_on_a_kernel_filesystem_is_refused_before_work(no_work, argv, flag):
    code, err = _run(argv)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert flag in lines[0] and "kernel filesystem" in lines[0]


@pytest.mark.parametrize("command", [["compare", "smooth"], ["check"], ["report", "--no-crosscheck"]])
def test_the_default_results_folder_is_checked_before_work(no_work, monkeypatch, tmp_path, command):
    (tmp_path / "afile").write_text("x")
    monkeypatch.setenv("MBXVAL_RESULTS", str(tmp_path / "afile" / "results"))
    out = ["--out", str(tmp_path / "report")] if command[0] == "report" else []
    code, err = _run([*command, *out])
    assert code == 2 and "$MBXVAL_RESULTS" in err and "is a file" in err, err
    monkeypatch.setenv("MBXVAL_RESULTS", "/proc/mbxval-results")
    code, err = _run([*command, *out])
    assert code == 2 and "$MBXVAL_RESULTS" in err and "kernel filesystem" in err, err
    monkeypatch.setenv("MBXVAL_RESULTS", "")
    code, err = _run([*command, *out])
    assert code == 2 and "MBXVAL_RESULTS: is empty" in err, err
    monkeypatch.delenv("MBXVAL_RESULTS")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "results").write_text("not a folder")
    code, err = _run([*command, *out])
    assert code == 2 and "results folder" in err and "is a file" in err, err


def test_the_checks_remove_what_they_created(tmp_path):
    deep = tmp_path / "a" / "b" / "c"
    assert check_output_dir(deep, "--out") == deep
    assert check_output_file(deep / "f.xml", "--junit") == deep / "f.xml"
    assert list(tmp_path.iterdir()) == []
    existing = tmp_path / "keep.xml"
    existing.write_text("old")
    check_output_file(existing, "--junit")
    assert existing.read_text() == "old"
    with pytest.raises(ValueError, match="--junit /dev/null: is (not a regular file|on the kernel)"):
        check_output_file("/dev/null", "--junit")
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="pipe: is not a regular file"):
        check_output_file(fifo, "--junit")


def test_a_refused_sweep_leaves_no_folder_behind(tmp_path):
    store = tmp_path / "new" / "deep" / "s.jsonl"
    code, err = _run(["basins", GREEN, "--resolution", "100000", "--store", str(store)])
    assert code == 2 and "--resolution" in err
    assert not (tmp_path / "new").exists()


def test_kernel_filesystems_are_recognised():
    assert kernel_filesystem("/proc/self/status") == "proc"
    assert kernel_filesystem("/proc/does/not/exist") == "proc"
    assert kernel_filesystem("/tmp") is None


@pytest.mark.parametrize("name", ["check.json", "junit.xml", "summary.json", "notes.txt"])
def test_check_never_replaces_an_earlier_runs_files(no_work, tmp_path, name):
    out = tmp_path / "earlier"
    out.mkdir()
    (out / name).write_text("earlier run")
    code, err = _run(["check", "--out", str(out)])
    assert code == 2 and "already holds files" in err and name in err and "--overwrite" in err, err
    assert (out / name).read_text() == "earlier run"


@pytest.mark.parametrize("var,value,words", [("MBXVAL_CACHE", "/proc/mbxval-cache", "$MBXVAL_CACHE"),
                                             ("MBXVAL_MEMORY_LIMIT", "inf", "MBXVAL_MEMORY_LIMIT"),
                                             ("MBXVAL_MEMORY_LIMIT", "-1", "MBXVAL_MEMORY_LIMIT")])
def test_the_environment_is_validated_before_work(no_work, monkeypatch, var, value, words):
    monkeypatch.setenv(var, value)
    code, err = _run(["simulate", "smooth", "--t-end", "1"])
    assert code == 2 and words in err and len(err.strip().splitlines()) == 1, err
