"""Running the ``mbxval`` command line in the test's process, its output captured (shared by the
tests that check exit codes and messages)."""
from __future__ import annotations

import contextlib
import io

from mbxval.comparisons.cli import main


def run_cli(argv) -> tuple[int, str, str]:
    """``(exit code, stdout, stderr)`` of ``mbxval *argv``."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()
