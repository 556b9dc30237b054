"""Exclusive locks on what a command writes (a results store, an output folder), with their owner.

A lock is an advisory ``fcntl.flock`` on ``PATH.lock``, which also records who holds it: the
process id, the host, when the process started and when it took the lock, and its command
line.  The kernel releases a flock when its process dies, so a lock file left behind by a
killed run is stale by construction and the next run takes it; when the flock is held, the
record says by whom, and a record whose process is gone (same host: no such pid, or a pid
reused by a process that started later) names the processes that still hold the file open
(workers left over from it) instead of a dead owner.

A lock file can be deleted under a running command; whatever it protects therefore takes its
own flock too (:func:`flock_file`: the results store locks the store file itself), so a
second writer is refused even then.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import socket
import sys
from pathlib import Path

__all__ = ["acquire_lock", "release_lock", "flock_file", "owner_record", "describe_owner", "LockError"]


class LockError(ValueError):
    """Another process holds the lock (bad input: choose another output, or wait)."""


def _process_start(pid: int) -> int | None:
    """The start time of process ``pid`` in clock ticks since boot (Linux), None if unknown."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:  # the command name (field 2) may hold spaces and parentheses: split after its ')'
        return int(text[text.rindex(")") + 2:].split()[19])
    except (ValueError, IndexError):
        return None


def owner_record() -> dict:
    """Who this process is: pid, host, process start (clock ticks since boot), lock time, command."""
    return {"pid": os.getpid(), "host": socket.gethostname(), "process_start": _process_start(os.getpid()),
            "since": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "command": " ".join(["mbxval", *sys.argv[1:]])[:200]}


def _alive(owner: dict) -> bool | None:
    """Whether the process of an owner record still runs (None: cannot tell, another host)."""
    if owner.get("host") != socket.gethostname() or not isinstance(owner.get("pid"), int):
        return None
    pid = owner["pid"]
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        pass
    start = owner.get("process_start")
    now = _process_start(pid)
    return not (start is not None and now is not None and now != start)


def _holders(path: Path) -> list[int]:
    """Processes (Linux) that have ``path`` open, this one excluded (best effort)."""
    try:
        target = os.stat(path)
    except OSError:
        return []
    found = []
    for proc in Path("/proc").glob("[0-9]*"):
        if int(proc.name) == os.getpid():
            continue
        try:
            for fd in (proc / "fd").iterdir():
                try:
                    st = os.stat(fd)
                except OSError:
                    continue
                if (st.st_ino, st.st_dev) == (target.st_ino, target.st_dev):
                    found.append(int(proc.name))
                    break
        except OSError:
            continue
    return sorted(found)


def describe_owner(text: str, lock_path: Path) -> str:
    """A lock file's record as a phrase: 'mbxval process 12 on host h since ...' (or, when that
    process is gone, the processes still holding the lock)."""
    try:
        owner = json.loads(text)
    except (json.JSONDecodeError, TypeError):
        owner = None
    if not isinstance(owner, dict):
        return " ".join(str(text).split())[:200] or "another process"
    who = (f"mbxval process {owner.get('pid')} on host {owner.get('host')} since {owner.get('since')}"
           f" ({owner.get('command', '')})")
    if _alive(owner) is False:
        held = _holders(lock_path)
        return (f"processes {', '.join(map(str, held)) or '(unknown)'} left over from {who}, which is "
                "no longer running (stop them, then retry)")
    return who


def flock_file(fh, what: str, flag: str, lock_path: Path | None = None) -> None:
    """An exclusive flock on the open file ``fh``; a :class:`LockError` naming ``what`` (and the
    owner recorded in ``lock_path``, if any) when another process holds it."""
    import fcntl
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        holder = "another process"
        if lock_path is not None:
            try:
                holder = describe_owner(lock_path.read_text(), lock_path)
            except OSError:
                holder = "another process (its lock file was removed)"
        raise LockError(f"{what}: in use by {holder}; wait for it or use another {flag}") from None


def acquire_lock(path: Path, what: str, flag: str):
    """An exclusive lock beside ``path`` (``PATH.lock``), held by this process until
    :func:`release_lock`, recording its owner; a :class:`LockError` naming ``what`` and the
    owner when another process holds it.  A lock file whose process died is taken over."""
    path = Path(path)
    lock_path = path.with_name(path.name + ".lock")
    fh = open(lock_path, "a+")
    try:
        flock_file(fh, what, flag, lock_path)
    except LockError:
        fh.close()
        raise
    fh.seek(0)
    fh.truncate()
    fh.write(json.dumps(owner_record()) + "\n")
    fh.flush()
    return fh


def release_lock(fh):
    """Give up a lock of :func:`acquire_lock` (its file removed, if it is still ours)."""
    if fh is None or fh.closed:
        return
    try:
        if os.path.samestat(os.fstat(fh.fileno()), os.stat(fh.name)):
            os.unlink(fh.name)
    except OSError:
        pass
    fh.close()
