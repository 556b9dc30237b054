"""``python -m mbxval.comparisons.cli``: the same as the ``mbxval`` command."""
import sys

from . import main

sys.exit(main())
