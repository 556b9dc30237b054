"""List the registered engines (mbxval's and plug-ins') with their versions, declared
capabilities, the package that provides each, and for an engine whose library is missing here
why and how to install it."""
from __future__ import annotations

from ._common import dump_json


def add_arguments(parser):
    parser.add_argument("--json", action="store_true", help="a list of {name, version, available, "
                        "unavailable_reason, install, provided_by, capabilities}")


def rows() -> list[dict]:
    from mbxval.engines import ENGINES, get_engine, install_hint, provided_by, unavailable_reason
    out = []
    for name in ENGINES:
        why = unavailable_reason(name)
        try:
            row = get_engine(name).describe()
        except (ImportError, TypeError) as exc:
            row = {"name": name, "version": "unavailable", "capabilities": {}, "doc": ""}
            why = why or f"{type(exc).__name__}: {exc}"
        row.update(available=why is None, unavailable_reason=why, install=install_hint(name),
                   provided_by=provided_by(name))
        out.append(row)
    return out


def run(args) -> int:
    listed = rows()
    if args.json:
        dump_json(listed)
        return 0
    for r in listed:
        caps = r["capabilities"]
        origin = "" if r["provided_by"] == "mbxval" else f"  [plug-in: {r['provided_by']}]"
        if not r["available"]:
            print(f"{r['name']:<20} unavailable: {r['unavailable_reason']}{origin}")
            continue
        print(f"{r['name']:<20} {r['version']:<10} contact={','.join(caps.get('contact', []))} "
              f"integrators={','.join(caps.get('integrators', []))} "
              f"spectra={','.join(caps.get('spectra', []))}{origin}")
    return 0
