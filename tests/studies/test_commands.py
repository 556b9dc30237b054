"""The study commands (JSON shapes, figures) and their errors: the library names its parameters,
the commands name their flags."""
from __future__ import annotations

import io
import json
from contextlib import redirect_stdout

import numpy as np
import pytest

from mbxval.comparisons import studies
from mbxval.comparisons.cli import main
from mbxval.reference import load_scenario

GREEN_075 = "paper-q0750-green"
GREEN_07885 = "paper-q07885-green"


def _cli(argv) -> dict:
    out = io.StringIO()
    with redirect_stdout(out):
        assert main(argv) == 0
    return json.loads(out.getvalue())


def test_commands_json_shapes_and_figures(tmp_path):
    fig = tmp_path / "fig"
    bif = _cli(["bifurcation", GREEN_07885, "--range", "0.788:0.7885", "--points", "2",
                "--transient", "2", "--first-transient", "2", "--periods", "8",
                "--directions", "down", "--workers", "1", "--quiet", "--json",
                "--store", str(tmp_path / "b.jsonl"), "--figure", str(fig / "bif")])
    assert {"param", "points", "transitions"} <= set(bif) and bif["param"] == "q1"
    p = bif["points"][0]
    assert {"value", "branch", "section", "impacts_per_period", "exponents"} <= set(p)
    assert np.asarray(p["section"]).shape == (9, 6)
    bas = _cli(["basins", GREEN_07885, "--resolution", "3", "--max-periods", "80",
                "--exponent-periods", "0", "--workers", "1", "--quiet", "--json",
                "--store", str(tmp_path / "c.jsonl"), "--figure", str(fig / "basins")])
    assert set(bas["axes"]) == {"psi2", "psi3"} and np.asarray(bas["labels"]).shape == (3, 3)
    assert bas["labels"][1][1] == studies.INFEASIBLE  # ψ2 = ψ3 = 0 penetrates the wall
    for a in bas["attractors"]:
        assert {"id", "impacts_per_period", "period", "fraction", "example_initial_state"} <= set(a)
    poi = _cli(["poincare", GREEN_075, "--t-transient", "0", "--t-end", "70", "--json",
                "--figure", str(fig / "poi")])
    assert len(poi["section"]) == 12 and poi["classification"]["kind"] == "periodic"
    for stem in ("bif", "basins", "poi-section", "poi-trajectory"):
        assert (fig / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert "<svg" in (fig / f"{stem}.svg").read_text()[:2000]


def test_bad_input_is_a_clear_error():
    sc = load_scenario(GREEN_07885)
    quiet = studies.SweepOptions(progress=False)
    cases = [
        ("param 'zeta'", lambda: studies.bifurcation(sc, param="zeta", lo=0.1, hi=0.2, points=3,
                                                     run=quiet)),
        ("lo, hi", lambda: studies.bifurcation(sc, lo=0.8, hi=0.7, points=3, run=quiet)),
        ("points: need at least 2", lambda: studies.bifurcation(sc, lo=0.7, hi=0.8, points=1,
                                                                run=quiet)),
        ("directions", lambda: studies.bifurcation(sc, lo=0.7, hi=0.8, points=2,
                                                   directions=("left",), run=quiet)),
        ("grid", lambda: studies.basins(sc, grid=("psi2", "omega"), run=quiet)),
        ("ranges", lambda: studies.basins(sc, ranges=((1, 0), (0, 1)), run=quiet)),
        ("chunk", lambda: studies.BasinSettings(chunk=0)),
        ("settle_periods", lambda: studies.BasinSettings(min_periods=50, settle_periods=45)),
        ("periods", lambda: studies.BifurcationSettings(periods=0)),
        ("workers", lambda: studies.SweepOptions(workers=0)),
        ("t_transient, t_end", lambda: studies.poincare(sc, t_transient=10.0, t_end=5.0)),
        ("observable 'zO9'", lambda: studies.observable("zO9", sc.x0, sc.params)),
    ]
    for name, call in cases:
        with pytest.raises(ValueError, match=f"^{name}") as err:
            call()
        assert "--" not in str(err.value)  # a library error names parameters, not flags


@pytest.mark.parametrize("argv, flag", [
    (["bifurcation", GREEN_07885, "--range", "0.8:0.7"], "--range"),
    (["bifurcation", GREEN_07885, "--range", "0.7:0.8", "--points", "1"], "--points"),
    (["bifurcation", GREEN_07885, "--range", "0.7:0.8", "--param", "zeta"], "--param"),
    (["bifurcation", GREEN_07885, "--range", "0.7:0.8", "--observable", "zO9"], "--observable"),
    (["bifurcation", GREEN_07885, "--range", "0.7:0.8", "--directions", "left"], "--directions"),
    (["basins", GREEN_07885, "--grid", "psi2,omega"], "--grid"),
    (["basins", GREEN_07885, "--min-periods", "50", "--settle-periods", "45"], "--settle-periods"),
    (["basins", GREEN_07885, "--workers", "0"], "--workers"),
    (["basins", GREEN_07885, "--engine", "simulink"], "--engine"),
    (["poincare", GREEN_075, "--t-transient", "10", "--t-end", "5"], "--t-transient"),
    (["poincare", GREEN_075, "--trajectory", "9:3"], "--trajectory"),
])
def test_command_errors_name_the_flag(argv, flag, capsys):
    """Checked before anything runs: exit code 2 and a message that names the flag."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"error: {flag}" in err
