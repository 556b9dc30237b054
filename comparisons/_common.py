"""Small helpers shared by the command modules (scenario arguments, JSON output)."""
from __future__ import annotations

import json
import math
import sys

import numpy as np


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


def _clean(obj):
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else (None if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def dump_json(obj, stream=None):
    """Write ``obj`` as JSON (numpy values converted, non-finite floats as strings/null)."""
    json.dump(_clean(obj), stream or sys.stdout, indent=2)
    (stream or sys.stdout).write("\n")
