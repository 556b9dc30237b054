"""The ``mbxval`` command line.

Each subcommand lives in its own module of this package that defines
``add_arguments(parser)`` and ``run(args) -> int`` and does three things:
parse, call the library (:mod:`mbxval.comparisons.analysis`, ``.runs``,
``.studies``, ``.report``), print.  Its docstring's first line is the
subcommand's help.  The CLI is a leaf: no library module imports it.

Exit codes (the same for every command; ``mbxval --help`` repeats them):

* 0 -- success;
* 1 -- a comparison or check failed, or a run stopped early with a named status
  (impact accumulation, non-finite state, wall-clock limit, ...);
* 2 -- bad input (a flag, a scenario or profile file, an option), reported in one
  line naming the flag or field, before any computation where it can be checked;
* 3 -- an internal error (a crash of mbxval or of an engine library), in one line;
  ``--debug`` adds the traceback;
* 130 -- interrupted (Ctrl-C); sweeps keep every finished point in their store.

``mbxval --version`` prints mbxval's version and every engine library's; ``--debug`` (before
or after the command) shows tracebacks and the numerical libraries' warnings.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import sys
import traceback
import warnings

#: subcommand -> module implementing it
COMMANDS = {
    "crosscheck": "mbxval.comparisons.cli.crosscheck",
    "scenarios": "mbxval.comparisons.cli.scenarios",
    "engines": "mbxval.comparisons.cli.engines",
    "simulate": "mbxval.comparisons.cli.simulate",
    "audit": "mbxval.comparisons.cli.audit",
    "lyapunov": "mbxval.comparisons.cli.lyapunov",
    "bench": "mbxval.comparisons.cli.bench",
    "bifurcation": "mbxval.comparisons.cli.bifurcation",
    "continuation": "mbxval.comparisons.cli.continuation",
    "curves": "mbxval.comparisons.cli.curves",
    "dynamics": "mbxval.comparisons.cli.dynamics",
    "poincare": "mbxval.comparisons.cli.poincare",
    "basins": "mbxval.comparisons.cli.basins",
    "map": "mbxval.comparisons.cli.map",
    "compare": "mbxval.comparisons.cli.compare",
    "check": "mbxval.comparisons.cli.check",
    "report": "mbxval.comparisons.cli.report",
    "workprecision": "mbxval.comparisons.cli.workprecision",
    "calibrate": "mbxval.comparisons.cli.calibrate",
    "tolerances": "mbxval.comparisons.cli.tolerances",
    "conformance": "mbxval.comparisons.cli.conformance",
}


EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

EPILOG = """exit codes: 0 success; 1 a comparison or check failed, or a run stopped early with a
named status; 2 bad input (one line naming the flag or field); 3 internal error (one line;
--debug shows the traceback); 130 interrupted."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2) instead of a usage block."""

    def error(self, message):
        if message.startswith("argument "):  # "argument --points: ..." -> "--points: ..."
            message = message[len("argument "):]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {shorten(message)} (see {self.prog} --help)\n")


def _available():
    for name, module in COMMANDS.items():
        yield name, importlib.import_module(module)


def _debug_flag(parser, default):
    parser.add_argument("--debug", action="store_true", default=default,
                        help="show the traceback of an internal error")


def build_parser() -> argparse.ArgumentParser:
    # --debug before the command (mbxval --debug simulate ...) or after it: the subcommand's
    # copy has no default of its own, so it never resets the one given before the command
    common = argparse.ArgumentParser(add_help=False)
    _debug_flag(common, argparse.SUPPRESS)
    parser = _Parser(
        prog="mbxval", epilog=EPILOG,
        description="Cross-validation harness for multibody engines on the impacting triple "
                    "pendulum of Awrejcewicz, Kudra & Lamarque (DETC2001/VIB-21451).")
    _debug_flag(parser, False)
    parser.add_argument("--version", action="store_true",
                        help="print the version of mbxval and of every engine's library, and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, mod in _available():
        doc = (mod.__doc__ or name).strip()
        p = sub.add_parser(name, help=doc.splitlines()[0], description=doc, epilog=EPILOG,
                           parents=[common], formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


#: longest message printed whole; a longer one keeps its head (the flag or field it names) and
#: its tail (the advice), so a huge value given on the command line is not echoed back whole
MAX_MESSAGE = 400


def shorten(text: str, limit: int = MAX_MESSAGE) -> str:
    """``text`` on one line, at most about ``limit`` characters (the middle left out)."""
    text = " ".join(str(text).split())
    if len(text) <= limit:
        return text
    head, tail = (2 * limit) // 3, limit // 4
    return f"{text[:head]} ... ({len(text) - head - tail} characters left out) ... {text[-tail:]}"


def _one_line(exc: BaseException) -> str:
    return shorten(str(exc)) or type(exc).__name__


def versions_text() -> str:
    """mbxval's version and every engine's library version (``mbxval --version``)."""
    from importlib import metadata

    from mbxval.engines import ENGINES, get_engine
    try:
        own = metadata.version("mbxval")
    except metadata.PackageNotFoundError:
        own = "unknown (not installed)"
    lines = [f"mbxval {own}"]
    for name in ENGINES:
        try:
            version = get_engine(name).describe()["version"]
        except ImportError as exc:
            version = f"unavailable ({type(exc).__name__}: {exc})"
        lines.append(f"  {name:<20} {shorten(version, 200)}")
    return "\n".join(lines)


@contextlib.contextmanager
def _warnings(name: str, debug: bool):
    """Warnings on stderr as one line each ('mbxval CMD: warning: ...'); the numerical libraries'
    RuntimeWarnings (overflow in a run that then stops with a named status) only with --debug."""
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{name}: warning: {shorten(str(message))}", file=sys.stderr)
    with warnings.catch_warnings():
        warnings.showwarning = show
        if not debug:
            warnings.simplefilter("ignore", RuntimeWarning)
        yield


def _check_environment() -> None:
    """The environment's values, validated once before any command's work: the memory limit
    and, when set, the compiled reference's cache folder (checked by creating it)."""
    import os

    from ..runs.limits import memory_limit
    from ..runs.outputs import check_output_dir
    memory_limit()
    cache = os.environ.get("MBXVAL_CACHE")
    if cache:
        check_output_dir(os.path.expanduser(cache), "$MBXVAL_CACHE")


def main(argv=None) -> int:
    """Run ``mbxval`` with ``argv``; returns the exit code (see the module docstring)."""
    from mbxval.reference import EngineError, SimulationError
    from mbxval.reference.clock import WallClockExpired
    from mbxval.reference.results import RunStopped
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or an argparse error (2, already printed)
        return int(exc.code or 0)
    if args.version:
        print(versions_text())
        return EXIT_OK
    if not getattr(args, "_run", None):
        parser.print_help()
        return EXIT_BAD_INPUT
    name = f"mbxval {args.command}"
    try:
        with _warnings(name, args.debug):
            _check_environment()
            return int(args._run(args) or 0)
    except RunStopped as exc:
        print(f"{name}: {exc.status.name}: {_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILED
    except WallClockExpired as exc:  # the command's wall-clock limit: a run stopped early
        print(f"{name}: TIME_LIMIT: {shorten(exc.message)}", file=sys.stderr)
        return EXIT_FAILED
    except (ValueError, SimulationError) as exc:   # scenario, parameter, option, flag, state
        print(f"{name}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # output piped into e.g. `head`: end quietly
        sys.stdout = None
        return EXIT_OK
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (EngineError, Exception) as exc:  # noqa: BLE001 - the contract: one line, exit 3
        if args.debug:
            traceback.print_exc()
        kind = "engine error" if isinstance(exc, EngineError) else "internal error"
        print(f"{name}: {kind}: {type(exc).__name__}: {_one_line(exc)}"
              + ("" if args.debug else " (run with --debug for the traceback)"), file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
