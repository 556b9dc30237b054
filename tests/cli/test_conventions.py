"""Command-line conventions: --version, --debug before the command, progress bars only on a
terminal, huge values shortened in one-line errors, --resume with --overwrite refused."""
from __future__ import annotations

import pytest
from cli_runner import run_cli

from mbxval.comparisons.cli import shorten
from mbxval.engines import ENGINES
from mbxval.engines.reference import ReferenceEngine


def test_version_names_mbxval_and_every_engine_library():
    code, out, _ = run_cli(["--version"])
    lines = out.splitlines()
    assert code == 0 and lines[0].startswith("mbxval ")
    for name in ENGINES:
        row = next(ln for ln in lines if ln.split()[:1] == [name])
        assert len(row.split()) >= 2, row  # a version (or why the library is unavailable)


def test_debug_before_the_command_shows_the_traceback(monkeypatch):
    def boom(self, *args):
        raise TypeError("boom")
    monkeypatch.setattr(ReferenceEngine, "_simulate_impl", boom)
    code, _, err = run_cli(["--debug", "simulate", "smooth", "--t-end", "2"])
    assert code == 3 and "Traceback" in err and "TypeError: boom" in err
    code, _, err = run_cli(["simulate", "smooth", "--t-end", "2"])
    assert code == 3 and "Traceback" not in err


@pytest.mark.parametrize("argv", [
    ["lyapunov", "smooth", "--t-transient", "0", "--t-end", "60"],
    ["basins", "paper-q07885-green", "--resolution", "2", "--exponent-periods", "0", "--workers", "1",
     "--store", ""],
])
def test_no_progress_bar_when_stderr_is_not_a_terminal(argv):
    code, _, err = run_cli(argv)
    assert code == 0, err
    assert "\r" not in err and "%|" not in err, err[:300]


def test_a_huge_value_is_shortened_in_the_one_line_error():
    huge = "x" * 1_000_000
    for argv in (["scenarios", "show", huge], ["simulate", "smooth", "--set", f"nondimensional.q1={huge}"],
                 ["simulate", "smooth", "--engine", huge], ["crosscheck", "--states", huge]):
        code, _, err = run_cli(argv)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and len(lines[0]) < 1000, (argv[:2], len(err))
        assert "characters left out" in lines[0]


def test_shorten_keeps_head_and_tail():
    text = "--flag: " + "v" * 5000 + " use another value"
    short = shorten(text)
    assert short.startswith("--flag: ") and short.endswith("use another value") and len(short) < 500
    assert shorten("a  short\nmessage") == "a short message"


@pytest.mark.parametrize("command", [["basins", "paper-q07885-green"],
                                     ["bifurcation", "paper-q07885-green", "--range", "0.78:0.79"],
                                     ["workprecision"]])
def test_resume_with_overwrite_is_refused(command):
    code, _, err = run_cli([*command, "--resume", "--overwrite"])
    assert code == 2 and "--resume" in err and len(err.strip().splitlines()) == 1
