"""List the built-in scenarios, or print one as TOML to copy and edit.

  mbxval scenarios              one line per built-in scenario
  mbxval scenarios show NAME    the scenario's TOML text
"""
from __future__ import annotations

from ._common import dump_json


def add_arguments(parser):
    parser.add_argument("action", nargs="?", choices=["list", "show"], default="list")
    parser.add_argument("name", nargs="?", help="scenario to show")
    parser.add_argument("--json", action="store_true", help="machine-readable list")


def run(args) -> int:
    from mbxval.reference.scenario import builtin_scenarios, load_scenario, scenario_toml
    names = builtin_scenarios()
    if args.action == "show":
        if not args.name:
            raise ValueError("scenarios show: give a NAME (see `mbxval scenarios`)")
        if args.name not in names:
            raise ValueError(f"scenario {args.name!r}: not a built-in ({', '.join(names)})")
        print(scenario_toml(args.name), end="")
        return 0
    rows = []
    for name in names:
        sc = load_scenario(name)
        rows.append({"name": name, "units": sc.units, "q1": sc.params.q1, "e": sc.params.e,
                     "wall": sc.params.has_wall, "t_end": sc.run.t_end, "description": sc.description})
    if args.json:
        dump_json(rows)
    else:
        width = max(len(r["name"]) for r in rows)
        for r in rows:
            print(f"{r['name']:<{width}}  {r['description']}")
    return 0
