"""Lyapunov spectrum of a scenario: variational (Muller's rule) or by perturbed trajectories.

Exponents are in nats per unit non-dimensional time (and in bits in
exponents_bits): the six non-trivial ones, descending; the 7-D system of
Eq. 24 adds an exact 0.  The averaging window is [t-transient, t-end]
(absolute non-dimensional times; defaults: the scenario's [lyapunov] table).
"""
from __future__ import annotations

import sys

from ._common import add_scenario_argument, dump_json, parse_options, scenario_from_args

__all__ = ["add_arguments", "run"]


def add_arguments(parser):
    add_scenario_argument(parser)
    parser.add_argument("--engine", default="reference", help="engine name (see `mbxval engines`)")
    parser.add_argument("--t-transient", type=float, default=None, help="start of the averaging window")
    parser.add_argument("--t-end", type=float, default=None, help="end of the averaging window")
    parser.add_argument("--method", choices=("variational", "perturbation"), default="variational")
    parser.add_argument("--stop-stderr", type=float, default=None,
                        help="stop once every standard error is below this (nats)")
    parser.add_argument("--blocks", type=int, default=20, help="blocks of the batch-means error")
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="engine option, e.g. --option steps_per_period=400 (repeatable)")
    parser.add_argument("--history", action="store_true", help="include the running estimates in --json")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    parser.add_argument("--json", action="store_true", help="print the spectrum as JSON")


def run(args) -> int:
    from mbxval.engines import make_engine

    from ..analysis.lyapunov import lyapunov_spectrum
    sc = scenario_from_args(args)
    engine = make_engine(args.engine, sc, **parse_options(args.option))
    if args.method == "variational" and "variational" not in engine.capabilities.spectra:
        raise ValueError(f"--method variational: engine {engine.name} has no variational "
                         "spectrum; use --method perturbation")
    spec = lyapunov_spectrum(engine, method=args.method, t_transient=args.t_transient,
                             t_end=args.t_end, stop_stderr=args.stop_stderr, blocks=args.blocks,
                             progress=not args.quiet)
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
    print(f"  sum of exponents {spec.exponent_sum:.6f}; mean contraction rate {spec.contraction_rate:.6f}")
    sys.stdout.flush()
    return 0
