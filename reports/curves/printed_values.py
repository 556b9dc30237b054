"""Where do the 6d fold and the blue Neimark-Sacker point both take the paper's printed values?

Needs mbxval:  python reports/curves/printed_values.py [ETA ...]   (~30 s per ETA on 2 cores)

For each wall distance ETA (ω1 = 1 otherwise the reference, e = 1, c = 0.1), the fold and the
Neimark-Sacker curve are continued in (q1, η) from η = 2.5 down to ETA, and from their points
there in (q1, ω1) from ω1 = 1 down to 0.985 (:func:`mbxval.studies.curves`); printed: the ω1
at which the fold curve reaches q1 = 0.788106 ("red vanishes") and the Neimark-Sacker curve
q1 = 0.788232 ("quasi-periodic"), and their difference, whose zero in ETA is where both
printed values hold at once.  With ``--check W E``: the one-parameter continuation in q1 at
(ω1, η) = (W, E), seeded from the fold curve's orbit there and from blue's scenario, which
locates both points independently of the curves.
"""
from __future__ import annotations

import sys

from mbxval.comparisons import studies
from mbxval.reference import load_scenario

PRINTED = {"fold": 0.788106, "neimark-sacker": 0.788232}
SCENARIOS = {"fold": ("paper-q07885-table1-6d", 0), "neimark-sacker": ("paper-q07885-blue", 300)}
LO, HI = 0.780, 0.800


def omega1_curve(kind: str, eta: float, *, n_eta: int = 8, lo2: float = 0.985):
    """The ``kind`` curve in (q1, ω1) at wall distance ``eta`` (reached along (q1, η))."""
    name, transient = SCENARIOS[kind]
    sc = load_scenario(name)
    s = studies.CurveSettings(step=(2.5 - eta) / n_eta, max_points=n_eta + 2, max_curves=1,
                              transient=transient, max_period=1)
    (c_eta,) = studies.curves(sc, kind=kind, lo=LO, hi=HI, param2="eta", lo2=eta, hi2=2.5,
                              at=0.7883, settings=s).curves
    pt = min(c_eta.points, key=lambda p: abs(p.p2 - eta))
    start = studies.LocatedBifurcation(kind=kind, value=pt.p1, bracket=(pt.p1, pt.p1),
                                       precision=s.tol, s=0.0, state=pt.state,
                                       multipliers=pt.multipliers, critical=None, sides=())
    s2 = studies.CurveSettings(step=5e-4, max_points=40, max_curves=1, max_period=1)
    (c_om,) = studies.curves(sc.with_params(eta=eta), kind=kind, lo=LO, hi=HI,
                             param2="omega1", lo2=lo2, hi2=1.0, starts=[start],
                             settings=s2).curves
    return c_om


def check(w: float, e: float) -> None:
    fold = omega1_curve("fold", e)
    pt = min(fold.points, key=lambda p: abs(p.p2 - w))
    for kind, seed in (("fold", studies.BranchSeed(label="the fold curve's orbit", period=1,
                                                   value=pt.p1 + 1e-4, state=pt.state)),
                       ("neimark-sacker", None)):
        sc = load_scenario(SCENARIOS[kind][0]).with_params(omega1=w, eta=e)
        seeds = [seed] if seed else [studies.scenario_seed(sc, transient=300, max_period=1)]
        res = studies.continuation(sc, lo=0.7878, hi=0.7885, seeds=seeds,
                                   settings=studies.ContinuationSettings(max_period=1))
        for b in res.branches:
            for f in b.bifurcations:
                if f.kind == kind:
                    print(f"omega1 {w}, eta {e}: {kind} located at q1 = {f.value:.9f} "
                          f"(± {f.precision:.1g}); printed {PRINTED[kind]}")


def main(argv) -> None:
    if argv[:1] == ["--check"]:
        check(float(argv[1]), float(argv[2]))
        return
    for eta in map(float, argv or ["2.4932", "2.49655", "2.4959", "2.49575"]):
        levels = {k: omega1_curve(k, eta).level(PRINTED[k]) for k in PRINTED}
        diff = [a - b for a in levels["fold"] for b in levels["neimark-sacker"]]
        print(f"eta {eta}: fold reaches {PRINTED['fold']} at omega1 {levels['fold']}, "
              f"Neimark-Sacker reaches {PRINTED['neimark-sacker']} at omega1 "
              f"{levels['neimark-sacker']}; difference {diff}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
