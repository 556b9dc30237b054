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

With ``align_onsets`` the loop cuts the step at each contact onset (located as
below) and steps on from there (:meth:`_Run._aligned`).  Output samples and the final
state off the step grid are partial steps from the last grid state (the trajectory itself stays on its grid, so a :meth:`flow` advanced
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

import dataclasses
import math

import numpy as np

from mbxval.reference.geometry import ABSOLUTE, RELATIVE
from mbxval.reference.params import scaling
from mbxval.reference.results import EngineError

from ..laws import ErrorLaw, contact_time_law
from ..plumbing import EngineOptionError, Option, parse_options
from ..protocol import Capabilities, Engine, RawRun
from .build import INTEGRATORS, ContactSettings, MuJoCoChain
from .contact import IMPEDANCE, RULES, from_solref, soft_wall
from .forcing import FORCING_MODES
from .trajectory import (  # noqa: F401 -- re-exported: the run's constants
    CHUNK,
    MAX_FORCE_SAMPLES,
    MAX_IMPACT_STATS,
    PENETRATION_BASE,
    PENETRATION_PER_TIME,
    PHASE_FACTOR,
    MuJoCoFlow,
    _Run,
)
from .workprecision import LINES

try:  # the engine module must import (for `mbxval engines`) without the library
    import mujoco
except ImportError:  # pragma: no cover - exercised only without mujoco
    mujoco = None

__all__ = ["MuJoCoEngine", "MuJoCoFlow", "DEFAULT_CONTACT_TIME", "DEFAULT_STEPS_PER_CONTACT",
           "PHASE_FACTOR", "CHUNK"]

#: default nominal contact duration T, non-dimensional (see the engine's docstring)
DEFAULT_CONTACT_TIME = 3e-3
#: default steps per contact duration when the timestep is not given
DEFAULT_STEPS_PER_CONTACT = 20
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
    "align_onsets": Option("bool", False, "cut the step at every contact onset, located on the "
                           "point's free flight, and step on from there: the period map becomes "
                           "continuous (impacts located, not stepped; see .trajectory._Run._aligned)"),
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
        align_onsets (False): cut the step at every contact onset and step on from there
            (:meth:`.trajectory._Run._aligned`): MuJoCo's own steps, re-phased, so that no
            start moved by less than a step changes the stage that first feels the damper;
            the period map is then continuous and its impacts located (``capabilities_at``),
            which the dynamics study runs (``dynamics_options``).  Measured on blue's period
            map at contact time 1e-2: central differences at 1e-5 and 1e-4 differ by 3.0e-6
            with the cut (the reference: 2.3e-6) and by 18 without it
            (``tests/engines/test_mujoco.py``).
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

    #: the dynamics study's maps cut the step at every onset: continuous, so shot and
    #: differenced (continuation), not swept (see :meth:`capabilities_at`)
    dynamics_options = {"align_onsets": True}
    #: the contact times of the dynamics study's order: at the report's softest, 1e-2, the 6d
    #: orbit has no fold within [0.78211, 0.788315] (its fold 1.2e-3 below the rigid one at
    #: 3e-3 and 4.0e-4 at 1e-3: order 1 would put it at 0.7843), short of the asymptotic range
    dynamics_compliance = ("contact_time", (3e-3, 2e-3, 1e-3))

    @classmethod
    def capabilities_at(cls, options: dict) -> Capabilities:
        """With ``align_onsets`` every contact onset is a step boundary located to
        ``event_tol`` (:meth:`.trajectory._Run._aligned`): impacts 'located'."""
        if options.get("align_onsets") is True:
            return dataclasses.replace(cls.capabilities, impacts="located")
        return cls.capabilities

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
        self.capabilities = self.capabilities_at(o)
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
