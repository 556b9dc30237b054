"""Lyapunov spectrum of a scenario: variational (Muller's rule) or by perturbed trajectories.

Exponents are in nats per unit non-dimensional time (and in bits in
exponents_bits): the six non-trivial ones, descending; the 7-D system of
Eq. 24 adds an exact 0.  The averaging window is [t-transient, t-end]
(absolute non-dimensional times; defaults: the scenario's [lyapunov] table).
"""
from __future__ import annotations

import argparse
import sys

from ._common import (
    add_scenario_argument,
    dump_json,
    engine_list,
    finite_float,
    parse_options,
    positive_float,
    positive_int,
    scenario_from_args,
)

__all__ = ["add_arguments", "run"]


def add_arguments(parser):
    add_scenario_argument(parser)
    parser.add_argument("--engine", default="reference", help="engine name (see `mbxval engines`)")
    parser.add_argument("--t-transient", type=finite_float, default=None,
                        help="start of the averaging window (the scenario's lyapunov.t_transient)")
    parser.add_argument("--t-end", type=finite_float, default=None,
                        help="end of the averaging window (the scenario's lyapunov.t_end)")
    parser.add_argument("--method", choices=("variational", "perturbation"), default=None,
                        help="tangent map (default: the best the engine declares)")
    parser.add_argument("--stop-stderr", type=positive_float, default=None,
                        help="stop once every standard error is below this (nats)")
    parser.add_argument("--blocks", type=at_least_two, default=20,
                        help="blocks of the batch-means error (>= 2, default 20)")
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="engine option, e.g. --option steps_per_period=400 (repeatable)")
    parser.add_argument("--history", action="store_true", help="include the running estimates in --json")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    parser.add_argument("--json", action="store_true", help="print the spectrum as JSON")


def at_least_two(text: str) -> int:
    v = positive_int(text)
    if v < 2:
        raise argparse.ArgumentTypeError(f"must be at least 2, got {text!r}")
    return v


def run(args) -> int:
    from mbxval.engines import make_engine

    from ..analysis.lyapunov import lyapunov_spectrum
    sc = scenario_from_args(args, {"--t-transient": "lyapunov.t_transient",
                                   "--t-end": "lyapunov.t_end"})
    engine_list([args.engine], "--engine")
    engine = make_engine(args.engine, sc, **parse_options(args.option))
    if args.method and args.method not in engine.capabilities.spectra:
        raise ValueError(f"--method {args.method}: engine {engine.name} offers "
                         f"{', '.join(engine.capabilities.spectra) or 'no spectrum'}")
    from mbxval.engines import spectrum_method

    from . import _budget
    method = args.method or spectrum_method(engine.capabilities)
    _budget.lyapunov(args, sc, engine, sc.lyapunov.t_transient, sc.lyapunov.t_end, method)
    with _budget.command_deadline(engine.options.get("wall_clock_limit")):
        spec = lyapunov_spectrum(engine, method=args.method, stop_stderr=args.stop_stderr,
                                 blocks=args.blocks, progress=not args.quiet)
    if args.json:
        d = spec.to_dict(history=args.history)
        d.update(engine=engine.name, scenario=sc.name)
        dump_json(d)
        return 0
    print(f"Lyapunov spectrum ({spec.method}) of {sc.name!r} on {engine.name}, "
          f"t in [{spec.t_transient:g}, {spec.t_end:g}], {spec.periods} periods, {spec.impacts} impacts")
    print(f"  unit: {spec.unit} (bits: / ln 2); the trivial exponent 0 of Eq. 24 is not listed")
    for i, (lam, lb, se) in enumerate(zip(spec.exponents, spec.exponents_bits, spec.stderr), 1):
        print(f"  lambda{i} = {lam: .5f} +- {se:.5f} nats   ({lb: .5f} bits)")
    print(f"  Kaplan-Yorke dimension (7-D): {spec.kaplan_yorke:.4f}")
    if spec.sum_rule_applies or not spec.collapsed:
        print(f"  sum of exponents {spec.exponent_sum:.6f}; mean contraction rate "
              f"{spec.contraction_rate:.6f} (the sum rule of Eq. 29-35 says they are equal)")
    else:
        print(f"  sum of exponents -inf = mean contraction rate -inf: {spec.contact_phases} "
              f"persistent-contact phase(s) collapse {spec.collapsed} directions (their exponents "
              "are -inf), so the sum rule says nothing here")
    sys.stdout.flush()
    return 0
