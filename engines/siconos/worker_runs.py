"""What the Siconos worker does: build the model from the compiled plugins, run Siconos' own
schemes, evaluate the model for the crosscheck.  Runs under the system Python (see
:mod:`worker`); standard library, NumPy and Siconos only.

Everything here is in Siconos' terms: q = relative joint angles θ, v = dθ/dτ, physical time τ,
SI units (the parent converts).  The model (one ``LagrangianDS`` with the plugins of
``mass``, ``fgyr``, ``fint``, ``fext`` and their Jacobians; one ``LagrangianScleronomousR``
per wall point with ``NewtonImpactNSL(e)``) is rebuilt for every run from the state given.

* :func:`run_event_driven` -- ``EventDriven`` + ``LsodarOSI`` with the impact and
  smooth-acceleration LCPs; the loop is Siconos' own (``advanceToEvent``/``processEvents``),
  the worker only reads the state at each event.  At a non-smooth event the inverse mass
  matrix is refreshed at the event's configuration first (``refresh_mass``; the
  correction of a Siconos defect, see ``reports/engine-findings.md``).
* :func:`run_moreau_jean` -- ``TimeStepping`` + ``MoreauJeanOSI(θ)`` with one LCP per step.
"""
from __future__ import annotations

import math
import time

import numpy as np
import siconos
import siconos.kernel as sk

__all__ = ["version", "dispatch", "SiconosFailure"]


class SiconosFailure(RuntimeError):
    """Siconos raised (its C++ exceptions reach Python as a bare ``std::exception``)."""


def version() -> str:
    return str(getattr(siconos, "version", "unknown"))


#: (plugin setter of LagrangianDS, function name in the compiled library)
DS_PLUGINS = (("setComputeFGyrFunction", "fgyr"), ("setComputeJacobianFGyrqFunction", "jac_fgyr_q"),
              ("setComputeJacobianFGyrqDotFunction", "jac_fgyr_v"), ("setComputeFIntFunction", "fint"),
              ("setComputeJacobianFIntqFunction", "jac_fint_q"),
              ("setComputeJacobianFIntqDotFunction", "jac_fint_v"), ("setComputeFExtFunction", "fext"))


class Model:
    """The DS and its interactions at state (q, v), on the time interval [tau0, tau1]."""

    def __init__(self, req: dict, q, v, tau0: float, tau1: float):
        lib = req["library"]  # absolute path, without '.so'
        self.ds = sk.LagrangianDS(np.array(q, float), np.array(v, float))
        self.ds.setzPtr(np.array(req["forcing"], float))  # fext's parameters (FORCING_Z)
        self.ds.setComputeMassFunction(lib, "mass")
        for setter, fn in DS_PLUGINS:
            getattr(self.ds, setter)(lib, fn)
        self.nsds = sk.NonSmoothDynamicalSystem(float(tau0), float(tau1))
        self.nsds.insertDynamicalSystem(self.ds)
        self.inters, self.rels = [], []
        if req["wall"]:
            for k in (1, 2, 3):
                rel = sk.LagrangianScleronomousR(f"{lib}:gap{k}", f"{lib}:jac_gap{k}",
                                                 f"{lib}:dotjac_gap{k}")
                inter = sk.Interaction(sk.NewtonImpactNSL(float(req["restitution"])), rel)
                self.nsds.link(inter, self.ds)
                self.inters.append(inter)
                self.rels.append(rel)

    def state(self):
        return [float(a) for a in self.ds.q()], [float(a) for a in self.ds.velocity()]

    def penetration(self, gap_tol: float):
        """A message if the state penetrates the wall by more than ``gap_tol`` (m), else None."""
        zero, q = _block([0.0]), _block(self.ds.q())
        for k, rel in enumerate(self.rels, start=1):
            y = sk.SiconosVector(1)
            rel.computeh(q, zero, y)
            if y[0] < -gap_tol:
                return f"the initial state penetrates the wall: h{k} = {y[0]:.6g} m < 0 (Eq. 36)"
        return None

    def gaps(self):
        """(h, dh/dτ) of the three points as Siconos last computed them (interaction outputs)."""
        return ([float(i.y(0)[0]) for i in self.inters], [float(i.y(1)[0]) for i in self.inters])


def _block(values):
    """A one-block BlockVector (what Siconos 4.4's relation methods take)."""
    b = sk.BlockVector(1, len(values))
    for i, x in enumerate(values):
        b.setValue(i, float(x))
    return b


def _failure(exc: Exception, where: str) -> str:
    text = str(exc) or type(exc).__name__
    return f"Siconos raised {text!r} {where}"


class Record:
    """What a run returns: samples, impacts, contact phases, final state, status."""

    def __init__(self):
        self.samples: list = []      # [tau, q(3), v(3)]
        self.impacts: list = []      # {"tau", "k", "q", "v_minus", "v_plus", "speed"}
        self.phases: list = []       # {"k", "tau_start", "tau_end", "force_tau", "force"} (force in N)
        self.status, self.message = "SUCCESS", ""
        self.stats: dict = {}

    def stop(self, status: str, message: str):
        self.status, self.message = status, message

    def result(self, model: Model, tau: float, state=None) -> dict:
        q, v = model.state() if state is None else state
        return {"samples": self.samples, "impacts": self.impacts, "phases": self.phases,
                "tau_final": float(tau), "q": q, "v": v, "status": self.status,
                "message": self.message, "stats": self.stats}


class Guards:
    """The adapter's guards against a run that would not end: impacts within one window
    (MAX_EVENTS), consecutive ever faster and slower impacts of one point (IMPACT_ACCUMULATION),
    and the parent's wall-clock limit (through ``progress``)."""

    def __init__(self, req: dict, progress):
        self.window, self.max_events = req["window"], req["max_events_per_step"]
        self.max_rattle = req["max_rattle_impacts"]
        self.alpha = req["alpha"]
        self.progress = progress
        self.recent: list = []
        self.run_k, self.run_n, self.last_tau, self.last_dt, self.last_speed = None, 0, None, math.inf, math.inf

    def impact(self, tau: float, k: int, speed: float):
        """Returns (status, message) if the impact ends the run, else None."""
        self.recent = [t for t in self.recent if t > tau - self.window] + [tau]
        if len(self.recent) > self.max_events:
            return ("MAX_EVENTS", f"more than {self.max_events} impacts within one step "
                    f"({self.window * self.alpha:.3g}) at t = {tau * self.alpha:.12g}, constraint {k}")
        dt = tau - self.last_tau if self.last_tau is not None else math.inf
        if k == self.run_k and speed < self.last_speed and dt < self.last_dt:
            self.run_n += 1
        else:
            self.run_k, self.run_n, dt = k, 1, math.inf
        self.last_tau, self.last_dt, self.last_speed = tau, dt, speed
        if self.max_rattle and self.run_n >= self.max_rattle:
            return ("IMPACT_ACCUMULATION",
                    f"impacts accumulate on constraint {k} at t = {tau * self.alpha:.12g}: "
                    f"{self.run_n} consecutive impacts with shrinking intervals and rates")
        return None

    def accumulating(self) -> bool:
        """Whether the impacts before a failure were an accumulation (>= 8 of one point, each
        sooner and slower than the last)."""
        return self.run_n >= 8

    def tick(self, tau: float):
        return self.progress.check(tau * self.alpha)


def dispatch(req: dict, progress):
    op = req["op"]
    if op == "ping":
        return "pong"
    if op == "run":
        runs = {"event-driven": run_event_driven, "moreau-jean": run_moreau_jean}
        if req["scheme"] not in runs:
            raise ValueError(f"scheme {req['scheme']!r}: unknown")
        cpu = time.process_time()
        out = runs[req["scheme"]](req, progress)
        # the worker's CPU time: what the run cost (the parent only waits on the pipe)
        out["stats"]["worker_cpu_time"] = time.process_time() - cpu
        return out
    if op == "probe":
        return probe(req)
    if op == "crash":  # for the tests of a worker that dies
        import os
        os._exit(17)
    raise ValueError(f"op {op!r}: unknown")


# -- event-driven ----------------------------------------------------------------------------
def run_event_driven(req: dict, progress) -> dict:
    """Siconos' EventDriven + LsodarOSI over the segments [[tau_a, tau_b, n], ...] (n uniform
    output ticks each; a segment is one Siconos simulation, started from the last state)."""
    q, v = req["q"], req["v"]
    tau = float(req["tau0"])
    rec, guards = Record(), Guards(req, progress)
    rec.stats = {"events": 0, "nonsmooth_events": 0, "mass_refreshes": 0, "segments": 0}
    model = Model(req, q, v, tau, tau + 1.0)
    bad = model.penetration(req["gap_tol"])
    if bad:
        rec.stop("PENETRATION", bad)
        return rec.result(model, tau)
    if req["include_start"]:
        rec.samples.append([tau] + list(map(float, q)) + list(map(float, v)))
    for tau_a, tau_b, n in req["segments"]:
        model = Model(req, q, v, tau_a, tau_b)
        rec.stats["segments"] += 1
        tau = tau_a
        try:
            sim = sk.EventDriven(model.nsds, sk.TimeDiscretisation(int(n), float(tau_a), float(tau_b)))
            osi = sk.LsodarOSI()
            sim.insertIntegrator(osi)
            impact_lcp, acc_lcp = sk.LCP(), sk.LCP()
            sim.insertNonSmoothProblem(impact_lcp, sk.SICONOS_OSNSP_ED_IMPACT)
            sim.insertNonSmoothProblem(acc_lcp, sk.SICONOS_OSNSP_ED_SMOOTH_ACC)
            if req.get("tolerance_ed"):
                sim.setToleranceED(float(req["tolerance_ed"]))
            sim.initialize()
            osi.setTol(1, float(req["rtol"]), float(req["atol"]))
            osi.setMaxNstep(int(req["max_steps"]))
        except Exception as exc:
            raise SiconosFailure(_failure(exc, "while building the event-driven simulation")) from None
        em = sim.eventsManager()
        stop = _ed_segment(req, model, sim, osi, em, rec, guards, tau_b)
        if stop is not None:
            tau = stop
            break
        tau = tau_b
        # the state at the segment's last tick, as sampled at its time event
        last = rec.samples[-1]
        q, v = last[1:4], last[4:7]
    return rec.result(model, tau, None if rec.status != "SUCCESS" else (q, v))


def _ed_segment(req, model, sim, osi, em, rec, guards, tau_end):
    """One segment; returns the time reached if the run stopped early, else None."""
    gap_tol = req["gap_tol"]
    tau = em.startingTime()
    tau_end = float(tau_end)
    while sim.hasNextEvent():
        try:
            sim.advanceToEvent()
            event = em.nextEvent()
            kind, tau = event.getType(), float(event.getDoubleTimeOfEvent())
            nonsmooth = kind == sk.NS_EVENT
            if nonsmooth:
                q_minus, v_minus = model.state()
                h, hdot = model.gaps()
                if req["refresh_mass"]:
                    # Siconos keeps the LU factors of M from the integrator's last evaluation
                    # point; the impact LCP needs M at the impact configuration
                    model.ds.computeMass()
                    model.ds.update_inverse_mass()
                    rec.stats["mass_refreshes"] += 1
            sim.processEvents()
        except Exception as exc:
            t_nd = tau * guards.alpha
            last = rec.impacts[-1] if rec.impacts else None
            after = (f"after {len(rec.impacts)} impacts (the last at t = {last['tau'] * guards.alpha:.12g}, "
                     f"constraint {last['k']})" if last else "before any impact")
            status = "IMPACT_ACCUMULATION" if guards.accumulating() else "ENGINE_FAILURE"
            why = (f"; the impacts were accumulating ({guards.run_n} consecutive on constraint "
                   f"{guards.run_k}, each sooner and slower): Siconos' event-driven scheme does not "
                   "get through an accumulation" if status == "IMPACT_ACCUMULATION" else "")
            rec.stop(status, _failure(exc, f"in EventDriven.advanceToEvent/processEvents at "
                                           f"t = {t_nd:.12g} {after}{why}"))
            return tau
        rec.stats["events"] += 1
        if nonsmooth:
            rec.stats["nonsmooth_events"] += 1
            _, v_plus = model.state()
            for k, inter in enumerate(model.inters, start=1):
                lam = float(inter.lambda_(1)[0])
                if abs(h[k - 1]) <= gap_tol and hdot[k - 1] < 0.0 and lam > 0.0:
                    rec.impacts.append({"tau": tau, "k": k, "q": q_minus, "v_minus": v_minus,
                                        "v_plus": v_plus, "speed": -hdot[k - 1]})
                    verdict = guards.impact(tau, k, -hdot[k - 1])
                    if verdict is not None:
                        rec.stop(*verdict)
                        return tau
        elif kind == sk.TD_EVENT:
            q_now, v_now = model.state()
            rec.samples.append([tau] + q_now + v_now)
            if tau >= tau_end - 1e-12 * max(1.0, abs(tau_end)):
                # the segment's last tick: Siconos would go on to one tick beyond T
                return None
        message = guards.tick(tau)
        if message is not None:
            rec.stop("TIME_LIMIT", message)
            return tau
    return None


# -- Moreau-Jean -----------------------------------------------------------------------------
def run_moreau_jean(req: dict, progress) -> dict:
    """Siconos' TimeStepping + MoreauJeanOSI(θ): ``steps`` steps over [tau0, tau1]; samples at
    ``sample_tau`` by linear interpolation between steps; impacts, contact phases with λ."""
    tau0, tau1, n = float(req["tau0"]), float(req["tau1"]), int(req["steps"])
    model = Model(req, req["q"], req["v"], tau0, tau1)
    rec, guards = Record(), Guards(req, progress)
    bad = model.penetration(req["gap_tol"])
    if bad:
        rec.stop("PENETRATION", bad)
        return rec.result(model, tau0)
    h = (tau1 - tau0) / n
    try:
        sim = sk.TimeStepping(model.nsds, sk.TimeDiscretisation(n, tau0, tau1))
        osi = sk.MoreauJeanOSI(float(req["theta"]))
        sim.insertIntegrator(osi)
        sim.insertNonSmoothProblem(sk.LCP())
        sim.setNewtonTolerance(float(req["newton_tol"]))
        sim.setNewtonMaxIteration(int(req["newton_max_iter"]))
        sim.initialize()
    except Exception as exc:
        raise SiconosFailure(_failure(exc, "while building the Moreau-Jean simulation")) from None
    grid = list(req["sample_tau"])
    j = 0
    q_a, v_a = model.state()
    while j < len(grid) and grid[j] <= tau0 + 1e-12 * max(1.0, abs(tau0)):
        rec.samples.append([grid[j]] + q_a + v_a)
        j += 1
    contacts = _Contacts(req, h, rec)
    tau, steps, newton = tau0, 0, 0
    log = [] if req.get("log") else None
    while sim.hasNextEvent():
        h_a, hdot_a = model.gaps() if model.inters else ([], [])
        try:
            sim.computeOneStep()
        except Exception as exc:
            rec.stop("ENGINE_FAILURE", _failure(exc, f"in TimeStepping.computeOneStep at "
                                                     f"t = {tau * guards.alpha:.12g}"))
            break
        newton += int(sim.getNewtonNbIterations())
        tau_b = tau0 + (steps + 1) * h
        q_b, v_b = model.state()
        if not all(math.isfinite(x) for x in q_b + v_b):
            rec.stop("NONFINITE", f"non-finite state at t = {tau_b * guards.alpha:.12g}")
            break
        while j < len(grid) and grid[j] <= tau_b + 1e-9 * h:
            s = min(max((grid[j] - tau) / h, 0.0), 1.0)
            rec.samples.append([grid[j]] + [a + s * (b - a) for a, b in zip(q_a + v_a, q_b + v_b)])
            j += 1
        if model.inters:
            lam = [float(i.lambda_(1)[0]) for i in model.inters]
            if log is not None:
                log.append([tau] + h_a + hdot_a + lam)
            verdict = contacts.step(tau, tau_b, q_a, v_a, v_b, h_a, hdot_a, lam, grid, guards)
            if verdict is not None:
                rec.stop(*verdict)
                tau, q_a, v_a = tau_b, q_b, v_b
                sim.nextStep()
                break
        sim.nextStep()
        steps += 1
        tau, q_a, v_a = tau_b, q_b, v_b
        message = guards.tick(tau)
        if message is not None:
            rec.stop("TIME_LIMIT", message)
            break
    contacts.close(tau)
    rec.stats = {"steps": steps, "h": h, "newton_iterations": newton, "contact_phases": len(rec.phases)}
    if log is not None:
        rec.stats["log"] = log
    return rec.result(model, tau)


class _Contacts:
    """Impacts and contact phases from Moreau-Jean's multipliers, step by step.

    At each step the LCP gives every active point an impulse λ_k (N s over the step, the
    wall's force times h).  A step of point k with λ_k > 0 is an **impact** when the point
    approached at the step's start faster than ``v_rest`` (|dh/dτ| > v_rest: the speed one step
    of the free motion gives, see the engine's docstring), else a **resting** step.  A
    **contact phase** is a run of resting steps (broken by a step with λ_k = 0 or by an impact);
    its force samples are λ_k / h at its steps' ends that are output times, and at both ends.
    """

    def __init__(self, req, h, rec: Record):
        self.h, self.rec = h, rec
        self.v_rest = float(req["v_rest"])
        self.lam_floor = float(req["lambda_floor"])
        self.min_steps = int(req["min_phase_steps"])
        self.open: dict = {}

    def step(self, tau, tau_b, q_a, v_a, v_b, h_a, hdot_a, lam, grid, guards):
        verdict = None
        for k in range(len(lam)):
            active = lam[k] > self.lam_floor
            impact = active and hdot_a[k] < -self.v_rest
            if impact:
                self.finish(k, tau)
                # the crossing of the gap's tangent at the step's start, within the step
                s = min(max(h_a[k] / -hdot_a[k], 0.0), self.h)
                q_hit = [a + s * b for a, b in zip(q_a, v_a)]
                self.rec.impacts.append({"tau": tau + s, "k": k + 1, "q": q_hit, "v_minus": v_a,
                                         "v_plus": v_b, "speed": -hdot_a[k]})
                verdict = verdict or guards.impact(tau + s, k + 1, -hdot_a[k])
            elif active:
                ph = self.open.get(k)
                if ph is None:
                    ph = self.open[k] = {"k": k + 1, "tau_start": tau, "tau_end": tau_b,
                                         "force_tau": [], "force": [], "steps": 0}
                ph["tau_end"] = tau_b
                ph["steps"] += 1
                f = lam[k] / self.h
                if not ph["force"]:
                    ph["force_tau"].append(tau)
                    ph["force"].append(f)
                ph["last"] = (tau_b, f)
                if any(tau < g <= tau_b + 1e-9 * self.h for g in grid):
                    ph["force_tau"].append(tau_b)
                    ph["force"].append(f)
            else:
                self.finish(k, tau)
        return verdict

    def finish(self, k, tau):
        ph = self.open.pop(k, None)
        if ph is None or ph["steps"] < self.min_steps:
            return
        t_last, f_last = ph.pop("last")
        if ph["force_tau"][-1] != t_last:
            ph["force_tau"].append(t_last)
            ph["force"].append(f_last)
        del ph["steps"]
        self.rec.phases.append(ph)

    def close(self, tau):
        for k in list(self.open):
            self.finish(k, tau)


# -- model evaluation for the crosscheck -----------------------------------------------------
def probe(req: dict) -> dict:
    """The model at (q, v, τ) as Siconos computes it: the DS's mass and forces (its plugins
    called by ``computeMass``, ``computeFGyr``, ``computeFInt`` at v and at v = 0,
    ``computeFExt``), the free acceleration (``computeRhs``: M⁻¹ (F_ext - F_gyr - F_int) by
    Siconos' LU of M), the interactions' outputs y = h, ẏ and the relations' Jacobians after a
    TimeStepping initialization (which accepts a penetrating state, unlike EventDriven), and the
    impact map of every point: the impact LCP 0 <= w = W Λ + (1 + e) J v ⊥ Λ >= 0,
    W = J M⁻¹ Jᵀ, solved by Siconos' Lemke solver (siconos.numerics), v⁺ = v + M⁻¹ Jᵀ Λ
    (Eq. 20-23 for one point; at a separating state mirrored, see below)."""
    import siconos.numerics as sn

    q, v, tau = req["q"], req["v"], float(req["tau"])
    model = Model(req, q, v, tau, tau + 1.0)
    ds = model.ds
    sim = sk.TimeStepping(model.nsds, sk.TimeDiscretisation(1, tau, tau + 1.0))
    sim.insertIntegrator(sk.MoreauJeanOSI(0.5))
    sim.insertNonSmoothProblem(sk.LCP())
    sim.initialize()
    qv, vv = ds.q(), ds.velocity()
    ds.computeMass(qv)
    M = np.array(ds.mass())
    ds.computeFGyr(qv, vv)
    ds.computeFExt(tau)
    ds.computeFInt(tau, qv, vv)
    out = {"mass": M.tolist(), "fgyr": np.array(ds.fGyr()).tolist(), "fext": np.array(ds.fExt()).tolist(),
           "fint": np.array(ds.fInt()).tolist()}
    ds.computeFInt(tau, qv, sk.SiconosVector(np.zeros(3)))
    out["fint_at_rest"] = np.array(ds.fInt()).tolist()
    ds.initRhs(tau)
    ds.computeRhs(tau)
    out["acceleration"] = np.array(ds.rhs())[3:].tolist()
    if model.inters:
        hs, rates, jacs, impacts = [], [], [], []
        e = float(req["restitution"])
        for inter, rel in zip(model.inters, model.rels):
            inter.computeOutput(tau, 0)
            inter.computeOutput(tau, 1)
            J = np.array(rel.jachq()).reshape(1, 3)
            hs.append(float(inter.y(0)[0]))
            rates.append(float(inter.y(1)[0]))
            jacs.append(J.ravel().tolist())
            MinvJt = np.linalg.solve(M, J.T)
            rate = J @ np.array(v, float)
            # a separating point (ẏ > 0) has no impact: the LCP gives Λ = 0; the crosscheck's
            # map is Eq. 22-23's formula at every state, so the LCP is posed for the approach
            # -|ẏ| and its Λ carries the sign of -ẏ (the same W, the same solver)
            sign = 1.0 if rate[0] <= 0.0 else -1.0
            lcp = sn.LCP(J @ MinvJt, (1.0 + e) * sign * rate)
            z, w = np.zeros(1), np.zeros(1)
            info = sn.linearComplementarity_driver(lcp, z, w, sn.SolverOptions(sn.SICONOS_LCP_LEMKE))
            if info != 0:
                raise SiconosFailure(f"Siconos' Lemke solver failed on the impact LCP (info {info})")
            impacts.append((np.array(v, float) + sign * (MinvJt @ z)).tolist())
        out.update(gaps=hs, gap_rates=rates, gap_jacobians=jacs, impact=impacts)
    return out
