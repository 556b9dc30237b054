"""The ``mbxval`` command line.

Each subcommand lives in its own module of :mod:`mbxval.comparisons` that
defines ``add_arguments(parser)`` and ``run(args) -> int``; its docstring's
first line is the subcommand's help.  Modules are imported only when their
command runs (``--help`` of the top level imports them to read their help).
"""
from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand -> module implementing it
COMMANDS = {
    "crosscheck": "mbxval.comparisons.crosscheck",
    "scenarios": "mbxval.comparisons.scenarios_cmd",
    "engines": "mbxval.comparisons.engines_cmd",
    "simulate": "mbxval.comparisons.simulate_cmd",
    "lyapunov": "mbxval.comparisons.lyapunov_cmd",
    "bench": "mbxval.comparisons.bench",
    "bifurcation": "mbxval.comparisons.bifurcation_cmd",
    "poincare": "mbxval.comparisons.poincare_cmd",
    "basins": "mbxval.comparisons.basins_cmd",
    "compare": "mbxval.comparisons.compare_cmd",
    "check": "mbxval.comparisons.check",
    "report": "mbxval.comparisons.report",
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
