"""MuJoCo engine: the MJCF chain (:mod:`.build`) stepped by MuJoCo, a soft wall mapped from e.

Built from the scenario's PHYSICAL parameters; MuJoCo integrates in physical time τ
with its own fixed-step integrators (RK4, semi-implicit Euler, implicit,
implicitfast) and its own soft-contact solver; the adapter converts to
non-dimensional time t = α1 τ and absolute angles ψ = ABSOLUTE θ on output (Eq. 16-17).

The loop (:class:`_Run`): MuJoCo steps on the grid τ0 + k h in chunks of up to
:data:`CHUNK` steps through ``mujoco.rollout`` (the mj_step loop in C: no Python per
step; the forcing is MuJoCo's control callback, see :mod:`.forcing`), returning every
step's state and sensors.  Nothing in the loop changes the dynamics: contacts are
MuJoCo's.  From the per-step gaps h_i = (y(O_{i+1}) + h)/l1 (MuJoCo's ``framepos``
sensors; Eq. 36) the loop only *records*:

* a contact of point i starts where h_i turns negative (MuJoCo's contact becomes
  active: its distance is l1 h_i) and ends where h_i turns non-negative; both
  instants are located to ``event_tol`` by Brent's method on partial MuJoCo steps
  (``mj_step`` with the timestep cut to δ from the step's start state; the onset on
  the point's free flight, its contact geom off, since a partial step ending at the
  wall already feels the contact in its last RK4 stage);
* each contact that starts in the run gives an :class:`Impact` with ``t`` = the
  ONSET (first touch), ``psi`` and ``dpsi_minus`` at the onset and ``dpsi_plus`` at
  SEPARATION (gap back to zero), so ``t`` of the first impact compares with the rigid
  impact time exactly, and -ḣ⁺/ḣ⁻ (stats ``restitution``) is the restitution the soft
  contact actually produced;
* contacts of one point separated by flights shorter than the nominal contact
  duration T (:func:`.contact.duration_factor`; a point chattering on the wall, as a
  soft contact does while an e < 1 collapse settles) form one chain: only its first
  contact is an Impact; a chain lasting more than :data:`PHASE_FACTOR` T is a
  :class:`ContactPhase` [first onset, last separation] with the normal force of
  MuJoCo's ``contact`` sensor at every step in contact, in units of M1/l1 (the
  Impact of a resting contact therefore carries its first separation's rates);
* a contact still open at the end of a run is not an Impact (stats
  ``open_contacts``); a chain open longer than PHASE_FACTOR T is closed as a phase there.

Output samples and the final state off the step grid are partial steps from the
last grid state (the trajectory itself stays on its grid, so a :meth:`flow` advanced
span by span is the same trajectory as one run).

Measured (``mbxval workprecision``, ``mbxval calibrate``; RK4, 20 steps per contact):
the first impact time agrees with the rigid reference to ~1e-12 (free flight); after
a contact, impact times on the red orbit (``impacting-periodic``) are off by 0.78 T
and states (away from impacts) by 8.2 T; the restitution is e + c T (c = 1.07 there,
0.30 for the first impact of ``unequal-rods``), plus a grid-phase scatter of ~1e-3 at
20 steps per contact for e < 1 (the damper force jumps at the onset).  A resting
point chatters at the contact's period T (MuJoCo's rest penetration (1 - d) a/k is
~1e-11 l1 at d = 0.9999): one chain, one phase.  Cost (``mbxval bench``): 55 ms CPU per
time unit at the default T = 3e-3 (h = 1.5e-4, ~8 µs per RK4 step; Euler steps cost a
third), ~950x the reference engine; a Python loop over ``mj_step`` costs the same per step
(MuJoCo's pipeline, not Python, dominates for three joints).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from mbxval.reference.geometry import ABSOLUTE, RELATIVE
from mbxval.reference.params import scaling
from mbxval.reference.results import ContactPhase, EngineError, Impact, SimulationError, Span, Status

from ..laws import ErrorLaw, contact_time_law
from ..plumbing import EngineOptionError, Option, Stop, WallClock, parse_options
from ..protocol import Capabilities, Engine, RawRun
from .build import INTEGRATORS, ContactSettings, MuJoCoChain
from .contact import IMPEDANCE, RULES, from_solref, soft_wall
from .forcing import FORCING_MODES, installed
from .workprecision import LINES

try:  # the engine module must import (for `mbxval engines`) without the library
    import mujoco
    from mujoco import rollout as _rollout
except ImportError:  # pragma: no cover - exercised only without mujoco
    mujoco = _rollout = None

__all__ = ["MuJoCoEngine", "MuJoCoFlow", "DEFAULT_CONTACT_TIME", "DEFAULT_STEPS_PER_CONTACT",
           "PHASE_FACTOR", "CHUNK"]

#: default nominal contact duration T, non-dimensional (see the engine's docstring)
DEFAULT_CONTACT_TIME = 3e-3
#: default steps per contact duration when the timestep is not given
DEFAULT_STEPS_PER_CONTACT = 20
#: a contact longer than this many nominal durations is a persistent-contact phase
PHASE_FACTOR = 3.0
#: steps per ``mujoco.rollout`` call
CHUNK = 1024
#: a contact phase keeps at most this many force samples (every k-th step); the stats keep the
#: measured restitution and duration of at most this many impacts
MAX_FORCE_SAMPLES = MAX_IMPACT_STATS = 2000
#: an initial state deeper in the wall than PENETRATION_BASE + PENETRATION_PER_TIME * T
#: (units of l1; a contact at |ḣ| ~ 1 reaches |ḣ| T/π) is an error, not a restart inside a contact
PENETRATION_BASE, PENETRATION_PER_TIME = 0.01, 10.0

_OWN = {
    "timestep": Option("positive", None, "MuJoCo's timestep, non-dimensional (default: the smaller of "
                       "2π/(ω1 steps_per_period) and contact_time/steps_per_contact)"),
    "contact_time": Option("positive", DEFAULT_CONTACT_TIME, "nominal duration T of one contact of the "
                           "soft wall, non-dimensional (sets solref from e, see .contact)",
                           bounds=(3e-10, 1e50, "a contact shorter than 3e-10 (a wall stiffer than "
                                   "1e20) is not resolved by a double at the run's times")),
    "steps_per_contact": Option("count", DEFAULT_STEPS_PER_CONTACT, "steps per contact duration when "
                                "timestep is not given", minimum=1),
    "restitution_rule": Option("choice", "no-tension", "how e sets the damping ratio", choices=RULES),
    "diagexact": Option("bool", True, "MuJoCo's exact constraint-space inertia diagonal (flag diagexact)"),
    "forcing": Option("choice", "native", "how the forcing reaches MuJoCo (see .forcing)",
                      choices=FORCING_MODES),
}


def _require_mujoco():
    if mujoco is None:
        raise EngineError("engine mujoco: the `mujoco` package is not installed (pip install mujoco)")


def _pair(name, value, n):
    try:
        vals = tuple(float(v) for v in (value.split() if isinstance(value, str) else value))
    except (TypeError, ValueError):
        raise EngineError(f"mujoco: option {name}: expected {n} numbers, got {value!r}") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise EngineError(f"mujoco: option {name}: expected {n} finite numbers, got {value!r}")
    return vals


class MuJoCoEngine(Engine):
    """MuJoCo (MJCF chain, mj_step via rollout, soft contact mapped from e).

    Options (plus the common ones of :mod:`mbxval.engines.plumbing`; ``rtol``, ``atol``,
    ``v_stick``, ``persistent_contact``, ``max_events_per_step``, ``max_rattle_impacts`` and
    ``gap_tol`` have no effect on a fixed-step soft-contact engine):
        integrator: 'rk4' (default), 'euler' (MuJoCo's semi-implicit Euler, implicit joint
            damping), 'implicit', 'implicitfast'.
        timestep: non-dimensional step (default: min(2π/(ω1 steps_per_period),
            contact_time / steps_per_contact)).
        contact_time: nominal contact duration T (non-dimensional, default 3e-3): the wall
            is the unit-mass spring-damper of :func:`.contact.soft_wall` with restitution e
            lasting T.  steps_per_contact (20), restitution_rule ('no-tension' or 'linear').
            Measured (``mbxval workprecision``): impact times after the first
            contact are off by ~0.78 T on the red orbit and the restitution is e + O(T), so the
            default (h = T/20 = 1.5e-4) gives ~2.4e-3 at ~950x the reference's cost.
        solref, solimp: MuJoCo's contact parameters directly (SI units; 2 and 5 numbers),
            instead of the mapping; diagexact (True): MuJoCo's exact inertia diagonal.
        forcing: 'native' (C control callback, default), 'python' or 'hold' (see .forcing).
        event_tol: precision of contact onset/separation times (non-dimensional).
        wall_clock_limit: seconds before Status.TIME_LIMIT.
    """

    name = "mujoco"
    color = "tab:red"
    distributions = ("mujoco",)
    install = "pip install mujoco"
    probe_family = "mujoco"
    default_integrator = "rk4"
    work_precision = LINES
    compliance = ("contact_time", (1e-2, 3e-3, 1e-3))
    library_timing = "profile"
    library_markers = ("mujoco",)

    @classmethod
    def relative_work(cls, options: dict, scenario) -> float:
        """Fixed steps: the engine's rule, ``timestep`` else min(2π/(ω1 N), T / steps per contact)."""
        run = scenario.run
        h0 = min(scenario.period / run.steps_per_period, DEFAULT_CONTACT_TIME / DEFAULT_STEPS_PER_CONTACT)
        n = options.get("steps_per_period", run.steps_per_period)
        h = options.get("timestep") or min(
            scenario.period / n, options.get("contact_time", DEFAULT_CONTACT_TIME)
            / options.get("steps_per_contact", DEFAULT_STEPS_PER_CONTACT))
        return h0 / h

    @classmethod
    def model_probes(cls, physical) -> list:
        from .probe import probes
        return probes(physical)

    # soft contact, a linear spring-damper constraint (solref); a resting point chatters with
    # the contact period and its contacts are merged into phases: no held constraint
    capabilities = Capabilities(contact=("soft", "spring-damper"), integrators=tuple(INTEGRATORS),
                                spectra=("perturbation",), restart=True, persistent_contact=False,
                                multi_contact=True,
                                coordinates="minimal", time="physical", impacts="stepped")

    def __init__(self, scenario, **options):
        _require_mujoco()
        opts = dict(options)
        solref = opts.pop("solref", None)
        solimp = opts.pop("solimp", None)
        o = parse_options(self.name, opts, scenario.run, _OWN, integrators=tuple(INTEGRATORS))
        if solref is not None:
            o["solref"] = _pair("solref", solref, 2)
        if solimp is not None:
            o["solimp"] = _pair("solimp", solimp, 5)
        super().__init__(scenario, **o)
        ph = scenario.physical
        self.physical = ph
        self.sc = scaling(ph)
        self.alpha = self.sc.alpha1
        self.has_wall = math.isfinite(ph.wall_depth)
        self.wall = None
        contact = None
        if self.has_wall:
            try:
                if solref is not None:
                    imp = o.get("solimp") or (IMPEDANCE, IMPEDANCE, 0.001, 0.5, 2.0)
                    self.wall = from_solref(o["solref"], imp)
                else:
                    self.wall = soft_wall(ph.restitution, o["contact_time"] / self.alpha, o["restitution_rule"])
                    if solimp is not None:
                        self.wall = from_solref(self.wall.solref, o["solimp"])
            except ValueError as exc:  # a restitution no soft wall returns, a bad solref: bad input
                raise EngineOptionError(f"mujoco: {exc}") from None
            contact = ContactSettings(self.wall.solref, self.wall.solimp, o["diagexact"])
        period = 2.0 * math.pi / scenario.params.omega1
        h = o["timestep"]
        if h is None:
            h = period / o["steps_per_period"]
            if self.has_wall:
                h = min(h, self.wall.duration * self.alpha / o["steps_per_contact"])
        self.timestep = float(h)  # non-dimensional
        self.chain = MuJoCoChain(ph, timestep=self.timestep / self.alpha, integrator=o["integrator"],
                                 contact=contact)

    @classmethod
    def version(cls) -> str:
        _require_mujoco()
        return str(mujoco.__version__)

    @property
    def contact_time(self) -> float:
        """The wall's nominal contact duration T, non-dimensional (nan without a wall)."""
        return self.wall.duration * self.alpha if self.wall is not None else math.nan

    def error_law(self) -> ErrorLaw:
        """With a wall: the contact duration T (the timestep T/steps_per_contact follows it, or a
        given timestep scales with it); without one: the timestep, h⁴ for RK4, h for the Euler
        family (MuJoCo's semi-implicit Euler, implicit, implicitfast)."""
        o = self.options
        if self.has_wall:
            if o.get("solref") is not None:
                raise EngineError("mujoco: a contact given by solref has no contact-time law: "
                                  "give contact_time instead")
            coupled = (("timestep", o["timestep"]),) if o["timestep"] is not None else ()
            law = contact_time_law("soft", self.contact_time)
            return ErrorLaw(**{**law.__dict__, "coupled": coupled})
        order = 4.0 if o["integrator"] == "rk4" else 1.0
        return ErrorLaw(line=o["integrator"], setting="h", value=self.timestep, order=order,
                        option="timestep", theory=f"MuJoCo's {o['integrator']} on a fixed step: "
                        f"global error O(h^{order:g})")

    def contact_duration(self, effective_mass: float = 1.0) -> float | None:
        """T: the soft wall's contact lasts its nominal duration whatever the effective mass
        (MuJoCo scales the spring-damper by the constraint's own inertia)."""
        return self.contact_time if self.has_wall else None

    # -- coordinate maps (non-dimensional absolute <-> physical relative) ---------
    def to_internal(self, x):
        """x = (ψ, dψ/dt) (6,) -> (θ, dθ/dτ) (6,)."""
        x = np.asarray(x, float)
        return np.concatenate((RELATIVE @ x[:3], self.alpha * (RELATIVE @ x[3:])))

    def to_external(self, y):
        """(θ, dθ/dτ) (..., 6) -> x = (ψ, dψ/dt) (..., 6)."""
        y = np.asarray(y, float)
        return np.concatenate((y[..., :3] @ ABSOLUTE.T, (y[..., 3:] @ ABSOLUTE.T) / self.alpha), axis=-1)

    def settings(self) -> dict:
        """The MuJoCo settings of this engine (non-dimensional times, SI contact parameters)."""
        out = {"integrator": self.options["integrator"], "timestep": self.timestep,
               "forcing": self.options["forcing"]}
        if self.wall is not None:
            w = self.wall
            out.update({"contact_time": self.contact_time, "solref": list(w.solref), "solimp": list(w.solimp),
                        "damping_ratio": w.zeta, "stiffness": w.stiffness, "contact_damping": w.damping,
                        "restitution_rule": w.rule, "diagexact": self.options["diagexact"]})
        return out

    def _simulate_impl(self, x0, t0, grid, t_end) -> RawRun:
        run = _Run(self, x0, t0)
        ts, xs = run.advance(t_end, grid)
        impacts, contacts = run.take()
        phases, open_n = run.close()
        stats = run.stats()
        stats["open_contacts"] = open_n
        return RawRun(t=ts, x=xs, t_final=run.t if run.status.ok else run.t_reached, x_final=run.x,
                      impacts=impacts, contacts=contacts + phases, stats=stats, status=run.status,
                      message=run.message)

    def flow(self, x0=None, t0: float | None = None) -> MuJoCoFlow:
        """The trajectory through (x0, t0), kept in MuJoCo between spans (contacts straddle spans)."""
        sc = self.scenario
        return MuJoCoFlow(self, sc.x0 if x0 is None else x0, sc.t0 if t0 is None else t0)


class MuJoCoFlow:
    """A :class:`~mbxval.engines.protocol.Flow` on one MuJoCo trajectory (one :class:`_Run`)."""

    def __init__(self, engine: MuJoCoEngine, x0, t0: float):
        self.run = _Run(engine, np.asarray(x0, float), float(t0))

    @property
    def t(self) -> float:
        return self.run.t

    @property
    def x(self) -> np.ndarray:
        return self.run.x

    def advance(self, t1: float, t_out=None) -> Span:
        if not self.run.status.ok:
            raise SimulationError(f"mujoco: the flow stopped at t = {self.run.t_reached:.12g}: {self.run.message}")
        grid = np.asarray([t1] if t_out is None else t_out, dtype=float).ravel()
        ts, xs = self.run.advance(float(t1), grid)
        impacts, contacts = self.run.take()
        return Span(t=ts, x=xs, impacts=impacts, contacts=contacts, status=self.run.status,
                    message=self.run.message)


@dataclass
class _Chain:
    """Contacts of one point separated by flights shorter than T (times non-dimensional)."""

    t_start: float
    #: (t, psi, dpsi, hdot) at the first touch until its separation is recorded (None: in contact at
    #: the run's start, or already recorded)
    onset: tuple | None
    t_sep: float = math.nan  # the last separation (while waiting for the next onset)
    force_t: list = field(default_factory=list)
    force: list = field(default_factory=list)


class _Run:
    """One MuJoCo trajectory from (x0, t0), advanced to later times by :meth:`advance`."""

    def __init__(self, eng: MuJoCoEngine, x0, t0: float):
        self.eng, self.ch = eng, eng.chain
        ch = self.ch
        o = eng.options
        self.alpha, self.h = eng.alpha, ch.model.opt.timestep
        self.M1, self.l1 = eng.sc.M1, eng.sc.l1
        self.depth = eng.physical.wall_depth
        self.omega = eng.physical.forcing_frequency
        self.hold = o["forcing"] == "hold"
        self.forcing = o["forcing"]
        self.xtol = o["event_tol"] / self.alpha
        self.clock = WallClock(eng.name, o["wall_clock_limit"],
                               cause=lambda: f"{self.n_contacts} contacts so far, timestep {eng.timestep:.3g}")
        self.t_nominal = eng.contact_time
        self.status, self.message = Status.SUCCESS, ""
        self.n_steps = self.n_chunks = self.n_contacts = self.n_locate = 0
        self.max_penetration = 0.0
        self.records, self.records_taken = [], []  # (Impact, restitution, duration)
        self.phases = []
        self.open = [None, None, None]  # chains in contact now
        self.pending = [None, None, None]  # chains between contacts (a flight shorter than T may resume them)
        self.n_resumed = 0
        y0 = eng.to_internal(x0)
        tau0 = float(t0) / self.alpha
        with installed(self.forcing):
            self._load_internal(y0, tau0)
            self.state = ch.full_state()
            self.sens = np.array(ch.data.sensordata)
        self.t = self.t_reached = float(t0)
        self.x = np.asarray(x0, float).copy()
        if ch.has_wall:
            g = self._gaps(self.sens)
            worst = int(np.argmin(g))
            limit = PENETRATION_BASE + PENETRATION_PER_TIME * self.t_nominal
            if g[worst] < -limit:
                raise SimulationError(f"mujoco: the initial state penetrates the wall: h{worst + 1} = "
                                      f"{g[worst]:.6g} < -{limit:.3g} (Eq. 36), deeper than a soft contact "
                                      "reaches")
            for i in np.flatnonzero(g < 0.0):
                self.open[i] = _Chain(t_start=self.t, onset=None)

    # -- MuJoCo state helpers --------------------------------------------------------
    def _load_internal(self, y, tau):
        self.ch.set_state(y[:3], y[3:], tau, forward=False)
        if self.hold:
            self.ch.data.ctrl[0] = math.cos(self.omega * tau)
        mujoco.mj_forward(self.ch.model, self.ch.data)

    def _gaps(self, sens):
        return (self.ch.point_heights(sens) + self.depth) / self.l1

    def _rates(self, sens):
        return self.ch.point_rates(sens) / (self.l1 * self.alpha)

    def _external(self, rows):
        rows = np.asarray(rows)
        return self.eng.to_external(rows[..., 1:7])

    def _partial(self, row, delta, *, free=None):
        """State row and sensors after a step of ``delta`` seconds from the state ``row`` (``free``:
        a point 0, 1, 2 whose contact geom is switched off, its free flight)."""
        ch = self.ch
        m, d = ch.model, ch.data
        ch.load_full_state(row)
        if free is not None:
            m.geom_contype[ch.geoms[free]] = 0
        try:
            if delta > 0.0:
                if self.hold:
                    d.ctrl[0] = math.cos(self.omega * row[0])
                m.opt.timestep = delta
                mujoco.mj_step(m, d)
            mujoco.mj_forward(m, d)
        finally:
            m.opt.timestep = self.h
            if free is not None:
                m.geom_contype[ch.geoms[free]] = 1
        return ch.full_state(), np.array(d.sensordata)

    # -- the public side ---------------------------------------------------------------
    def advance(self, t1: float, grid) -> tuple[np.ndarray, np.ndarray]:
        """Integrate to t1 (non-dimensional); the samples (t (k,), x (k, 6)) at the grid times reached."""
        grid = np.asarray(grid, float).ravel()
        grid = grid[(grid >= self.t - 1e-12 * max(1.0, abs(self.t))) & (grid <= t1 + 1e-12 * max(1.0, abs(t1)))]
        self._ts, self._xs = [], []
        self._grid = grid / self.alpha
        self._gi = 0
        if not self.status.ok:
            return np.empty(0), np.empty((0, 6))
        tau1 = t1 / self.alpha
        try:
            with installed(self.forcing):
                self._steps_to(tau1)
                self._samples_rest()
                row, sens = self._partial(self.state, max(tau1 - self.state[0], 0.0))
                self.x = self._external(row)
                self.t = self.t_reached = float(t1)
        except Stop as stop:
            self.status, self.message = stop.status, stop.message
            self.x = self._external(self.state)
            self.t_reached = float(self.state[0] * self.alpha)
        x = np.array(self._xs).reshape(-1, 6)
        return np.array(self._ts, float), x

    def take(self):
        """Impacts and phases recorded since the last call, each in time order."""
        recs = self.records
        self.records_taken += recs
        self.records = []
        impacts = [r[0] for r in sorted(recs, key=lambda r: r[0].t)]
        phases, self.phases = sorted(self.phases, key=lambda c: c.t_start), []
        return impacts, phases

    def close(self):
        """End the chains at the current time: phases for long ones; (phases, contacts still open)."""
        n_open = 0
        for i in range(3):
            p = self.pending[i]
            if p is not None and self.t - p.t_sep < self.t_nominal:  # in a chattering flight: still on
                self.open[i], self.pending[i] = p, None
            elif p is not None:
                self._finalize(i)
            ep = self.open[i]
            if ep is not None:
                n_open += 1
                if self.t - ep.t_start > PHASE_FACTOR * self.t_nominal:
                    self.phases.append(self._phase(i, ep, self.t))
                self.open[i] = None
        out, self.phases = sorted(self.phases, key=lambda c: c.t_start), []
        return out, n_open

    def stats(self) -> dict:
        recs = self.records_taken + self.records
        recs = sorted(recs, key=lambda r: r[0].t)
        out = {"steps": self.n_steps, "rollout_calls": self.n_chunks, "contacts": self.n_contacts,
               "resumed_contacts": self.n_resumed,
               "event_evaluations": self.n_locate, "max_penetration": self.max_penetration,
               "restitution": [r[1] for r in recs[:MAX_IMPACT_STATS]],
               "contact_durations": [r[2] for r in recs[:MAX_IMPACT_STATS]]}
        if recs:
            e = np.array([r[1] for r in recs])
            out.update({"restitution_median": float(np.median(e)), "restitution_min": float(e.min()),
                        "restitution_max": float(e.max())})
        out.update(self.eng.settings())
        return out

    # -- the loop --------------------------------------------------------------------
    def _steps_to(self, tau1):
        ch = self.ch
        m, d = ch.model, ch.data
        h = self.h
        n_left = int(math.floor((tau1 - self.state[0]) / h + 1e-9))
        roll = _rollout.Rollout(nthread=0)
        try:
            while n_left > 0:
                self.clock.check(self.state[0] * self.alpha, tau1 * self.alpha)
                n = min(CHUNK, n_left)
                st = np.empty((1, n, ch.nstate))
                sd = np.empty((1, n, m.nsensordata))
                control = None
                if self.hold:
                    taus = self.state[0] + h * np.arange(n)
                    control = np.cos(self.omega * taus).reshape(1, n, 1)
                roll.rollout([m], [d], self.state[None, :], control, control_spec=int(mujoco.mjtState.mjSTATE_CTRL),
                             skip_checks=True, nstep=n, initial_warmstart=None, state=st, sensordata=sd,
                             chunk_size=None)
                st, sd = st[0], sd[0]
                bad = ~np.all(np.isfinite(st), axis=1)
                if bad.any():
                    k = int(np.argmax(bad))
                    raise Stop(Status.NONFINITE, f"mujoco: non-finite state at t = "
                                                 f"{(self.state[0] + (k + 1) * h) * self.alpha:.12g}")
                ch.load_full_state(st[-1])
                mujoco.mj_forward(m, d)
                rows = np.vstack((self.state[None, :], st))
                sens = np.vstack((sd, np.array(d.sensordata)[None, :]))
                if ch.has_wall:
                    self._events(rows, sens)
                self._samples_in(rows)
                self.state, self.sens = rows[-1].copy(), sens[-1].copy()
                self.n_steps += n
                self.n_chunks += 1
                n_left -= n
        finally:
            roll.close()

    def _samples_rest(self):
        """Samples at the grid times left after the last grid state (partial steps from it)."""
        while self._gi < len(self._grid):
            tau_s = self._grid[self._gi]
            row, _ = self._partial(self.state, max(tau_s - self.state[0], 0.0))
            self._ts.append(tau_s * self.alpha)
            self._xs.append(self._external(row))
            self._gi += 1

    def _samples_in(self, rows):
        """Samples at the grid times before the last of the states ``rows`` (partial steps)."""
        times = rows[:, 0]
        while self._gi < len(self._grid) and self._grid[self._gi] < times[-1]:
            tau_s = self._grid[self._gi]
            k = max(int(np.searchsorted(times, tau_s, side="right")) - 1, 0)
            delta = tau_s - times[k]
            row = rows[k] if delta <= 0.0 else self._partial(rows[k], delta)[0]
            self._ts.append(tau_s * self.alpha)
            self._xs.append(self._external(row))
            self._gi += 1

    def _events(self, rows, sens):
        """Contact onsets and separations between consecutive ``rows`` (states with ``sens``)."""
        G = self._gaps(sens)  # (n+1, 3)
        inside = G < 0.0
        if inside[1:].any():
            self.max_penetration = max(self.max_penetration, float(-G[1:].min()))
        times = rows[:, 0] * self.alpha
        F = None
        for i in range(3):
            changes = np.flatnonzero(inside[1:, i] != inside[:-1, i])
            if not len(changes) and self.open[i] is None:
                continue
            if F is None:
                F = self.ch.normal_forces(sens) * self.l1 / self.M1
            prev = 0
            for k in changes:
                ep = self.open[i]
                if ep is not None:
                    ep.force_t.extend(times[prev + 1:k + 1])
                    ep.force.extend(F[prev + 1:k + 1, i])
                tau_c, row, s = self._locate(rows[k], i, entering=bool(inside[k + 1, i]), g0=G[k, i], g1=G[k + 1, i])
                t_c = tau_c * self.alpha
                x_c = self._external(row)
                hdot = float(self._rates(s)[i])
                if inside[k + 1, i]:
                    self._onset(i, t_c, x_c, hdot)
                elif ep is not None:
                    self._separate(i, ep, t_c, x_c, hdot)
                prev = k
            ep = self.open[i]
            if ep is not None:
                ep.force_t.extend(times[prev + 1:])
                ep.force.extend(F[prev + 1:, i])
        for i in range(3):  # chains whose flight has outlasted T are over
            p = self.pending[i]
            if p is not None and times[-1] - p.t_sep >= self.t_nominal:
                self._finalize(i)

    def _locate(self, row, i, *, entering, g0, g1):
        """The time (τ) where h_i crosses zero within the step from ``row``, with that state and sensors.

        An onset is located on the point's free flight (its contact geom off for the partial
        steps, the other points' contacts on): its contact is not active before it reaches the
        wall, and a partial step ending at the wall would otherwise feel it in its last RK4 stages
        (the pre-impact rates are the free ones).  A separation is located on the trajectory with
        its contact.
        """
        h = self.h
        free = i if entering else None
        if entering and g0 == 0.0:
            s = self._partial(row, 0.0, free=free)
            return row[0], s[0], s[1]
        if not entering and g1 == 0.0:
            s = self._partial(row, h)
            return row[0] + h, s[0], s[1]
        cache = {}

        def f(delta):
            self.n_locate += 1
            cache[delta] = self._partial(row, delta, free=free)
            return float(self._gaps(cache[delta][1])[i])

        if entering and f(h) >= 0.0:  # the step reached the wall only through its contact's stages
            s = cache[h]
            return row[0] + h, s[0], s[1]
        delta = brentq(f, 0.0, h, xtol=self.xtol, rtol=4 * np.finfo(float).eps, maxiter=200)
        if delta not in cache:
            f(delta)
        r, s = cache[delta]
        return row[0] + delta, r, s

    def _onset(self, i, t_c, x_c, hdot):
        p = self.pending[i]
        if p is not None and t_c - p.t_sep < self.t_nominal:  # a flight shorter than T: chattering
            self.pending[i], self.open[i] = None, p
            self.n_resumed += 1
            return
        if p is not None:
            self._finalize(i)
        self.n_contacts += 1
        self.open[i] = _Chain(t_start=t_c, onset=(t_c, x_c[:3].copy(), x_c[3:].copy(), hdot))

    def _separate(self, i, ep, t_c, x_c, hdot):
        if ep.onset is not None:
            t_on, psi, dpsi, hdot_on = ep.onset
            e_eff = -hdot / hdot_on if hdot_on != 0.0 else math.nan
            self.records.append((Impact(t=t_on, constraint=i + 1, psi=psi, dpsi_minus=dpsi, dpsi_plus=x_c[3:].copy()),
                                 e_eff, t_c - t_on))
            ep.onset = None
        ep.t_sep = t_c
        self.open[i], self.pending[i] = None, ep

    def _finalize(self, i):
        ep, self.pending[i] = self.pending[i], None
        if ep.t_sep - ep.t_start > PHASE_FACTOR * self.t_nominal:
            self.phases.append(self._phase(i, ep, ep.t_sep))

    def _phase(self, i, ep, t_end):
        stride = max(1, math.ceil(len(ep.force) / MAX_FORCE_SAMPLES))
        return ContactPhase(t_start=ep.t_start, t_end=t_end, constraint=i + 1,
                            force_t=tuple(float(v) for v in ep.force_t[::stride]),
                            force=tuple(float(v) for v in ep.force[::stride]))
