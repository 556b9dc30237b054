"""Property-based: generated scenario files and flag values, extreme floats included, never
make a command crash (exit 3) or hang; bad input is exit 2 in one line.

Every command here runs in this process under small limits (a run's wall-clock limit of a
couple of seconds, a sweep's of two seconds, a small memory limit), so each example is short
whatever the values, and the whole file takes well under a minute.
"""
from __future__ import annotations

import contextlib
import io
import math
import tempfile
import time
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mbxval.comparisons.cli import main
from mbxval.reference.scenario import BUILTIN_DIR

#: seconds an example may take at most (generous: hang detection, not speed)
BOUND = 30.0
EXAMPLES = settings(max_examples=15, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

EXTREME = [0.0, -0.0, 5e-324, 1e-320, 1e-300, 1e-16, 1e-9, 0.5, 1.0, 3.0, 1e9, 1e15, 1e200, 1e300,
           1.7976931348623157e308, -1.0, -1e-300, -1e300, math.inf, -math.inf, math.nan]
floats = st.one_of(st.sampled_from(EXTREME), st.floats(allow_nan=True, allow_infinity=True),
                   st.floats(min_value=-10, max_value=10))
values = st.one_of(floats, st.integers(min_value=-2**70, max_value=2**70), st.booleans(),
                   st.text(alphabet="abcx1.-e ", max_size=8))


def near(lo, hi, *, integer=False):
    """Mostly ordinary values in [lo, hi] (so that runs happen), sometimes anything."""
    ordinary = st.integers(min_value=int(lo), max_value=int(hi)) if integer else st.floats(min_value=lo, max_value=hi)
    return st.integers(min_value=0, max_value=5).flatmap(lambda k: values if k == 0 else ordinary)


def flag(name, value) -> str:
    """--name=value (a value may start with '-')."""
    return f"--{name}={value}"


@pytest.fixture(autouse=True)
def small_limits(monkeypatch, tmp_path):
    """A small memory limit, short sweep and command limits, results under tmp_path."""
    from mbxval.comparisons.cli import _budget, basins, bifurcation
    monkeypatch.setenv("MBXVAL_MEMORY_LIMIT", "0.05")
    monkeypatch.setenv("MBXVAL_RESULTS", str(tmp_path / "results"))
    monkeypatch.setattr(_budget, "RUN_LIMIT", 3.0)
    for mod in (basins, bifurcation):
        monkeypatch.setattr(mod, "SWEEP_TIME_LIMIT", 2.0)
    import mbxval.comparisons.cli._common as common
    monkeypatch.setattr(common, "SWEEP_TIME_LIMIT", 2.0)


def _run(argv) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    start = time.monotonic()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    took = time.monotonic() - start
    text = err.getvalue()
    assert code in (0, 1, 2), f"exit {code} for {argv!r}: {text[-2000:]}"
    if code == 2:
        lines = [ln for ln in text.splitlines() if ln.strip()]
        assert len(lines) == 1, f"{argv!r}: {text[-2000:]}"
        assert "Traceback" not in text
    assert took < BOUND, f"{argv!r} took {took:.1f} s"
    return code, text


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'


def _toml(data: dict) -> str:
    lines = []
    for k, v in data.items():
        if not isinstance(v, (dict, list)) or (isinstance(v, list) and not (v and isinstance(v[0], dict))):
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines.append(f"[[{k}]]")
                lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


ND_FIELDS = [("nondimensional", k) for k in ("beta2", "mu2", "nu12", "c1", "q1", "omega1", "eta",
                                             "lambda2", "e")] + \
            [("initial", "t0"), ("run", "t_end"), ("run", "dt_out"), ("run", "steps_per_period"),
             ("run", "rtol"), ("run", "atol"), ("run", "event_tol"), ("lyapunov", "t_end")]
PH_FIELDS = [("forcing", "amplitude"), ("forcing", "frequency"), ("wall", "depth"), ("wall", "restitution"),
             ("top", "gravity"), ("rods", "length"), ("rods", "mass"), ("rods", "inertia"), ("rods", "com")]


def _scenario(base: str, changes, psi=None) -> Path:
    data = tomllib.loads((BUILTIN_DIR / f"{base}.toml").read_text())
    data.setdefault("run", {})["t_end"] = min(data.get("run", {}).get("t_end", 5.0), 5.0)
    for (table, key), value in changes:
        if table == "top":
            data[key] = value
        elif table == "rods":
            data["rods"][0][key] = value
        else:
            data.setdefault(table, {})[key] = value
    if psi is not None:
        data["initial"]["psi"] = psi
    fd, name = tempfile.mkstemp(suffix=".toml")
    with open(fd, "w") as fh:
        fh.write(_toml(data))
    return Path(name)


@EXAMPLES
@given(changes=st.lists(st.tuples(st.sampled_from(ND_FIELDS), values), min_size=1, max_size=3),
       psi=st.none() | st.lists(floats, min_size=3, max_size=3))
def test_generated_nondimensional_scenarios(changes, psi):
    path = _scenario("impacting-periodic", changes, psi)
    try:
        _run(["simulate", path, "--quiet", "--option", "wall_clock_limit=2"])
    finally:
        path.unlink()


@EXAMPLES
@given(changes=st.lists(st.tuples(st.sampled_from(PH_FIELDS), values), min_size=1, max_size=3))
def test_generated_physical_scenarios(changes):
    path = _scenario("unequal-rods", changes)
    try:
        _run(["simulate", path, "--quiet", "--option", "wall_clock_limit=2"])
    finally:
        path.unlink()


@EXAMPLES
@given(t_end=near(0.5, 20.0), dt_out=near(0.01, 1.0), steps=near(8, 4000, integer=True), rtol=near(1e-12, 1e-3))
def test_simulate_flags(t_end, dt_out, steps, rtol):
    _run(["simulate", "smooth", "--quiet", flag("t-end", t_end), flag("dt-out", dt_out),
          "--option", f"steps_per_period={steps}", "--option", f"rtol={rtol}", "--option", "wall_clock_limit=2"])


@EXAMPLES
@given(t_transient=near(0.0, 10.0), span=near(1.0, 40.0), blocks=near(2, 30, integer=True))
def test_lyapunov_flags(t_transient, span, blocks):
    try:
        t_end = t_transient + span
    except TypeError:  # a value that is no number: passed on as it is
        t_end = span
    _run(["lyapunov", "smooth", "--quiet", flag("t-transient", t_transient), flag("t-end", t_end),
          flag("blocks", blocks), "--option", "wall_clock_limit=2"])


@EXAMPLES
@given(resolution=st.one_of(near(1, 3, integer=True), st.integers(min_value=-3, max_value=10**9)),
       min_p=near(1, 40, integer=True), settle=near(40, 120, integer=True), max_p=near(120, 200, integer=True),
       chunk=near(1, 20, integer=True), tol=near(1e-12, 1e-3))
def test_basins_flags(resolution, min_p, settle, max_p, chunk, tol):
    _run(["basins", "paper-q07885-green", "--quiet", "--workers", "1", "--store", "", "--exponent-periods", "0",
          flag("resolution", resolution), flag("min-periods", min_p), flag("settle-periods", settle),
          flag("max-periods", max_p), flag("chunk", chunk), flag("tol", tol)])


@EXAMPLES
@given(states=near(1, 20, integer=True), seed=values)
def test_crosscheck_flags(states, seed):
    _run(["crosscheck", flag("states", states), flag("seed", seed)])
