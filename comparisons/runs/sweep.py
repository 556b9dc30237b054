"""Parallel sweeps over study points: executors, the results store (:mod:`.sweep_store`), a progress bar.

A sweep is a set of *chains*.  A chain is a sequence of tasks in which each
task may start from the previous task's record (continuation in a
bifurcation diagram); independent tasks (basin cells) are chains of length
one.  The main process owns the chains and the store: it submits the next
task of a chain when the previous one finishes, writes every finished record
to the store at once (one JSON line, flushed and fsync'ed), and on
``resume`` takes a task's record from the store instead of running it.

Executors (:func:`open_executor`):

* ``workers=1``: in this process, one task after another (what the serial
  benchmark and the tests that count engine runs use);
* ``workers=N`` (default: all cores): a local :class:`ProcessPoolExecutor` of spawned
  workers that end when this process ends (:mod:`.workers`);
* ``scheduler="tcp://host:8786"``: an existing Dask distributed cluster
  (``pip install mbxval[dask]``; the workers need mbxval installed); a
  ``distributed.Client`` (e.g. on a ``LocalCluster``) can be passed as is.

Task functions must be picklable (module-level) and return JSON-serialisable
dicts; a task's record may carry ``"carry"``, which the chain hands to the
next task.  :func:`run_stages` runs chains in stages whose payloads may depend on
the records of the stages before (state the main process hands to later tasks).
"""
from __future__ import annotations

import collections
import concurrent.futures as cf
import math
import os
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from tqdm.auto import tqdm

from mbxval.reference import clock

from .sweep_store import Store, StoreError, StoreLost, StoreWarning, config_hash, store_path
from .workers import worker_context, worker_init

__all__ = ["Chain", "ListChain", "Store", "progress_bar", "open_executor", "run_chains", "run_map",
           "run_stages", "independent", "config_hash", "SweepStats", "StoreError", "SweepError", "StoreWarning",
           "StoreLost", "store_path"]


class SweepError(RuntimeError):
    """A sweep could not finish (a worker died); finished points are in the store."""


# ------------------------------------------------------------------ chains --

class Chain:
    """A sequence of tasks; subclasses give :meth:`first` and :meth:`next`.

    Each returns ``(key, payload)`` or ``None`` (chain finished); ``key`` is a
    unique string naming the task in the store, ``payload`` the task
    function's argument.  :meth:`next` sees the record of the task just done.
    """


    def first(self):
        raise NotImplementedError

    def next(self, record: dict):
        raise NotImplementedError

    def __len__(self) -> int:  # number of tasks if known, for the progress bar
        return 0


@dataclass
class ListChain(Chain):
    """Fixed tasks run in order, each payload extended with the previous record's carry.

    items: ``(key, payload)`` pairs; the task function receives
    ``(payload, carry)`` where carry is ``carry0`` for the first task and the
    previous record's ``"carry"`` afterwards.
    """

    name: str
    items: list
    carry0: Any = None
    _i: int = field(default=0, init=False, repr=False)

    def first(self):
        self._i = 0
        return self._item(self.carry0)

    def next(self, record):
        self._i += 1
        return self._item(record.get("carry"))

    def _item(self, carry):
        if self._i >= len(self.items):
            return None
        key, payload = self.items[self._i]
        return key, (payload, carry)

    def __len__(self):
        return len(self.items)


# ---------------------------------------------------------------- progress --

def progress_bar(total: int | None, *, desc: str = "sweep", unit: str = "points",
                 enabled: bool = True) -> tqdm:
    """A tqdm bar on stderr for a sweep of ``total`` tasks (None: unknown); off unless ``enabled``,
    and off when stderr is not a terminal (no carriage-return updates in a log file).

    :func:`run_chains` updates it once per finished task and shows how many came
    from the store; close it (or use it as a context manager) when the sweep ends.
    """
    fmt = ("{l_bar}{bar}| {n_fmt}/{total_fmt} {unit} [{elapsed}<{remaining}, {rate_fmt}{postfix}]"
           if total else "{desc}: {n_fmt} {unit} [{elapsed}, {rate_fmt}{postfix}]")
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=None if enabled else True,
                bar_format=fmt, dynamic_ncols=True)


# --------------------------------------------------------------- executors --

class _InProcess(cf.Executor):
    """Runs each task at submission, in this process (``workers=1``)."""

    def submit(self, fn, /, *args, **kwargs):
        fut = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller through the future
            if isinstance(exc, (KeyboardInterrupt, clock.WallClockExpired)):
                raise
            fut.set_exception(exc)
        return fut


@dataclass
class SweepStats:
    """What :func:`run_chains` did: tasks run, taken from the store, wall time, executor."""

    ran: int = 0
    reused: int = 0
    wall_time: float = 0.0
    executor: str = ""
    workers: int = 1

    def to_dict(self):
        return {"ran": self.ran, "reused": self.reused, "wall_time": self.wall_time,
                "executor": self.executor, "workers": self.workers}


def open_executor(*, workers: int | None = None, scheduler=None):
    """``(executor, description, n_workers, closer)`` for the requested parallelism.

    scheduler: ``None`` (local), an address ``"tcp://host:8786"`` of a running
    Dask scheduler, or a ``distributed.Client``.  workers: local processes
    (default ``os.cpu_count()``; 1 runs in this process).
    """
    if scheduler is not None:
        try:
            import distributed
        except ImportError:
            raise ValueError("--scheduler: Dask distributed is not installed "
                             "(pip install 'mbxval[dask]')") from None
        own = isinstance(scheduler, str)
        if own:
            try:
                client = distributed.Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise ValueError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        else:
            client = scheduler
        n = max(1, sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values()))
        ex = client.get_executor(pure=False)

        def close(abort: bool = False):
            if own:
                client.close()
        return ex, f"dask {client.scheduler.address}", n, close
    if workers is not None and workers < 1:
        raise ValueError(f"--workers: must be at least 1, got {workers}")
    n = workers or os.cpu_count() or 1
    if n == 1:
        return _InProcess(), "serial (this process)", 1, lambda abort=False: None
    # spawned workers that die with this process (see .workers): none outlives a killed sweep
    ex = cf.ProcessPoolExecutor(max_workers=n, mp_context=worker_context(), initializer=worker_init,
                                initargs=(os.getpid(),))

    def close(abort: bool = False):
        if abort:  # a sweep stopped early (its deadline): its running tasks end now
            for proc in list((getattr(ex, "_processes", None) or {}).values()):
                proc.kill()
        ex.shutdown(wait=not abort, cancel_futures=True)
    return ex, f"local processes ({n})", n, close


def run_chains(fn: Callable, chains: Iterable[Chain], *, store: Store | None = None,
               workers: int | None = None, scheduler=None, progress: tqdm | None = None,
               on_record: Callable | None = None) -> tuple[dict, SweepStats]:
    """Run every chain's tasks with ``fn(payload)`` and return ``({key: record}, stats)``.

    Tasks of different chains run concurrently; a chain's next task is
    submitted when its previous one finished.  Each finished record goes to
    ``store`` at once, whatever the executor (in this process: right after the
    task), so an interruption or a dead worker loses no finished point; a key
    already in ``store.done`` is not run again.  ``on_record(key, record)`` is
    called in this process for every record; ``progress`` (:func:`progress_bar`)
    advances by one per record.  A worker process that dies raises
    :class:`SweepError` naming how many points are safe in the store.
    """
    stages = iter([list(chains)])
    return run_stages(fn, lambda results: next(stages, None), store=store, workers=workers,
                      scheduler=scheduler, progress=progress, on_record=on_record)


def run_stages(fn: Callable, next_stage: Callable[[dict], Iterable[Chain] | None], *,
               store: Store | None = None, workers: int | None = None, scheduler=None,
               progress: tqdm | None = None,
               on_record: Callable | None = None) -> tuple[dict, SweepStats]:
    """Chains in stages on one executor: ``next_stage(results)`` gives the chains of the next
    stage from the records of all stages so far (``{key: record}``), None when the sweep is
    done; a stage starts when the one before it has finished.

    This is how the main process hands state to later tasks (the attractors
    that earlier basin cells found): the payloads of a stage may depend on the
    records of the stages before it, never on the order in which tasks finish,
    so a sweep is deterministic whatever the executor.  Otherwise as
    :func:`run_chains` (one store, one set of stats, one progress bar).
    """
    ex, desc, n, close = open_executor(workers=workers, scheduler=scheduler)
    stats = SweepStats(executor=desc, workers=n)
    done_before = store.done if store is not None else {}
    results: dict[str, dict] = {}
    pending: dict[cf.Future, tuple[Chain, str]] = {}
    # tasks in flight at most (the others wait here): enough to keep every worker busy while
    # this process stores a record, few enough that waiting on them stays cheap
    limit = 4 * n + 4
    queued: collections.deque = collections.deque()
    t0 = time.perf_counter()
    running = None  # the key whose result is being collected (named if its worker died)
    early = False  # stopped by the deadline: running tasks are killed, not waited for

    def finish(chain, key, record, reused):
        results[key] = record
        if reused:
            stats.reused += 1
        else:
            stats.ran += 1
            if store is not None:
                store.add(key, record)
        if on_record is not None:
            on_record(key, record)
        if progress is not None:
            if reused:
                progress.set_postfix_str(f"{stats.reused} from the store", refresh=False)
            progress.update()
        return chain.next(record)

    def feed(chain, item):
        while item is not None:
            key, payload = item
            if key in results:
                raise ValueError(f"sweep: task key {key!r} occurs twice")
            if key in done_before:
                item = finish(chain, key, done_before[key], True)
                continue
            if len(pending) >= limit:
                queued.append((chain, item))
                return
            fut = ex.submit(fn, payload)
            if isinstance(ex, _InProcess):  # already done: store it before the next task
                item = finish(chain, key, fut.result(), False)
                continue
            pending[fut] = (chain, key)
            return

    try:
        while (chains := next_stage(results)) is not None:
            for chain in chains:
                feed(chain, chain.first())
            while pending or queued:
                while queued and len(pending) < limit:
                    feed(*queued.popleft())
                left = clock.remaining()
                finished, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED,
                                      timeout=None if math.isinf(left) else min(max(left, 0.0), 3600.0))
                if not finished:
                    clock.check("while the sweep ran")
                for fut in finished:
                    chain, key = pending.pop(fut)
                    running = key
                    record = fut.result()
                    running = None
                    feed(chain, finish(chain, key, record, False))
    except cf.BrokenExecutor:  # BrokenProcessPool (cf.process is imported lazily)
        # raised by the result of the task whose worker died, or by the next submit once the
        # pool knows it is broken (whichever comes first): the same failure either way
        where = f" in {store.path}" if store is not None else ""
        during = f" while running {running!r}" if running is not None else ""
        raise SweepError(f"sweep: a worker process died (killed, or out of memory){during}; "
                         f"{stats.ran + stats.reused} finished points are safe{where}; "
                         f"rerun with --resume") from None
    except clock.WallClockExpired as exc:
        early = True
        where = f" in {store.path}" if store is not None else ""
        raise clock.WallClockExpired(f"{exc.message}; {stats.ran + stats.reused} finished points are "
                                     f"safe{where}; rerun with --resume", exc.deadline) from None
    finally:
        for fut in pending:  # none left unless the sweep stopped early
            fut.cancel()
        close(abort=early)
        stats.wall_time = time.perf_counter() - t0
    return results, stats


def independent(items: Iterable) -> list[Chain]:
    """Chains of one task each, for ``items`` ``(key, payload)`` (``fn(payload)`` each)."""
    return [_Single(key, payload) for key, payload in items]


def run_map(fn: Callable, items: list, **kwargs) -> tuple[dict, SweepStats]:
    """Independent tasks: ``items`` are ``(key, payload)``; ``fn(payload)`` each."""
    return run_chains(fn, independent(items), **kwargs)


@dataclass
class _Single(Chain):
    key: str
    payload: Any

    def first(self):
        return self.key, self.payload

    def next(self, record):
        return None

    def __len__(self):
        return 1
