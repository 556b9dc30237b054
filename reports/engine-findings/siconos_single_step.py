#!/usr/bin/env python3
"""Siconos TimeStepping: a time discretisation of one step aborts the process (stand-alone
reproducer).

Needs only Siconos' Python module (Debian: ``apt-get install python3-siconos``); run it with
the Python that imports Siconos::

    /usr/bin/python3 siconos_single_step.py [--json]

A unit point mass on a spring (``LagrangianLinearTIDS``), no interaction, integrated by
``TimeStepping`` + ``MoreauJeanOSI(0.5)`` over [0, 0.01] with ``TimeDiscretisation(n, 0, 0.01)``
for n = 1, 2, 3.  n = 2 and 3 take their steps; n = 1 aborts the process in
``TimeStepping::initializeNewtonLoop`` (``Assertion `!std::isnan(tkp1)' failed``): the one
step's end time is NaN.  Each n runs in a child process, so the abort is observed, not suffered.

Exits 0 when the defect is shown (n = 1 aborts, n = 2 and 3 succeed), 10 when it is not.
"""
import json
import subprocess
import sys

CHILD = """
import sys
import siconos.kernel as sk
n = int(sys.argv[1])
ds = sk.LagrangianLinearTIDS([1.0], [0.0], [[1.0]])
nsds = sk.NonSmoothDynamicalSystem(0.0, 0.01)
nsds.insertDynamicalSystem(ds)
sim = sk.TimeStepping(nsds, sk.TimeDiscretisation(n, 0.0, 0.01))
sim.insertIntegrator(sk.MoreauJeanOSI(0.5))
sim.insertNonSmoothProblem(sk.LCP())
k = 0
while sim.hasNextEvent():
    sim.computeOneStep()
    sim.nextStep()
    k += 1
print(k)
"""


def run(n: int) -> dict:
    done = subprocess.run([sys.executable, "-c", CHILD, str(n)], capture_output=True, text=True, timeout=60)
    lines = (done.stdout + done.stderr).strip().splitlines()
    return {"steps_requested": n, "exit_code": done.returncode, "said": lines[-1] if lines else ""}


def main() -> int:
    import siconos
    rows = [run(n) for n in (1, 2, 3)]
    one, more = rows[0], rows[1:]
    shown = one["exit_code"] != 0 and all(r["exit_code"] == 0 and r["said"] == str(r["steps_requested"])
                                          for r in more)
    out = {"finding": "S4", "siconos": str(getattr(siconos, "version", "?")), "runs": rows, "shown": shown}
    if "--json" in sys.argv:
        print(json.dumps(out))
    else:
        for r in rows:
            print(f"TimeDiscretisation({r['steps_requested']}, 0, 0.01): exit {r['exit_code']}: {r['said']}")
        print("defect shown" if shown else "defect NOT shown (fixed in this version?)")
    return 0 if shown else 10


if __name__ == "__main__":
    sys.exit(main())
