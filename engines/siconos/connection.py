"""The parent's side of the Siconos worker (:mod:`.worker`): start it, talk to it, end it.

One :class:`Worker` per engine name in a process, shared by that engine's live instances
(:func:`shared_worker`: a study makes an instance per parameter value, and a worker's start is
a system Python importing Siconos), started lazily on the first call, persistent across calls
(``advance`` and the perturbation tangent call it many times per period), ended when the last
of its engines is garbage collected (``weakref.finalize``) or one closes it, and by itself when
this process dies (its watchdog).  Every request carries its whole model: the worker keeps no
state between calls.  A worker that dies mid-call is an :class:`EngineError` naming
it, its exit code and the tail of what it printed.

The worker runs under the system Python (``$MBXVAL_SICONOS_PYTHON``, default
``/usr/bin/python3``), where Debian's ``python3-siconos`` lives; :func:`siconos_version`
says whether it can import Siconos there (cached per process).
"""
from __future__ import annotations

import functools
import os
import pickle
import struct
import subprocess
import tempfile
import threading
import weakref
from pathlib import Path

from mbxval.reference.results import EngineError

__all__ = ["Worker", "WorkerDied", "SiconosUnavailable", "siconos_version", "system_python",
           "shared_worker", "INSTALL_HINT"]

WORKER_SCRIPT = Path(__file__).with_name("worker.py")
INSTALL_HINT = "apt-get install python3-siconos"


class SiconosUnavailable(ImportError):
    """Siconos cannot be imported by the system Python (the message says how to install it)."""


class WorkerDied(EngineError):
    """The Siconos worker process ended in the middle of a call."""


def system_python() -> str:
    return os.environ.get("MBXVAL_SICONOS_PYTHON", "/usr/bin/python3")


@functools.cache
def siconos_version() -> str:
    """Siconos' version as the system Python imports it; :class:`SiconosUnavailable` if it cannot."""
    py = system_python()
    try:
        proc = subprocess.run([py, str(WORKER_SCRIPT), "--version"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise SiconosUnavailable(f"siconos: cannot run the system Python {py} ({exc}); "
                                 f"install Siconos with `{INSTALL_HINT}`", name="siconos") from None
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["?"])[-1]
        raise SiconosUnavailable(f"siconos: {py} cannot import Siconos ({last}); install it with "
                                 f"`{INSTALL_HINT}`", name="siconos")
    return proc.stdout.strip()


def _end(proc: subprocess.Popen, log) -> None:
    """End a worker (finalizer: no reference to the Worker itself)."""
    try:
        if proc.poll() is None:
            try:
                proc.stdin.close()
                proc.wait(timeout=2)
            except Exception:
                proc.kill()
                proc.wait(timeout=5)
    finally:
        for f in (proc.stdout, log):
            try:
                f.close()
            except Exception:
                pass


class Worker:
    """A persistent Siconos worker; :meth:`call` sends a request and returns its answer."""

    def __init__(self, engine: str):
        self.engine = engine
        self.proc: subprocess.Popen | None = None
        self.version: str | None = None
        self._lock = threading.Lock()
        self._finalizer = None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def start(self) -> None:
        siconos_version()  # a clear "how to install" before any process
        log = tempfile.TemporaryFile(mode="w+b")
        env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
        try:
            self.proc = subprocess.Popen([system_python(), "-u", str(WORKER_SCRIPT)], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, stderr=log, env=env, bufsize=0,
                                         close_fds=True)
        except OSError as exc:
            raise EngineError(f"engine {self.engine}: cannot start the Siconos worker: {exc}") from None
        self._log = log
        self._finalizer = weakref.finalize(self, _end, self.proc, log)
        hello = self._read()
        if "hello" not in hello:
            raise EngineError(f"engine {self.engine}: the Siconos worker could not start: "
                              f"{hello.get('error', hello)}")
        self.version = hello["hello"]

    def close(self) -> None:
        if self._finalizer is not None:
            self._finalizer()
        self.proc = None

    # -- frames --------------------------------------------------------------------------------
    def _write(self, obj) -> None:
        data = pickle.dumps(obj, protocol=4)
        try:
            self.proc.stdin.write(struct.pack(">I", len(data)) + data)
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            self._died()

    def _read_exact(self, n: int) -> bytes:
        chunks, got = [], 0
        while got < n:
            chunk = self.proc.stdout.read(n - got)
            if not chunk:
                self._died()
            chunks.append(chunk)
            got += len(chunk)
        return b"".join(chunks)

    def _read(self):
        (n,) = struct.unpack(">I", self._read_exact(4))
        return pickle.loads(self._read_exact(n))

    def _tail(self) -> str:
        try:
            self._log.seek(0)
            text = self._log.read().decode(errors="replace").strip()
        except Exception:
            return ""
        return text[-600:]

    def log_offset(self) -> int:
        """How much the worker has printed so far (see :meth:`log_since`)."""
        try:
            self._log.seek(0, 2)
            return self._log.tell()
        except Exception:
            return 0

    def log_since(self, offset: int, limit: int = 300) -> str:
        """The last line the worker (Siconos) printed after ``offset``, at most ``limit`` characters."""
        try:
            self._log.seek(offset)
            lines = self._log.read().decode(errors="replace").strip().splitlines()
        except Exception:
            return ""
        return lines[-1][-limit:] if lines else ""

    def _died(self):
        proc = self.proc
        try:
            code = proc.wait(timeout=5)
        except Exception:
            code = None
        tail = self._tail()
        self.close()
        raise WorkerDied(f"engine {self.engine}: the Siconos worker (pid {proc.pid}) died with exit "
                         f"code {code}" + (f"; it printed: {tail}" if tail else ""))

    # -- calls ---------------------------------------------------------------------------------
    def call(self, request: dict, on_progress=None):
        """Send ``request``; ``on_progress(t)`` answers the worker's progress frames (None: go on;
        a string: stop the run with that message).  Returns the reply's value; raises
        :class:`EngineError` for an error reply (Siconos' own, or the worker's)."""
        with self._lock:
            if self.proc is None or self.proc.poll() is not None:
                if self.proc is not None:
                    self._died()
                self.start()
            self._write(request)
            while True:
                reply = self._read()
                if "progress" in reply:
                    stop = on_progress(reply["progress"]) if on_progress is not None else None
                    self._write({"stop": stop} if stop else {"go": True})
                    continue
                if "ok" in reply:
                    return reply["ok"]
                detail = reply.get("traceback", "") if reply.get("kind") == "internal" else ""
                raise EngineError(f"engine {self.engine}: {reply.get('error')}"
                                  + (f"\n{detail}" if detail else ""))


#: the workers of live engine instances, by engine name (an entry goes with its last engine)
_SHARED: weakref.WeakValueDictionary = weakref.WeakValueDictionary()
_SHARED_LOCK = threading.Lock()


def shared_worker(engine: str) -> Worker:
    """The worker every live instance of engine ``engine`` in this process shares."""
    with _SHARED_LOCK:
        worker = _SHARED.get(engine)
        if worker is None:
            worker = _SHARED[engine] = Worker(engine)
        return worker
