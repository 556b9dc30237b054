"""The Siconos plugins of a chain: C source from :mod:`.equations`, compiled once with gcc into
mbxval's cache folder (``siconos/`` under :func:`mbxval.engines.plumbing.cache_dir`).

The library is named by a hash of the physical parameters it compiles in (all but the forcing,
which each run passes as the DS's parameters z) and of this package's generator, so a second
engine for the same chain (any process), at any forcing, loads the compiled file without SymPy
work.
Siconos is given the library as an absolute path without the ``.so`` suffix (its plugin
manager appends it).
"""
from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

from mbxval.reference.results import EngineError

from ..plumbing import cache_dir, find_compiler

__all__ = ["plugin_library", "GENERATOR_VERSION"]

#: bump when :mod:`.equations` changes what it writes
GENERATOR_VERSION = "4"


def _key(physical) -> str:
    ph = physical
    # the forcing is not compiled in (the DS's parameters z, .forcing.FORCING_Z)
    fields = (ph.mass, ph.length, ph.com, ph.inertia, ph.gravity, ph.joint_damping, ph.wall_depth)
    text = GENERATOR_VERSION + repr(tuple(map(repr, fields)))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def plugin_library(physical) -> str:
    """The compiled plugins of ``physical`` (built if missing): an absolute path without '.so'."""
    folder = cache_dir() / "siconos"
    stem = folder / f"chain_{_key(physical)}"
    lib = stem.with_suffix(".so")
    if lib.exists():
        return str(stem)
    from .equations import c_source, derive  # SymPy only when a library must be written

    folder.mkdir(parents=True, exist_ok=True)
    source = c_source(derive(physical))
    cc = find_compiler()
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        src = Path(tmp) / "chain.c"
        src.write_text(source)
        out = Path(tmp) / "chain.so"
        cmd = cc.split() + ["-O2", "-shared", "-fPIC", "-o", str(out), str(src), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise EngineError("siconos: compiling the chain's plugins failed "
                              f"({' '.join(cmd[:1])}): {proc.stderr.strip()[-400:]}")
        os.replace(out, lib)  # atomic: a concurrent builder writes the same bytes
    return str(stem)
