"""How a study's sweep runs: parallelism, results store, resume, progress (not what it computes).

:class:`SweepOptions` is the same for every sweep (bifurcation points, basin
cells, bisections of transitions); :func:`open_store` and :func:`execute` run
the tasks with :func:`mbxval.comparisons.runs.sweep.run_chains` (or, in stages
whose tasks know what the stages before found, ``run_stages``) on local
processes or a Dask cluster, every finished task written to the store at once.
"""
from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..runs import sweep
from ._store_schemas import validator

__all__ = ["SweepOptions", "open_store", "execute"]


@dataclass(frozen=True)
class SweepOptions:
    """Where and how a sweep runs; nothing here changes a result.

    workers: local processes (None: all cores; 1: in this process, one task
    after another); scheduler: a Dask scheduler address ``"tcp://host:8786"``
    or a ``distributed.Client`` (then ``workers`` is ignored); store: path of
    the JSON-lines results store, ``{scenario}`` and ``{hash}`` (of the
    settings) filled in, None for no store; resume: reuse the finished tasks
    of a store made with the same settings; overwrite: start an existing store
    afresh (it is kept as PATH.old; without resume or overwrite an existing store
    is an error); progress: a progress bar on stderr.
    """

    workers: int | None = None
    scheduler: Any = None
    store: str | os.PathLike | None = None
    resume: bool = False
    overwrite: bool = False
    progress: bool = True

    def __post_init__(self):
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers: must be at least 1, got {self.workers}")
        if self.resume and self.overwrite:
            raise ValueError("resume, overwrite: reuse the store or start it afresh, not both")


def open_store(run: SweepOptions, *, study: str, config: dict,
               scenario: str) -> sweep.Store | None:
    """The results store of ``run.store`` for a sweep with settings ``config`` (None: no store)."""
    path = sweep.store_path(None if run.store is None else str(run.store), scenario=scenario,
                            config=config)
    if path is None:
        return None
    return sweep.Store(path, study=study, config=config, resume=run.resume, overwrite=run.overwrite,
                       validate=validator(study))


def execute(fn: Callable, *, chains: list | None = None, items: list | None = None,
            stages: Callable | None = None, run: SweepOptions, store: sweep.Store | None,
            title: str, unit: str, total: int | None) -> tuple[dict, sweep.SweepStats]:
    """Run ``fn`` on ``chains`` (continuations), on independent ``items`` (``(key, payload)``)
    or on the chains that ``stages(results so far)`` gives stage by stage
    (:func:`~mbxval.comparisons.runs.sweep.run_stages`), and return ``({key: record}, stats)``;
    ``store`` is closed at the end."""
    kw = {"store": store, "workers": run.workers, "scheduler": run.scheduler}
    try:
        with sweep.progress_bar(total, desc=title, unit=unit, enabled=run.progress) as bar:
            if stages is not None:
                return sweep.run_stages(fn, stages, progress=bar, **kw)
            if items is not None:
                return sweep.run_map(fn, items, progress=bar, **kw)
            return sweep.run_chains(fn, chains, progress=bar, **kw)
    finally:
        if store is not None:
            store.close()
