"""Small helpers shared by the command modules: scenario arguments, KEY=VALUE lists, JSON output."""
from __future__ import annotations

import json
import sys
import tomllib

from ..runs.store import jsonable


def add_scenario_argument(parser, *, optional: bool = False):
    """SCENARIO positional plus the ``--set key=value`` overrides every command takes."""
    parser.add_argument("scenario", nargs="?" if optional else None,
                        help="built-in scenario name (see `mbxval scenarios`) or a TOML file")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario field, e.g. --set run.t_end=50 "
                             "--set nondimensional.q1=0.7885 (repeatable)")


def scenario_from_args(args):
    from mbxval.reference import load_scenario
    return load_scenario(args.scenario, args.set)


def dump_json(obj, stream=None):
    """Write ``obj`` as JSON (numpy values converted, non-finite floats as strings/null)."""
    json.dump(jsonable(obj), stream or sys.stdout, indent=2)
    (stream or sys.stdout).write("\n")


def parse_options(items, flag: str = "--option") -> dict:
    """``KEY=VALUE`` strings -> dict (values parsed as TOML scalars, else kept as strings)."""
    out = {}
    for item in items or ():
        if "=" not in item:
            raise ValueError(f"{flag} {item!r}: expected KEY=VALUE, e.g. integrator=dopri5")
        key, raw = item.split("=", 1)
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        out[key.strip().replace("-", "_")] = value
    return out


def parse_perturbations(specs) -> dict[str, list[str]]:
    """``["ENGINE:KEY=VALUE", ...]`` -> {engine: [KEY=VALUE, ...]} (engine names checked)."""
    from mbxval.engines import ENGINES
    out: dict[str, list[str]] = {}
    for spec in specs or ():
        engine, sep, assignment = str(spec).partition(":")
        if not sep or "=" not in assignment or not engine:
            raise ValueError(f"--perturb {spec!r}: expected ENGINE:KEY=VALUE, "
                             "e.g. pinocchio:wall.restitution=0.9")
        if engine not in ENGINES:
            raise ValueError(f"--perturb {spec!r}: unknown engine {engine!r} "
                             f"(known: {', '.join(ENGINES)})")
        out.setdefault(engine, []).append(assignment.strip())
    return out


def add_sweep_arguments(parser, study: str):
    """The options every sweep command shares: parallelism, store, progress."""
    g = parser.add_argument_group("parallel sweep")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: all cores; 1 runs in this process)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on an existing Dask distributed cluster, e.g. tcp://host:8786 "
                        "(needs `pip install mbxval[dask]` here and on the workers)")
    g.add_argument("--store", default=f"mbxval-store/{study}-{{scenario}}-{{hash}}.jsonl",
                   metavar="PATH",
                   help="results store (JSON lines, one per finished point); {scenario} and "
                        "{hash} (of the settings) are filled in (default: %(default)s)")
    g.add_argument("--resume", action="store_true",
                   help="reuse the finished points of the store (same settings) instead of "
                        "starting it afresh")
    g.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
