"""Worker processes that die with the process that started them.

A sweep's or a job runner's workers are started with ``spawn`` (a fresh interpreter: no file
of the parent -- a store, its lock -- is inherited, so nothing a worker holds can keep a dead
sweep's lock) and call :func:`die_with_parent` first: on Linux the kernel sends them SIGKILL
when their parent dies (``prctl(PR_SET_PDEATHSIG)``, through ctypes); elsewhere a watchdog
thread polls the parent's pid once a second and ends the worker when it is gone.  So a sweep
killed with SIGKILL or SIGTERM leaves no worker behind, and ``--resume`` finds its store free.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import threading
import time

__all__ = ["die_with_parent", "worker_init", "worker_context", "PR_SET_PDEATHSIG"]

#: prctl option: the signal this process gets when its parent thread dies (linux/prctl.h)
PR_SET_PDEATHSIG = 1


def worker_context():
    """The multiprocessing context workers start in (``spawn``: nothing inherited)."""
    return multiprocessing.get_context("spawn")


def _parent_death_signal() -> bool:
    """Ask Linux to SIGKILL this process when its parent dies; False where that is unavailable."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watchdog(parent: int, interval: float) -> None:
    while True:
        time.sleep(interval)
        if os.getppid() != parent:
            os._exit(1)


def worker_init(parent: int) -> None:
    """A worker's start (the pools' initializer): :func:`die_with_parent`, and the numerical
    libraries' RuntimeWarnings kept off the terminal it shares with the command (a run that
    overflows ends with a named status; the command reports it)."""
    import warnings
    die_with_parent(parent)
    warnings.simplefilter("ignore", RuntimeWarning)


def die_with_parent(parent: int, *, interval: float = 1.0) -> str:
    """Make this (worker) process end when process ``parent`` ends; returns how
    ('pdeathsig' or 'watchdog').  To be called first thing in a worker, e.g. as a
    ``ProcessPoolExecutor`` initializer with ``initargs=(os.getpid(),)``."""
    how = "pdeathsig" if _parent_death_signal() else "watchdog"
    if how == "watchdog":
        threading.Thread(target=_watchdog, args=(parent, interval), daemon=True,
                         name="mbxval-parent-watchdog").start()
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
    return how
