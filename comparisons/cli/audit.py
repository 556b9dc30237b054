"""Physics audit of one run: penetration, complementarity, restitution achieved, energy balance.

Judged from the engine's own output alone (no reference): how deep the wall points went
(-h_i of Eq. 36), tension and lambda*gap in the contact phases, e_eff = -hdot+/hdot- of every
impact against the scenario's e with the generalised Newton rule's residuals (Eq. 22-23), the
kinetic energy each impact took against the rule's, and the run's energy balance
E(t) - E(t0) - (forcing work - damper dissipation - impact losses) (Eq. 6, 8).  Everything is
non-dimensional (t = alpha1 * tau, lengths in l1, forces in M1/l1, energies in M1).

The run is sampled for the audit: at most the engine's step apart on a rigid wall; on a
compliant wall (exudyn-penalty, mujoco, drake, drake-discrete) a second run adds dense
windows around every contact the first one found (mbxval.comparisons.runs.audit).
--sweep KEY=V1,V2,... repeats the audit for each value of an engine option (e.g.
--sweep stiffness=1e4,1e6,1e8 on exudyn-penalty or drake, --sweep contact_time=1e-2,3e-3,1e-3
on mujoco): the compliant walls' penetration and restitution against their stiffness.
Exit code 1 when a run stops early with a named status (its audit is still printed).
"""
from __future__ import annotations

import sys

from ._common import (
    add_scenario_argument,
    dump_json,
    engine_list,
    finite_float,
    nonnegative_float,
    parse_options,
    scenario_from_args,
)

__all__ = ["add_arguments", "run", "parse_sweep"]


def add_arguments(parser):
    add_scenario_argument(parser)
    parser.add_argument("--engine", default="reference", help="engine name (see `mbxval engines`)")
    parser.add_argument("--t-end", type=finite_float, default=None,
                        help="end time, in the scenario's units (default: the scenario's run.t_end)")
    parser.add_argument("--dt-out", type=nonnegative_float, default=None,
                        help="flight sample spacing in the scenario's units, capped at the engine's "
                             "step on a rigid wall (default: the scenario's run.dt_out)")
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="engine option, e.g. --option stiffness=1e8 (repeatable)")
    parser.add_argument("--sweep", default=None, metavar="KEY=V1,V2,...",
                        help="audit once per value of engine option KEY, e.g. stiffness=1e4,1e6,1e8")
    parser.add_argument("--series", action="store_true",
                        help="include the energy-balance residual over time in --json output")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the audit as JSON")


def parse_sweep(text) -> tuple[str, list] | None:
    """``KEY=V1,V2,...`` -> (key, [(text, value)]) (values parsed as TOML scalars, each kept with
    its spelling); None if not given."""
    if text is None:
        return None
    key, sep, raw = str(text).partition("=")
    key = key.strip()
    values = [v.strip() for v in raw.split(",") if v.strip()]
    if not sep or not key or not values:
        raise ValueError(f"--sweep {text!r}: expected KEY=V1,V2,..., e.g. stiffness=1e4,1e6,1e8")
    return key.replace("-", "_"), [(v, parse_options([f"v={v}"], flag="--sweep")["v"]) for v in values]


def _engines(args, sc):
    """Every engine the command will run, built (so each option is validated) before any work."""
    from mbxval.engines import make_engine
    engine_list([args.engine], "--engine")
    options = parse_options(args.option)
    sweep = parse_sweep(args.sweep)
    if sweep is None:
        return None, [(None, make_engine(args.engine, sc, **options))]
    key, values = sweep
    if key in options:
        raise ValueError(f"--sweep {key}: also given with --option; give it once")
    out = []
    for text, v in values:
        try:
            out.append((text, make_engine(args.engine, sc, **{**options, key: v})))
        except ValueError as exc:
            raise ValueError(f"--sweep {key}={text}: {' '.join(str(exc).split())}") from None
    return key, out


def _check_budget(engine, sc):
    from ..runs.audit import audit_step
    from ..runs.limits import BYTES_PER_SAMPLE, check_memory, check_time, measure_cost, sample_count
    n = sample_count(sc.t0, sc.run.t_end, audit_step(engine, sc.run.dt_out))
    check_memory(n * BYTES_PER_SAMPLE, f"the audit's output grid ({n:.3g} samples)",
                 "shorten --t-end (run.t_end) or raise --dt-out (run.dt_out)")
    span = sc.run.t_end - sc.t0
    if span > 20 * sc.period:
        cost = measure_cost(engine)
        unit = "s" if sc.units == "physical" else "time units"
        check_time(2 * cost * span, engine.options.get("wall_clock_limit") or 3600.0,
                   f"an audit of {engine.name} over {span / sc.time_scale:.4g} {unit}",
                   f"{cost:.3g} s per time unit, measured over the first two forcing periods, twice "
                   "(a compliant wall's second run)",
                   "shorten --t-end (run.t_end) or allow more with --option wall_clock_limit=SECONDS")


def _fmt(v, spec=".3g") -> str:
    return "–" if v is None or v != v else format(float(v), spec)


def _print(d: dict, plan: dict, sc):
    p, r, en = d["penetration"], d["restitution"], d["energy"]
    s = p["sampling"]
    print(f"audit of {d['engine']} on scenario {sc.name!r} ({d['wall']} wall, e = {d['e']:g}): {d['status']} "
          f"at t = {d['t_final']:.12g} (non-dimensional)")
    runs = (f"2 runs: flight grid {_fmt(plan['grid_step'])}, windows of step {_fmt(plan['window_step'])} "
            f"around the contacts (T_c ~ {_fmt(plan['contact_time_hint'])})" if plan["runs"] == 2
            else f"grid step {_fmt(plan['grid_step'])}")
    print(f"  samples          {s['samples']} ({runs})")
    depth = ", ".join(f"{k} {_fmt(v)}" for k, v in p["per_point"].items())
    if d["wall"] == "compliant":
        seen = (f"at least {s['min_samples_per_contact']} samples inside each contact: sampled depth within "
                f"{_fmt(100 * s['underestimate_bound'], '.2g')}% of the peak"
                if s["min_samples_per_contact"] is not None else "no contact")
    else:
        seen = f"an excursion between samples is at most {_fmt(s['flight_bound'])} deep"
    print(f"  penetration      max {_fmt(p['max'])} l1 ({depth}); {seen}")
    if p["phases"]:
        worst = max(p["phases"], key=lambda q: -1 if q["max"] != q["max"] else q["max"])
        print(f"                   {len(p['phases'])} contact phases, deepest {_fmt(worst['max'])} "
              f"(constraint {worst['constraint']}, t = {worst['t_start']:.6g} .. {worst['t_end']:.6g})")
    print(f"  tension          max {_fmt(d['tension']['max'])} (phases {_fmt(d['tension']['phases'])}, "
          f"impacts {_fmt(d['tension']['impacts'])})")
    print(f"  complementarity  max {_fmt(d['complementarity']['max'])} (lambda*gap in phases "
          f"{_fmt(d['complementarity']['phases'])}, Lambda*(hdot+ + e hdot-) at impacts "
          f"{_fmt(d['complementarity']['impacts'])})")
    n = len(r["impacts"])
    print(f"  restitution      {n} impact records: worst |e_eff - e| {_fmt(r['worst_abs_error'])}, median e_eff "
          f"{_fmt(r['e_eff_median'], '.6g')} ({r['captures']} captures, {r['slow']} slow, apart)")
    print(f"                   Newton rule residual {_fmt(r['rule_residual_max'])}, Eq. 23 residual "
          f"{_fmt(r['tangential_residual_max'])}, separation violation {_fmt(r['separation_violation_max'])}, "
          f"{len(r['simultaneous'])} instants with several points")
    print(f"  energy           impact loss error max {_fmt(en['impact_loss_error_max'])}; balance residual max "
          f"{_fmt(en['balance_residual_max'])} ({_fmt(en['balance_residual_per_time'])} per unit time)")
    print(f"                   forcing work {_fmt(en['forcing_work'], '.6g')}, damper dissipation "
          f"{_fmt(en['damper_dissipation'], '.6g')}, impact losses {_fmt(en['impact_loss'], '.6g')} "
          f"(Newton's {_fmt(en['impact_loss_newton'], '.6g')})")


def run(args) -> int:
    from tqdm.auto import tqdm

    from ..runs.audit import audit_run
    sc = scenario_from_args(args, {"--t-end": "run.t_end", "--dt-out": "run.dt_out"})
    key, engines = _engines(args, sc)
    for _, engine in engines:
        _check_budget(engine, sc)
    span = sc.run.t_end - sc.t0
    rows, stopped = [], []
    for value, engine in engines:
        label = f"{engine.name} {sc.name}" + ("" if key is None else f" {key}={value}")
        with tqdm(total=span, desc=label, unit="t", delay=2.0, leave=False, disable=args.quiet,
                  bar_format="{l_bar}{bar}| t = {n:.4g} / {total:.4g} [{elapsed}<{remaining}]") as bar:
            def progress(t):
                bar.update(max(0.0, min(t - sc.t0, span) - bar.n))
            res, audit, plan = audit_run(engine, progress=progress)
        d = audit.to_dict(series=args.series)
        d["sampling_plan"] = plan
        if key is not None:
            d["sweep"] = {"key": key, "value": value}
        rows.append((d, plan))
        if not res.status.ok:
            stopped.append(f"{label}: {res.status.name}: {' '.join(res.message.split())}")
    if args.json:
        dump_json(rows[0][0] if key is None else {"engine": args.engine, "scenario": sc.name, "sweep": key,
                                                  "audits": [d for d, _ in rows]})
    elif key is None:
        _print(*rows[0], sc)
    else:
        _print_sweep(key, rows, sc)
    for line in stopped:
        print(f"mbxval audit: {line}", file=sys.stderr)
    return 1 if stopped else 0


def _print_sweep(key, rows, sc):
    d0 = rows[0][0]
    print(f"audit of {d0['engine']} on scenario {sc.name!r} ({d0['wall']} wall, e = {d0['e']:g}) against {key}:")
    print(f"  {key:>14s}  {'max depth':>10s}  {'worst |e_eff-e|':>15s}  {'median e_eff':>12s}  "
          f"{'loss error':>10s}  {'balance/t':>10s}  status")
    for d, _ in rows:
        print(f"  {d['sweep']['value']:>14s}  {_fmt(d['penetration']['max']):>10s}  "
              f"{_fmt(d['restitution']['worst_abs_error']):>15s}  {_fmt(d['restitution']['e_eff_median'], '.6g'):>12s}  "
              f"{_fmt(d['energy']['impact_loss_error_max']):>10s}  {_fmt(d['energy']['balance_residual_per_time']):>10s}  "
              f"{d['status']}")
