"""Every long-running knob enters its command's estimate before work (exit 2 in one line naming
it, in bounded time: the cost probe itself is bounded whatever the setting), and the wall-clock
limit applies to every command (a spectrum, a serial sweep, an in-process job)."""
from __future__ import annotations

import json
import time

import pytest
from cli_runner import run_cli

GREEN = "paper-q07885-green"
HUGE = "1000000000"




CASES = [
    (["simulate", "smooth", "--set", f"run.steps_per_period={HUGE}", "--t-end", "1000"], "steps_per_period"),
    (["simulate", "smooth", "--option", f"steps_per_period={HUGE}", "--t-end", "1000"], "steps_per_period"),
    # 1e9 units at rtol 3e-14: 4 days at this machine's 3.6e-4 s per unit, a margin no CPU closes
    (["simulate", "smooth", "--set", "run.integrator=dopri5", "--set", "run.rtol=3e-14", "--set",
      "run.atol=1e-300", "--t-end", "1e9", "--dt-out", "0"], "rtol"),
    (["simulate", "smooth", "--t-end", "1e8"], "--t-end"),
    (["simulate", "impacting-periodic", "--engine", "mujoco", "--option", "timestep=1e-9"], "timestep"),
    (["lyapunov", "smooth", "--t-end", "1e8"], "--t-end"),
    (["lyapunov", "smooth", "--option", f"steps_per_period={HUGE}", "--t-end", "2000"], "--t-end"),
    (["crosscheck", "--states", HUGE], "--states"),
    (["bench", "--t-run", "1e8", "--studies", "skip"], "--t-run"),
    (["bench", "--t-lyapunov", "1e8", "--studies", "skip"], "--t-lyapunov"),
    (["poincare", GREEN, "--t-end", "1e8"], "--t-end"),
    (["poincare", GREEN, "--exponents", HUGE], "--exponents"),
    (["poincare", GREEN, "--fig8", "--steps", HUGE], "--steps"),
    (["basins", GREEN, "--settle-periods", HUGE, "--max-periods", HUGE], "--max-periods"),
    (["basins", GREEN, "--min-periods", HUGE, "--settle-periods", HUGE, "--max-periods", HUGE], "--max-periods"),
    (["basins", GREEN, "--exponent-periods", HUGE], "--exponent-periods"),
    (["basins", GREEN, "--resolution", "3000"], "--resolution"),
    (["bifurcation", GREEN, "--range", "0.78:0.79", "--first-transient", HUGE], "--first-transient"),
    (["bifurcation", GREEN, "--range", "0.78:0.79", "--transient", HUGE], "--transient"),
    (["bifurcation", GREEN, "--range", "0.78:0.79", "--periods", HUGE], "--periods"),
    (["bifurcation", GREEN, "--range", "0.78:0.79", "--exponents", HUGE], "--exponents"),
    (["bifurcation", GREEN, "--range", "0.78:0.79", "--points", HUGE], "--points"),
    (["bifurcation", GREEN, "--range", "0.78:0.79", "--set", f"run.steps_per_period={HUGE}"], "per period"),
    (["continuation", GREEN, "--range", "0.78:0.79", "--transient", HUGE], "--transient"),
    (["continuation", GREEN, "--range", "0.78:0.79", "--max-points", HUGE], "--max-points"),
    (["continuation", GREEN, "--range", "0.78:0.79", "--max-period", "100000"], "--max-period"),
    (["compare", "smooth", "--set", "run.t_end=1e8", "--engines", "pinocchio"], "run.t_end"),
    (["compare", "smooth", "--set", "run.dt_out=1e-9", "--engines", "pinocchio"], "run.dt_out"),
    (["compare", "smooth", "--spectra", "--set", "lyapunov.t_end=1e8", "--engines", "pinocchio"], "[lyapunov]"),
]


@pytest.mark.parametrize("argv,knob", CASES, ids=[" ".join(c[0])[:60] for c in CASES])
def test_a_long_running_knob_is_refused_before_work(tmp_path, monkeypatch, argv, knob):
    monkeypatch.setenv("MBXVAL_RESULTS", str(tmp_path / "results"))
    start = time.monotonic()
    code, _, err = run_cli(argv)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and knob in lines[0], lines
    assert time.monotonic() - start < 60.0  # the estimate's probe is bounded (hang detection)
    assert not (tmp_path / "results").exists()


def test_a_spectrum_respects_the_wall_clock_limit_as_a_whole(monkeypatch):
    """Each period of a spectrum is a short run below any per-run limit; the limit is the
    command's: past it the spectrum stops (exit 1, TIME_LIMIT), whatever the estimate said."""
    from mbxval.comparisons.cli import _budget
    monkeypatch.setattr(_budget, "lyapunov", lambda *a, **k: 0.0)  # an estimate that was too low
    start = time.monotonic()
    code, _, err = run_cli(["lyapunov", "smooth", "--t-transient", "0", "--t-end", "1e6", "--quiet",
                         "--option", "wall_clock_limit=1"])
    assert code == 1 and "TIME_LIMIT" in err and "wall-clock limit of 1 s" in err, err
    assert len(err.strip().splitlines()) == 1
    assert time.monotonic() - start < 30.0


def test_a_library_deadline_ends_every_engine_run_within_it():
    from mbxval.comparisons.analysis.lyapunov import lyapunov_spectrum
    from mbxval.engines import make_engine
    from mbxval.reference import clock, load_scenario
    for name, method in (("reference", "variational"), ("pinocchio", "perturbation")):
        eng = make_engine(name, load_scenario("smooth"))
        start = time.monotonic()
        with pytest.raises(clock.WallClockExpired), clock.deadline(0.5):
            lyapunov_spectrum(eng, method=method, t_transient=0.0, t_end=1e6)
        assert time.monotonic() - start < 20.0


def test_an_in_process_job_stops_at_its_timeout():
    from mbxval.comparisons.runs.jobs import Job, run_jobs
    from mbxval.reference import load_scenario
    sc = load_scenario("smooth", ["run.t_end=1e6", "run.dt_out=0"])
    start = time.monotonic()
    out = run_jobs([Job("slow", "reference", sc.data, timeout=0.5)], workers=1)
    assert out["slow"]["kind"] == "stopped" and "TIME_LIMIT" in out["slow"]["error"]
    assert time.monotonic() - start < 20.0


@pytest.mark.slow
@pytest.mark.parametrize("workers,resolution", [("1", 20), ("2", 40)])
def test_a_sweep_past_its_limit_stops_keeping_every_finished_point(tmp_path, monkeypatch, workers, resolution):
    """A sweep stopped by its wall-clock limit exits 1 (TIME_LIMIT), stores no cell cut short by
    the limit, and --resume finishes it.  The limit is half of what the whole sweep takes on this
    machine (measured first, into a store of its own): reached on a fast machine and a slow one."""
    from mbxval.comparisons.cli import _budget, basins
    store = tmp_path / "s.jsonl"
    grid = ["basins", GREEN, "--resolution", str(resolution), "--exponent-periods", "0", "--quiet",
            "--workers", workers]
    monkeypatch.setattr(_budget, "basins", lambda *a, **k: 0.0)
    start = time.monotonic()
    assert run_cli([*grid, "--store", str(tmp_path / "whole.jsonl")])[0] == 0
    limit = 0.5 * (time.monotonic() - start)
    grid += ["--store", str(store)]
    monkeypatch.setattr(basins, "SWEEP_TIME_LIMIT", limit)
    start = time.monotonic()
    code, _, err = run_cli(grid)
    assert code == 1 and "TIME_LIMIT" in err and "finished points are safe" in err, err
    assert time.monotonic() - start < 2 * limit + 30.0   # stops at the limit (hang detection)
    rows = [json.loads(line) for line in store.read_text().splitlines()[1:]]
    assert 0 < len(rows) < resolution**2 and all(r["record"]["status"] != "failed" for r in rows)
    monkeypatch.undo()
    code, out, err = run_cli([*grid, "--resume", "--json"])
    assert code == 0, err
    assert json.loads(out)["sweep"]["reused"] == len(rows)
