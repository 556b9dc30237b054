"""Every engine's cost per simulated time unit, as a ratio to the reference, and the share of it
spent inside the engine's own library (what is left is adapter overhead).

Both numbers come from the same impacting scenario (the red periodic orbit of
q1 = 0.7885, two impacts per period) run in this process, each engine built
and warmed up once before timing.  The library share is measured in a second
run of the same span:

* libraries bound with pybind11 (Exudyn, MuJoCo, Drake): from cProfile, the
  time inside their functions over the profile's total (cProfile slows the
  Python side more than the C side, so this share is a lower bound);
* Pinocchio (Boost.Python functions, which cProfile does not see) and the
  reference's compiled driver (a ctypes call): by timing wrappers put around
  the library's entry points for that run, over the run's wall time.

Each engine declares which way applies (``library_timing`` on its class).  An engine whose
library runs in a worker process (``in_process = False``: Siconos) is timed by wall clock,
since this process's CPU time does not see the worker's.
"""
from __future__ import annotations

import contextlib
import cProfile
import pstats
import time

__all__ = ["bench_engines", "library_share"]


@contextlib.contextmanager
def _wrapped(functions, acc: list):
    """Time every call of ``functions`` ((object, attribute) pairs) while the block runs
    (acc[0] += seconds)."""
    def wrap(f):
        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                acc[0] += time.perf_counter() - t
        return timed

    patched = [(obj, name, getattr(obj, name)) for obj, name in functions]
    try:
        for obj, name, f in patched:
            setattr(obj, name, wrap(f))
        yield
    finally:
        for obj, name, f in patched:
            setattr(obj, name, f)


def library_share(engine, run) -> float:
    """The fraction of ``run()``'s time spent inside ``engine``'s library, measured as the engine
    declares (:attr:`mbxval.engines.Engine.library_timing`); nan where it declares no way."""
    how = type(engine).library_timing
    if how == "wrap":
        acc = [0.0]
        with _wrapped(engine.library_functions(), acc):
            t = time.perf_counter()
            run()
            total = time.perf_counter() - t
        return acc[0] / total if total > 0 else float("nan")
    if how == "profile":
        markers = type(engine).library_markers
        prof = cProfile.Profile()
        prof.enable()
        run()
        prof.disable()
        st = pstats.Stats(prof)
        inside = sum(v[2] for (file, _, name), v in st.stats.items()
                     if file == "~" and any(m in name for m in markers))
        return inside / st.total_tt if st.total_tt > 0 else float("nan")
    return float("nan")


def bench_engines(ctx) -> dict:
    """Cost per simulated time unit of every engine, its ratio to the reference, its library share."""
    from mbxval.engines import available_engines, make_engine
    from mbxval.engines import get_engine as type_of
    from mbxval.reference import load_scenario

    span = ctx.get("t_engines", 50.0)
    sc = load_scenario("impacting-periodic", [f"run.t_end={span}"])
    names = ctx.get("engines") or available_engines()
    costs, impacts, shares, clocks = {}, {}, {}, {}
    say = ctx.get("say") or (lambda text: None)
    for name in names:
        eng = make_engine(name, sc)
        eng.simulate(t_end=sc.t0 + min(1.0, span), dt_out=0.0)  # warm-up (compilation, imports)
        clock = time.process_time if type(eng).in_process else time.perf_counter
        clocks[name] = "cpu" if type(eng).in_process else "wall (the library runs in a worker process)"
        c0 = clock()
        res = eng.simulate(dt_out=0.0)
        costs[name] = (clock() - c0) / (sc.run.t_end - sc.t0)
        impacts[name] = len(res.impacts)
        shares[name] = library_share(eng, lambda eng=eng: eng.simulate(dt_out=0.0))
        say(f"engine {name}: {costs[name] * 1e3:.4g} ms {'CPU' if type(eng).in_process else 'wall'} "
            f"per time unit, {100 * shares[name]:.0f} % inside its library")
    ref = costs.get("reference")
    return {"engine_cost_per_time_unit": costs, "engine_impacts": impacts,
            "engine_cost_ratio_to_reference": ({k: v / ref for k, v in costs.items()} if ref else {}),
            "engine_library_share": shares,
            "engine_library_share_method": {n: type_of(n).library_timing or "not measured" for n in names},
            "engine_clock": clocks}
