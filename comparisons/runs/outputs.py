"""Output locations checked by creating them, before any work.

A permission test is not enough (root passes every ``os.access`` check, yet nothing can be
created under ``/proc``), so :func:`check_output_dir` and :func:`check_output_file` do what the
command will do later -- make the missing folders, create a file there -- and then remove
what they made.  A location on a kernel filesystem (``/proc``, ``/sys``, ``/dev``, ...) is
refused outright: a file there is not an output but a kernel interface, and opening an
existing one for writing could change the system.  An existing output file is opened for
appending and closed, never written.  Errors are :class:`ValueError` (bad input, exit 2)
naming the flag (or the environment variable) and the location.

:func:`check_results_root` does this for the default results folder (``./results``,
``$MBXVAL_RESULTS``) where a command writes its run folder without ``--out``.
"""
from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path

__all__ = ["check_output_dir", "check_output_file", "check_results_root", "kernel_filesystem",
           "KERNEL_FILESYSTEMS", "results_root"]

#: filesystem types whose files are kernel interfaces, never outputs
KERNEL_FILESYSTEMS = frozenset({
    "proc", "sysfs", "devtmpfs", "devpts", "cgroup", "cgroup2", "securityfs", "debugfs", "tracefs",
    "configfs", "pstore", "bpf", "mqueue", "efivarfs", "binfmt_misc", "fusectl", "autofs", "hugetlbfs",
    "rpc_pipefs", "nsfs"})


def _mounts() -> list[tuple[str, str]]:
    try:
        text = Path("/proc/mounts").read_text()
    except OSError:
        return []
    out = []
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 3:
            out.append((parts[1].encode().decode("unicode_escape"), parts[2]))
    return out


def kernel_filesystem(path) -> str | None:
    """The type of the kernel filesystem ``path`` lies on (e.g. 'proc'), None for an ordinary one."""
    p = os.path.abspath(os.path.realpath(os.fspath(path)))
    best, kind = "", None
    for mount, fstype in _mounts():
        inside = p == mount or p.startswith(mount.rstrip("/") + "/")
        if inside and len(mount) >= len(best):
            best, kind = mount, fstype
    if kind in KERNEL_FILESYSTEMS:
        return kind
    if kind is None and (p == "/proc" or p.startswith(("/proc/", "/sys/", "/dev/"))):
        return "proc" if p.startswith("/proc") else "sysfs" if p.startswith("/sys") else "devtmpfs"
    return None


def _refuse_kernel(path: Path, flag: str) -> None:
    kind = kernel_filesystem(path)
    if kind:
        raise ValueError(f"{flag} {path}: is on the kernel filesystem {kind}, not a place for outputs; "
                         "choose a folder on disk")


def _why(exc: OSError) -> str:
    return exc.strerror or errno.errorcode.get(exc.errno or 0, str(exc))


def _make_dirs(path: Path, flag: str, shown: Path) -> list[Path]:
    """Create ``path`` and its missing parents; returns those created (deepest last)."""
    path = Path(os.path.abspath(path))  # 'new/..' names a folder to make only once
    missing = []
    probe = path
    while not probe.exists():
        missing.append(probe)
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{flag} {shown}: {probe} is a file, not a folder")
    made = []
    try:
        for d in reversed(missing):
            d.mkdir()
            made.append(d)
    except OSError as exc:
        _remove(made)
        raise ValueError(f"{flag} {shown}: cannot create the folder {d} ({_why(exc)})") from None
    return made


def _remove(made: list[Path]) -> None:
    for d in reversed(made):
        try:
            d.rmdir()
        except OSError:
            pass


def check_output_dir(path, flag: str) -> Path:
    """A folder to write into, checked by creating it (and a file in it), then removing what the
    check made; a ValueError naming ``flag`` if that fails."""
    path = Path(path)
    _refuse_kernel(path, flag)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{flag} {path}: is a file; a folder is needed")
    made = _make_dirs(path, flag, path)
    try:
        fd, name = tempfile.mkstemp(prefix=".mbxval-check-", dir=path)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise ValueError(f"{flag} {path}: cannot write there ({_why(exc)})") from None
    finally:
        _remove(made)
    return path


def check_output_file(path, flag: str) -> Path:
    """A file to write, checked by creating it (an existing one: opened for appending, unchanged),
    then removing what the check made; a ValueError naming ``flag`` if that fails."""
    path = Path(path)
    _refuse_kernel(path, flag)
    if path.is_dir():
        raise ValueError(f"{flag} {path}: is a folder; a file name is needed")
    if path.exists():
        if not path.is_file():
            raise ValueError(f"{flag} {path}: is not a regular file (a device, a pipe?); give a file name")
        try:
            with open(path, "ab"):
                pass
        except OSError as exc:
            raise ValueError(f"{flag} {path}: cannot be written ({_why(exc)})") from None
        return path
    made = _make_dirs(path.parent, flag, path)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        os.close(fd)
        os.unlink(path)
    except OSError as exc:
        raise ValueError(f"{flag} {path}: cannot be created ({_why(exc)})") from None
    finally:
        _remove(made)
    return path


def results_root() -> Path:
    """The default results folder: ``$MBXVAL_RESULTS``, else ``./results``."""
    env = os.environ.get("MBXVAL_RESULTS")
    if env is None:
        return Path("results")
    if not env.strip():
        raise ValueError("MBXVAL_RESULTS: is empty; unset it (results go to ./results) or give a folder")
    return Path(env)


def check_results_root(command: str) -> Path:
    """The folder where ``command`` writes its run folder without ``--out``, checked by creating it."""
    root = results_root()
    where = "$MBXVAL_RESULTS" if "MBXVAL_RESULTS" in os.environ else "results folder (set $MBXVAL_RESULTS or --out)"
    check_output_dir(root / command, where)
    return root
