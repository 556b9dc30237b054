#!/usr/bin/env python3
"""Siconos EventDriven: the impact LCP uses a stale inverse mass matrix (stand-alone reproducer).

Needs only Siconos' Python module, NumPy and a C compiler (Debian: ``apt-get install
python3-siconos gcc``); run it with the Python that imports Siconos::

    /usr/bin/python3 siconos_stale_inverse_mass.py [--json]

A planar double pendulum (two uniform rods, absolute angles, configuration-dependent mass
M(q)) falls from rest onto a horizontal wall below its pivot; the tip strikes it with e = 1.
EventDriven + LsodarOSI locates the impact; the impact LCP should apply the percussion along
M(q*)⁻¹ ∇h(q*)ᵀ at the impact configuration q*, so that an e = 1 impact of one point conserves
the kinetic energy ½ vᵀ M(q*) v exactly.  Siconos 4.4 instead uses the LU factors of M left
from the integrator's last evaluation point, and the first impact loses energy; refreshing
the inverse mass (``ds.computeMass(); ds.update_inverse_mass()``) right before
``processEvents`` restores the conservation to round-off.

Prints the relative kinetic-energy change of the first impact with and without the refresh
for two output steps, and exits 0 when the defect is reproduced (the loss without the refresh
is above 1e-6 and the refreshed impact conserves energy to 1e-10), 10 when it is not (fixed).
"""
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import siconos
import siconos.kernel as sk

G, M_ROD, L_ROD, WALL, E = 9.81, 1.0, 1.0, 1.8, 1.0
C, J = L_ROD / 2, M_ROD * L_ROD**2 / 12

# M(q) v' + F_gyr(q, v) + F_int(q) = 0, q = absolute angles from the downward vertical
SOURCE = f"""
#include <math.h>
#define A ({J + M_ROD * C * C + M_ROD * L_ROD * L_ROD})
#define B ({M_ROD * L_ROD * C})
#define D ({J + M_ROD * C * C})
#define G1 ({(M_ROD * C + M_ROD * L_ROD) * G})
#define G2 ({M_ROD * C * G})
void mass(unsigned int n, const double *q, double *m, unsigned int nz, double *z)
{{ double c = B * cos(q[0] - q[1]); m[0] = A; m[1] = c; m[2] = c; m[3] = D; }}
void fgyr(unsigned int n, const double *q, const double *v, double *f, unsigned int nz, double *z)
{{ double s = B * sin(q[0] - q[1]); f[0] = s * v[1] * v[1]; f[1] = -s * v[0] * v[0]; }}
void jfgyrq(unsigned int n, const double *q, const double *v, double *j, unsigned int nz, double *z)
{{ double c = B * cos(q[0] - q[1]);  /* column-major */
   j[0] = c * v[1] * v[1]; j[1] = -c * v[0] * v[0]; j[2] = -c * v[1] * v[1]; j[3] = c * v[0] * v[0]; }}
void jfgyrv(unsigned int n, const double *q, const double *v, double *j, unsigned int nz, double *z)
{{ double s = B * sin(q[0] - q[1]); j[0] = 0; j[1] = -2 * s * v[0]; j[2] = 2 * s * v[1]; j[3] = 0; }}
void fint(double t, unsigned int n, const double *q, const double *v, double *f, unsigned int nz, double *z)
{{ f[0] = G1 * sin(q[0]); f[1] = G2 * sin(q[1]); }}
void jfintq(double t, unsigned int n, const double *q, const double *v, double *j, unsigned int nz, double *z)
{{ j[0] = G1 * cos(q[0]); j[1] = 0; j[2] = 0; j[3] = G2 * cos(q[1]); }}
void jfintv(double t, unsigned int n, const double *q, const double *v, double *j, unsigned int nz, double *z)
{{ j[0] = 0; j[1] = 0; j[2] = 0; j[3] = 0; }}
/* the tip's height above the wall, its gradient and the gradient's time derivative */
void gap(unsigned int n, const double *q, unsigned int ny, double *y, unsigned int nz, double *z)
{{ y[0] = {WALL} - {L_ROD} * cos(q[0]) - {L_ROD} * cos(q[1]); }}
void jgap(unsigned int n, const double *q, unsigned int ny, double *j, unsigned int nz, double *z)
{{ j[0] = {L_ROD} * sin(q[0]); j[1] = {L_ROD} * sin(q[1]); }}
void djgap(unsigned int n, const double *q, unsigned int nv, const double *v, double *j, unsigned int nz, double *z)
{{ j[0] = {L_ROD} * cos(q[0]) * v[0]; j[1] = {L_ROD} * cos(q[1]) * v[1]; }}
"""


def true_mass(q):
    c = M_ROD * L_ROD * C * np.cos(q[0] - q[1])
    return np.array([[J + M_ROD * C * C + M_ROD * L_ROD**2, c], [c, J + M_ROD * C * C]])


def first_impact(lib: str, dt_out: float, refresh: bool) -> dict:
    ds = sk.LagrangianDS(np.array([1.2, 1.9]), np.zeros(2))
    ds.setComputeMassFunction(lib, "mass")
    for setter, fn in (("setComputeFGyrFunction", "fgyr"), ("setComputeJacobianFGyrqFunction", "jfgyrq"),
                       ("setComputeJacobianFGyrqDotFunction", "jfgyrv"), ("setComputeFIntFunction", "fint"),
                       ("setComputeJacobianFIntqFunction", "jfintq"),
                       ("setComputeJacobianFIntqDotFunction", "jfintv")):
        getattr(ds, setter)(lib, fn)
    nsds = sk.NonSmoothDynamicalSystem(0.0, 3.0)
    nsds.insertDynamicalSystem(ds)
    rel = sk.LagrangianScleronomousR(f"{lib}:gap", f"{lib}:jgap", f"{lib}:djgap")
    inter = sk.Interaction(sk.NewtonImpactNSL(E), rel)
    nsds.link(inter, ds)
    sim = sk.EventDriven(nsds, sk.TimeDiscretisation(int(round(3.0 / dt_out)), 0.0, 3.0))
    osi = sk.LsodarOSI()
    sim.insertIntegrator(osi)
    sim.insertNonSmoothProblem(sk.LCP(), sk.SICONOS_OSNSP_ED_IMPACT)
    sim.insertNonSmoothProblem(sk.LCP(), sk.SICONOS_OSNSP_ED_SMOOTH_ACC)
    sim.initialize()
    osi.setTol(1, 1e-12, 1e-13)
    em = sim.eventsManager()
    while sim.hasNextEvent():
        sim.advanceToEvent()
        ev = em.nextEvent()
        if ev.getType() == sk.NS_EVENT:
            t, q, v_minus = ev.getDoubleTimeOfEvent(), np.array(ds.q()), np.array(ds.velocity())
            if refresh:
                ds.computeMass()
                ds.update_inverse_mass()
            sim.processEvents()
            v_plus = np.array(ds.velocity())
            Mq = true_mass(q)
            ke_minus, ke_plus = 0.5 * v_minus @ Mq @ v_minus, 0.5 * v_plus @ Mq @ v_plus
            jac = L_ROD * np.sin(q)
            return {"t": float(t), "dt_out": dt_out, "refresh": refresh,
                    "kinetic_energy_change": float((ke_plus - ke_minus) / ke_minus),
                    "newton_residual": float(jac @ v_plus + E * (jac @ v_minus))}
        sim.processEvents()
    raise RuntimeError("no impact")


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "pendulum.c")
        with open(src, "w") as f:
            f.write(SOURCE)
        subprocess.run([os.environ.get("CC", "gcc"), "-O2", "-shared", "-fPIC", "-o",
                        os.path.join(tmp, "pendulum.so"), src, "-lm"], check=True)
        lib = os.path.join(tmp, "pendulum")  # Siconos appends '.so'
        rows = [first_impact(lib, dt, refresh) for dt in (0.05, 0.01) for refresh in (False, True)]
    stale = [r for r in rows if not r["refresh"]]
    fresh = [r for r in rows if r["refresh"]]
    reproduced = (min(abs(r["kinetic_energy_change"]) for r in stale) > 1e-6
                  and max(abs(r["kinetic_energy_change"]) for r in fresh) < 1e-10)
    summary = {"siconos": str(getattr(siconos, "version", "?")), "shown": reproduced, "runs": rows}
    if "--json" in sys.argv:
        print(json.dumps(summary))
    else:
        print(f"Siconos {summary['siconos']}: first impact of an e = 1 double pendulum (EventDriven + LsodarOSI)")
        for r in rows:
            print(f"  output step {r['dt_out']:<5} inverse mass {'refreshed' if r['refresh'] else 'as Siconos keeps it':<20}"
                  f" t = {r['t']:.12f}  relative kinetic energy change {r['kinetic_energy_change']:+.3e}"
                  f"  Newton law residual {r['newton_residual']:+.1e}")
        print("defect REPRODUCED" if reproduced else "defect NOT reproduced (fixed in this version?)")
    return 0 if reproduced else 10


if __name__ == "__main__":
    sys.exit(main())
