"""One MuJoCo trajectory of the engine (:class:`MuJoCoFlow`, :class:`_Run`): MuJoCo's rollouts in
chunks, the contacts read back as impacts and contact phases, the run's statistics.  The engine
(:mod:`.engine`) builds the model and the options; this is its loop."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from mbxval.reference.results import ContactPhase, Impact, SimulationError, Span, Status

from ..plumbing import Stop, WallClock
from .forcing import installed

try:  # importable (for `mbxval engines`) without the library
    import mujoco
    from mujoco import rollout as _rollout
except ImportError:  # pragma: no cover - exercised only without mujoco
    mujoco = _rollout = None

__all__ = ["MuJoCoFlow", "PHASE_FACTOR", "CHUNK", "MAX_FORCE_SAMPLES", "MAX_IMPACT_STATS",
           "PENETRATION_BASE", "PENETRATION_PER_TIME"]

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


class MuJoCoFlow:
    """A :class:`~mbxval.engines.protocol.Flow` on one MuJoCo trajectory (one :class:`_Run`)."""

    def __init__(self, engine, x0, t0: float):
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

    def __init__(self, eng, x0, t0: float):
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
        self.align = o["align_onsets"]
        self.n_aligned = 0
        self._cut_onset = None   # (τ of the step's start, point, _locate's answer): _aligned's onset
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
               "event_evaluations": self.n_locate, "aligned_onsets": self.n_aligned,
               "max_penetration": self.max_penetration,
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
                aligned = self._aligned(rows, sens) if self.align and ch.has_wall else None
                if aligned is not None:   # the steps re-phased at the chunk's first onset
                    rows, sens = aligned
                    n = len(rows) - 1
                if ch.has_wall:
                    self._events(rows, sens, cut=aligned is not None)
                self._samples_in(rows)
                self.state, self.sens = rows[-1].copy(), sens[-1].copy()
                self.n_steps += n
                self.n_chunks += 1
                n_left = (n_left - n if aligned is None else
                          int(math.floor((tau1 - self.state[0]) / h + 1e-9)))
        finally:
            roll.close()

    def _aligned(self, rows, sens):
        """With ``align_onsets``: the chunk's states up to its first contact onset, which
        becomes a step boundary (None: no onset in the chunk, or one already on a boundary).

        A fixed step feels a contact from the first RK4 stage that lies inside the wall, and
        MuJoCo's damper pushes at once (b v at zero penetration), so a start moved by far less
        than a step changes the stage that first feels it, and the end state jumps: the
        period map moves by whole steps (``capabilities.impacts == "stepped"``).  Here the
        onset is located on the point's free flight (:meth:`_locate`, to ``event_tol``), the
        step cut there and the free flight taken ``2 event_tol`` past it, inside the wall by
        |ḣ| 2 event_tol (the root lies within ``event_tol`` of the located time), so that every
        step after it feels the contact from its first stage: the map is continuous (its
        residual noise the onset's location, ``mbxval.studies.map_noise``), and the steps
        continue from the onset on their own grid.  A separation needs no cut: MuJoCo's
        contact never pulls, its force is already zero where the point leaves."""
        G = self._gaps(sens)
        enter = (G[1:] < 0.0) & (G[:-1] >= 0.0)
        steps = np.flatnonzero(enter.any(axis=1))
        if not len(steps):
            return None
        k = int(steps[0])
        best = None
        for i in np.flatnonzero(enter[k]):
            if G[k, i] == 0.0:       # already on a boundary
                continue
            found = self._locate(rows[k], int(i), entering=True, g0=G[k, i], g1=G[k + 1, i])
            if best is None or found[0] < best[1][0]:
                best = (int(i), found)
        if best is None or best[1][0] >= rows[k + 1, 0]:
            return None
        i, found = best
        # :meth:`_events` records this onset from the same location (not a second search)
        self._cut_onset = (float(rows[k, 0]), i, found)
        row, s = self._partial(rows[k], found[0] - rows[k, 0] + 2.0 * self.xtol, free=i)
        self.n_aligned += 1
        return np.vstack((rows[:k + 1], row[None, :])), np.vstack((sens[:k + 1], s[None, :]))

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

    def _events(self, rows, sens, cut: bool = False):
        """Contact onsets and separations between consecutive ``rows`` (states with ``sens``;
        ``cut``: the last step ends at an aligned onset, shorter than the timestep)."""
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
                last = cut and k == len(rows) - 2
                tau_c, row, s = self._locate(rows[k], i, entering=bool(inside[k + 1, i]), g0=G[k, i],
                                             g1=G[k + 1, i], h=rows[-1, 0] - rows[k, 0] if last else None)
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

    def _locate(self, row, i, *, entering, g0, g1, h=None):
        """The time (τ) where h_i crosses zero within the step from ``row``, with that state and sensors.

        An onset is located on the point's free flight (its contact geom off for the partial
        steps, the other points' contacts on): its contact is not active before it reaches the
        wall, and a partial step ending at the wall would otherwise feel it in its last RK4 stages
        (the pre-impact rates are the free ones).  A separation is located on the trajectory with
        its contact.  ``h``: the step's length (default the timestep; a step cut at an
        aligned onset is shorter).
        """
        if entering and self._cut_onset is not None and self._cut_onset[:2] == (float(row[0]), i):
            return self._cut_onset[2]      # located by _aligned already
        h = self.h if h is None else h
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
