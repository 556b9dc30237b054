"""The Siconos worker: a persistent process under the system Python that owns every Siconos object.

Siconos (Debian's ``python3-siconos``) is built against the system's NumPy 1.x and cannot be
imported next to mbxval's NumPy 2, so the engine (:mod:`.connection`) starts this script once per
engine instance with ``/usr/bin/python3`` and talks to it over its standard input and output.
This file and :mod:`worker_runs` import nothing but the standard library, NumPy and Siconos
(they are run as scripts, not as part of the mbxval package).

Protocol: frames of a 4-byte big-endian length and a pickle (protocol 4) of plain Python
values only (dicts, lists, floats, strings: no arrays, whose pickles differ between NumPy
versions).  The worker first sends ``{"hello": version}``, then answers each request
``{"op": ...}`` with one reply: ``{"ok": value}`` or ``{"error": message, "kind": ...}``.
During a long run it sends ``{"progress": t}`` frames (at most ten a second) and reads one
answer to each (``{"go": True}`` or ``{"stop": message}``): that is how the parent's
wall-clock limit and progress bars reach into the run.

The C++ layer prints to file descriptor 1; the protocol uses a duplicate of it, and fd 1 is
pointed at the worker's standard error, so nothing Siconos prints can corrupt a frame.  The
worker ends on end of input, and a watchdog thread ends it when its parent process is gone.
"""
from __future__ import annotations

import os
import pickle
import struct
import sys
import threading
import time
import traceback

_PROTO_OUT = None
_PROTO_IN = None


def send(obj) -> None:
    data = pickle.dumps(obj, protocol=4)
    _PROTO_OUT.write(struct.pack(">I", len(data)) + data)
    _PROTO_OUT.flush()


def recv():
    head = _PROTO_IN.read(4)
    if len(head) < 4:
        return None
    (n,) = struct.unpack(">I", head)
    data = _PROTO_IN.read(n)
    if len(data) < n:
        return None
    return pickle.loads(data)


class Progress:
    """Reports the time reached to the parent at most every ``every`` seconds of wall time and
    returns the parent's stop message, if any (the parent's wall-clock limit)."""

    def __init__(self, every: float = 0.1):
        self.every = every
        self.last = time.perf_counter()

    def check(self, t_nd: float):
        now = time.perf_counter()
        if now - self.last < self.every:
            return None
        self.last = now
        send({"progress": float(t_nd)})
        answer = recv()
        if answer is None:
            os._exit(0)  # the parent is gone
        return answer.get("stop")


def _watchdog(parent: int) -> None:
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(0)


def main() -> int:
    global _PROTO_OUT, _PROTO_IN
    _PROTO_OUT = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # whatever C++ prints goes to stderr, never into a frame
    sys.stdout = sys.stderr
    _PROTO_IN = sys.stdin.buffer
    threading.Thread(target=_watchdog, args=(os.getppid(),), daemon=True).start()
    try:
        import worker_runs
    except Exception as exc:  # siconos or numpy missing or broken
        send({"error": f"cannot import Siconos: {type(exc).__name__}: {exc}", "kind": "import"})
        return 1
    send({"hello": worker_runs.version()})
    while True:
        req = recv()
        if req is None or req.get("op") == "exit":
            return 0
        try:
            reply = {"ok": worker_runs.dispatch(req, Progress())}
        except worker_runs.SiconosFailure as exc:
            reply = {"error": str(exc), "kind": "siconos"}
        except Exception as exc:
            reply = {"error": f"{type(exc).__name__}: {exc}", "kind": "internal",
                     "traceback": traceback.format_exc()}
        send(reply)


def version() -> int:
    """``worker.py --version``: Siconos' version on stdout if this Python imports it (exit 0)."""
    import siconos
    import siconos.kernel  # noqa: F401 -- the part the engines need
    sys.stdout.write(f"{siconos.version}\n")
    return 0


if __name__ == "__main__":
    sys.exit(version() if sys.argv[1:] == ["--version"] else main())
