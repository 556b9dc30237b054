"""Engine runs as jobs, in parallel worker processes with per-job wall-clock limits.

A :class:`Job` is one engine run ('simulate' -> Result) or one spectrum
('spectrum', 'lambda1' -> Spectrum) of a scenario; :func:`run_jobs` runs a
list of them, each in the first free worker process (started with ``spawn``,
so it begins clean, and ending when this process ends: :mod:`.workers`), killing a worker
whose job exceeds its ``timeout``.  A job
never raises: a failure comes back as text with its ``kind``: 'stopped' (a run
that ended early with a named status, or its wall-clock limit), 'input' (bad
options or scenario) or 'crash' (anything else: an engine library or mbxval
failing, a worker process dying), which commands report as an internal error,
never as a failed comparison.

Why a second executor beside the sweeps' (:mod:`.sweep`): a job is a whole engine run that may
hang inside a C library, so it needs its own process that can be killed at its ``timeout``
while the other jobs go on; a concurrent.futures pool cannot kill one task.  A sweep's tasks
are many short points with their own wall-clock limits, stored as they finish and resumable,
on local processes or a Dask cluster: a pool (or Dask) is right there, per-task killing is not
needed.
"""
from __future__ import annotations

import importlib
import multiprocessing.connection as mpc
import os
import time
import traceback
from dataclasses import dataclass, field

from tqdm.auto import tqdm

from .workers import worker_context

__all__ = ["Job", "run_jobs"]


@dataclass
class Job:
    """One engine run: ``kind`` 'simulate' (-> Result), 'spectrum' or 'lambda1' (-> Spectrum),
    or a job another module defines, run by its ``target`` function with the job's ``payload``
    (the physics audit, :func:`.audit.run_job`; calibration measurements 'calibrate-point',
    'calibrate-floor', 'calibrate-case', :func:`.calibrate.run_job`): this module imports
    neither.

    'lambda1' is the finite-time spectrum along the scenario's own run
    (t_transient = t0, t_end = the run's end): the growth rate that sets
    this run's predictability horizon.
    """

    key: str
    engine: str
    scenario_data: dict
    options: dict = field(default_factory=dict)
    kind: str = "simulate"
    spectrum_options: dict = field(default_factory=dict)
    timeout: float | None = None
    #: a job another module defines: "module:function", called with the job in the worker
    #: (its ``payload`` says what to do; e.g. :func:`.calibrate.run_job`, :func:`.audit.run_job`)
    target: str = ""
    payload: dict = field(default_factory=dict)


def _execute(job: Job) -> dict:
    """Run a job (in a worker process); never raises: failures come back as text."""
    start = time.perf_counter()
    try:
        from mbxval.engines import make_engine
        from mbxval.reference import load_scenario

        from ..analysis.lyapunov import lyapunov_spectrum
        if job.target:  # a job of another module (calibration points, audits): its function
            module, name = job.target.split(":")
            fn = getattr(importlib.import_module(module), name)
            return {"key": job.key, "ok": True, "value": fn(job), "wall": time.perf_counter() - start}
        sc = load_scenario(job.scenario_data)
        engine = make_engine(job.engine, sc, **job.options)
        if job.kind == "simulate":
            value = engine.simulate()
        else:  # 'spectrum' or 'lambda1': by the best method the engine declares
            value = lyapunov_spectrum(engine, **job.spectrum_options)
        return {"key": job.key, "ok": True, "value": value, "wall": time.perf_counter() - start}
    except Exception as exc:  # an engine that cannot be built, or fails: reported, not fatal
        from mbxval.reference.results import SimulationError
        kind = ("stopped" if isinstance(exc, SimulationError) else
                "input" if isinstance(exc, ValueError) else "crash")
        return {"key": job.key, "ok": False, "kind": kind, "error": f"{type(exc).__name__}: {exc}",
                "detail": traceback.format_exc(limit=4) if kind == "crash" else "",
                "wall": time.perf_counter() - start}


def _execute_within(job: Job) -> dict:
    """:func:`_execute` in this process, within the job's ``timeout`` (a deadline on every run
    it makes, :mod:`mbxval.reference.clock`): a job past it comes back 'stopped', as a worker
    killed at its timeout does; an enclosing deadline that passes still ends everything."""
    from mbxval.reference import clock
    start = time.perf_counter()
    what = f"the timeout of {job.key.replace('|', ' ')}"
    with clock.deadline(job.timeout, what) as mine:
        try:
            return _execute(job)
        except clock.WallClockExpired as exc:
            if mine is None or exc.deadline is not mine or mine.what != what:
                raise  # an enclosing deadline: the command's time is up
            return {"key": job.key, "ok": False, "kind": "stopped", "detail": "",
                    "error": f"{job.engine}: TIME_LIMIT: timed out after {job.timeout:g} s",
                    "wall": time.perf_counter() - start}


def _worker_main(conn, parent: int | None = None):
    """A worker process: run jobs received on ``conn`` until it closes; it ends with its parent
    (process ``parent``)."""
    if parent is not None:
        from .workers import worker_init
        worker_init(parent)
    while True:
        try:
            job = conn.recv()
        except (EOFError, KeyboardInterrupt):
            return
        if job is None:
            return
        conn.send(_execute(job))


class _Worker:
    def __init__(self, ctx):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, os.getpid()), daemon=True)
        self.proc.start()
        child.close()
        self.job, self.started = None, 0.0

    def submit(self, job: Job):
        self.job, self.started = job, time.monotonic()
        self.conn.send(job)

    def stop(self, kill: bool = False):
        try:
            if kill:
                self.proc.kill()
            else:
                self.conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self.proc.join(timeout=None if kill else 5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


def run_jobs(jobs: list[Job], *, workers: int | None = None, progress=None,
             desc: str = "runs") -> dict[str, dict]:
    """Run ``jobs`` and return {key: outcome of :func:`_execute`}.

    workers > 1: in that many worker processes (started with ``spawn``, so
    they begin clean instead of forking a parent that holds engine
    libraries), each job in the first free one; a job running longer than
    its ``timeout`` [s] has its worker killed (and replaced) and comes back as
    a failure.  workers = 1: in this process, one after another, each within its
    ``timeout`` too (a deadline on its runs).  ``progress``: a tqdm bar (True), or a callable ``progress(done, total,
    outcome)`` called here as each job ends, or None.
    """
    out: dict[str, dict] = {}
    n = min(len(jobs), workers or os.cpu_count() or 1)
    bar = None
    if progress is True:
        bar = tqdm(total=len(jobs), desc=desc, unit="run", leave=False, disable=None)

        def progress(done, total, res):
            bar.update()
            if not res["ok"]:
                bar.write(f"{desc}: {res['key'].replace('|', ' ')} FAILED: {res['error']}")
    try:
        return _run_jobs(jobs, n, out, progress)
    finally:
        if bar is not None:
            bar.close()


def _run_jobs(jobs, n, out, progress):
    if n <= 1:
        for job in jobs:
            out[job.key] = _execute_within(job)
            if progress:
                progress(len(out), len(jobs), out[job.key])
        return out
    ctx = worker_context()
    pending = list(jobs)
    pool = [_Worker(ctx) for _ in range(n)]

    def finish(res):
        out[res["key"]] = res
        if progress:
            progress(len(out), len(jobs), res)
    try:
        while len(out) < len(jobs):
            for w in pool:
                if w.job is None and pending:
                    w.submit(pending.pop(0))
            busy = [w for w in pool if w.job is not None]
            limits = [w.started + w.job.timeout - time.monotonic() for w in busy if w.job.timeout]
            # a wait of at most an hour at a time: a limit of 1e300 s is no reason to overflow
            wait = min(max(0.0, min(limits)), 3600.0) if limits else None
            ready = mpc.wait([w.conn for w in busy], timeout=wait)
            for i, w in enumerate(pool):
                if w.job is None:
                    continue
                job = w.job
                if w.conn in ready:
                    try:
                        finish(w.conn.recv())
                        w.job = None
                        continue
                    except (EOFError, OSError):
                        reason, kind = (f"the worker process died (exit code {w.proc.exitcode})",
                                        "crash")
                elif job.timeout and time.monotonic() - w.started > job.timeout:
                    reason, kind = f"TIME_LIMIT: timed out after {job.timeout:g} s", "stopped"
                else:
                    continue
                w.stop(kill=True)
                finish({"key": job.key, "ok": False, "kind": kind, "error": f"{job.engine}: {reason}",
                        "detail": "",
                        "wall": time.monotonic() - w.started})
                pool[i] = _Worker(ctx)
    finally:
        for w in pool:
            w.stop(kill=w.job is not None)
    return out
