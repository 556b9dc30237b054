"""List the engines with their versions and declared capabilities."""
from __future__ import annotations

from ._common import dump_json


def add_arguments(parser):
    parser.add_argument("--json", action="store_true", help="a list of {name, version, capabilities}")


def run(args) -> int:
    from mbxval.engines import ENGINES, get_engine
    rows = []
    for name in ENGINES:
        try:
            rows.append(get_engine(name).describe())
        except ImportError as exc:
            rows.append({"name": name, "version": f"unavailable ({exc})", "capabilities": {}})
    if args.json:
        dump_json(rows)
        return 0
    for r in rows:
        caps = r["capabilities"]
        print(f"{r['name']:<17} {r['version']:<10} contact={','.join(caps.get('contact', []))} "
              f"integrators={','.join(caps.get('integrators', []))} "
              f"spectra={','.join(caps.get('spectra', []))}")
    return 0
