"""Runs: engine runs as parallel jobs, sweeps, the results store, check profiles.

:mod:`.jobs` (worker processes with wall-clock limits), :mod:`.sweep` (chains
of tasks on local processes or Dask, resumable), :mod:`.store` (results on
disk with provenance), :mod:`.profiles` (which checks, which tolerances),
:mod:`.compare` (one scenario on several engines) and :mod:`.check` (a
profile's checks, JUnit).
"""
