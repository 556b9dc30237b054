"""The ``mbxval`` command line.

Each subcommand lives in its own module of this package that defines
``add_arguments(parser)`` and ``run(args) -> int`` and does three things:
parse, call the library (:mod:`mbxval.comparisons.analysis`, ``.runs``,
``.studies``, ``.report``), print.  Its docstring's first line is the
subcommand's help.  The CLI is a leaf: no library module imports it.
"""
from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand -> module implementing it
COMMANDS = {
    "crosscheck": "mbxval.comparisons.cli.crosscheck",
    "scenarios": "mbxval.comparisons.cli.scenarios",
    "engines": "mbxval.comparisons.cli.engines",
    "simulate": "mbxval.comparisons.cli.simulate",
    "lyapunov": "mbxval.comparisons.cli.lyapunov",
    "bench": "mbxval.comparisons.cli.bench",
    "bifurcation": "mbxval.comparisons.cli.bifurcation",
    "poincare": "mbxval.comparisons.cli.poincare",
    "basins": "mbxval.comparisons.cli.basins",
    "compare": "mbxval.comparisons.cli.compare",
    "check": "mbxval.comparisons.cli.check",
    "report": "mbxval.comparisons.cli.report",
}


def _available():
    for name, module in COMMANDS.items():
        try:
            yield name, importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mbxval",
        description="Cross-validation harness for multibody engines on the impacting triple "
                    "pendulum of Awrejcewicz, Kudra & Lamarque (DETC2001/VIB-21451).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, mod in _available():
        doc = (mod.__doc__ or name).strip()
        p = sub.add_parser(name, help=doc.splitlines()[0], description=doc,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    from mbxval.reference import EngineError, ParameterError, ScenarioError, SimulationError
    try:
        return int(args._run(args) or 0)
    except (ScenarioError, ParameterError, SimulationError, EngineError, ValueError) as exc:
        print(f"mbxval {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"mbxval {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
