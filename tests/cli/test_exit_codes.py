"""The exit-code contract: 0 success, 1 failed/stopped, 2 bad input, 3 internal error (one line,
the traceback only with --debug), 130 interrupted."""
from __future__ import annotations

from cli_runner import run_cli

from mbxval.engines.reference import ReferenceEngine


def test_success_and_a_stoppedrun_cli():
    assert run_cli(["simulate", "smooth", "--t-end", "2"])[0] == 0
    code, _, err = run_cli(["simulate", "two-point-contact", "--engine", "pinocchio", "--option",
                         "persistent_contact=false"])
    assert code == 1 and "IMPACT_ACCUMULATION" in err and len(err.strip().splitlines()) == 1


def test_an_engine_crash_is_exit_3_in_one_line_and_debug_shows_the_traceback(monkeypatch):
    def boom(self, *args):
        raise TypeError("boom")
    monkeypatch.setattr(ReferenceEngine, "_simulate_impl", boom)
    code, _, err = run_cli(["simulate", "smooth", "--t-end", "2"])
    assert code == 3 and "TypeError: boom" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and "--debug" in err
    code, _, err = run_cli(["simulate", "smooth", "--t-end", "2", "--debug"])
    assert code == 3 and "Traceback" in err and "TypeError: boom" in err


def test_a_crash_in_compare_is_not_a_failed_comparison(monkeypatch, tmp_path):
    """compare runs engines in this process with --workers 1: a crash there exits 3, not 1."""
    def boom(self, *args):
        raise ZeroDivisionError("nope")
    from mbxval.engines.pinocchio import PinocchioEngine
    monkeypatch.setattr(PinocchioEngine, "_simulate_impl", boom)
    code, out, err = run_cli(["compare", "smooth", "--set", "run.t_end=3", "--engines", "pinocchio",
                           "--workers", "1", "--lambda1", "none", "--out", str(tmp_path / "c")])
    assert code == 3 and "internal error in pinocchio" in err and "ZeroDivisionError" in err


def test_an_internal_error_outside_engines_is_exit_3(monkeypatch):
    def broken(args):
        raise KeyError("x")
    monkeypatch.setattr("mbxval.comparisons.cli.scenarios.run", broken)
    code, _, err = run_cli(["scenarios"])
    assert code == 3 and "internal error: KeyError" in err and len(err.strip().splitlines()) == 1


def test_interrupt_is_130(monkeypatch):
    def interrupted(self, *args):
        raise KeyboardInterrupt
    monkeypatch.setattr(ReferenceEngine, "_simulate_impl", interrupted)
    code, _, err = run_cli(["simulate", "smooth", "--t-end", "2"])
    assert code == 130 and "interrupted" in err


def test_help_lists_the_exit_codes():
    code, out, _ = run_cli(["--help"])
    assert code == 0 and "exit codes" in out and "130" in out
