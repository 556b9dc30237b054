"""Pure-Python fallback of the reference driver (backend ``"casadi"``).

A line-by-line transcription of ``solver.c`` (read its header comment for the
algorithm: steps, segments, partial steps, event location, Hermite grazing
test, resolution of simultaneous impacts, rattling rule, variational part)
with the same CasADi functions (:func:`mbxval.reference.compiled.functions`)
evaluated by CasADi instead of compiled C.  It works on the same
:class:`~mbxval.reference.compiled.MbxState` / ``MbxOptions`` structures, so
:class:`~mbxval.reference.integrator.Flow` drives both backends identically.
About three orders of magnitude slower than the compiled route: meant for
tests (which check that both agree) and machines without a C compiler.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from ..params import NONDIM_FIELDS
from .compiled import NZ, functions

__all__ = ["integrate", "DP_A", "DP_B", "DP_C", "DP_E"]

NX = 6
_E, _Q, _W = (NONDIM_FIELDS.index(k) for k in ("e", "q1", "omega1"))
OK, ACCUMULATION, NONFINITE, MAX_EVENTS, BUFFER_FULL, BAD_INPUT = range(6)
EV_IMPACT, EV_CONTACT_START, EV_CONTACT_END = range(3)
EVK_NONE, EVK_CROSS, EVK_RELEASE, EVK_STUCK = range(4)

DP_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
DP_A = np.array([
    [0, 0, 0, 0, 0, 0, 0],
    [1 / 5, 0, 0, 0, 0, 0, 0],
    [3 / 40, 9 / 40, 0, 0, 0, 0, 0],
    [44 / 45, -56 / 15, 32 / 9, 0, 0, 0, 0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0, 0, 0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0, 0],
    [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0]])
DP_B = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0])
DP_E = np.array([-71 / 57600, 0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])


@functools.lru_cache(maxsize=1)
def _fns():
    return functions()


def _np(v):
    return np.asarray(v, dtype=float).ravel(order="F")


class _Ctx:
    """Mirror of ctx_t: parameters, options, state, evaluation counters, event buffer."""

    def __init__(self, p, o, s, ev, ev_cap, n_ev):
        self.F = _fns()
        self.p = np.asarray(p, float)
        self.p_inel = self.p.copy()
        self.p_inel[_E] = 0.0
        self.q1, self.omega1 = self.p[_Q], self.p[_W]
        self.o, self.s = o, s
        self.nz = NZ if o.variational else NX
        self.ev, self.ev_cap, self.n_ev = ev, ev_cap, n_ev
        self._fcache = {}

    def forcing(self, t):
        u = self._fcache.get(t)
        if u is None:
            if len(self._fcache) > 8:
                self._fcache.clear()
            u = self._fcache[t] = self.q1 * math.cos(self.omega1 * t)
        return u

    def flow(self, mode, n, t, z):
        u = self.forcing(t)
        self.s.rhs_evals += 1
        if n == NX:
            fn = self.F["mbx_rhs"] if mode == 0 else self.F[f"mbx_contact{mode}"]
            return _np(fn(z[:NX], u, self.p)[0] if mode else fn(z[:NX], u, self.p))
        fn = self.F["mbx_var"] if mode == 0 else self.F[f"mbx_cvar{mode}"]
        f, aphi, div = fn(z[:NX], z[NX:NX + 36].reshape(6, 6, order="F"), u, self.p)
        return np.concatenate([_np(f), _np(aphi), _np(div)])

    def gaps(self, x):
        h, hd, gh = self.F["mbx_gaps"](x[:NX], self.p)
        return _np(h), _np(hd), np.asarray(gh, float)

    def multiplier(self, gi, t, x):
        self.s.rhs_evals += 1
        _, lam = self.F[f"mbx_contact{gi + 1}"](x[:NX], self.forcing(t), self.p)
        return float(lam)

    def gapacc(self, t, x):
        return _np(self.F["mbx_gapacc"](x[:NX], self.forcing(t), self.p))


class _Seg:
    """Mirror of seg_t: a segment start (t0, z0), cached first stage, mode, gaps at start."""

    def __init__(self, c: _Ctx, t0, z, k1=None):
        self.t0 = t0
        self.z0 = np.array(z[:c.nz], float)
        self.mode = c.s.contact
        self.k = [None] * 7
        self.k[0] = None if k1 is None else np.array(k1)
        self.h0, self.hd0, _ = c.gaps(self.z0)


def _seg_step(c: _Ctx, g: _Seg, tau, n, want_err=False):
    if g.k[0] is None:
        g.k[0] = c.flow(g.mode, c.nz, g.t0, g.z0)
    z0 = g.z0[:n]
    k1 = g.k[0][:n]
    if c.o.integrator == 0:
        k2 = c.flow(g.mode, n, g.t0 + 0.5 * tau, z0 + 0.5 * tau * k1)
        k3 = c.flow(g.mode, n, g.t0 + 0.5 * tau, z0 + 0.5 * tau * k2)
        k4 = c.flow(g.mode, n, g.t0 + tau, z0 + tau * k3)
        return z0 + tau / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), None
    kk = [k1]
    for st in range(1, 6):
        acc = sum(DP_A[st, j] * kk[j] for j in range(st))
        kk.append(c.flow(g.mode, n, g.t0 + DP_C[st] * tau, z0 + tau * acc))
    z1 = z0 + tau * sum(DP_B[j] * kk[j] for j in range(6))
    if not want_err:
        return z1, None
    kk.append(c.flow(g.mode, n, g.t0 + tau, z1))
    e = sum(DP_E[j] * kk[j][:NX] for j in range(7))
    sc = c.o.atol + c.o.rtol * np.maximum(np.abs(z0[:NX]), np.abs(z1[:NX]))
    err = math.sqrt(float(np.mean((tau * e / sc) ** 2)))
    g.k[6] = kk[6]
    return z1, err


def _project(c: _Ctx, gi, x):
    x = x.copy()
    for _ in range(3):
        h, hd, gh = c.gaps(x)
        n = gh[gi, :]
        x[:3] -= h[gi] * n / float(n @ n)
        if abs(h[gi]) < 1e-15:
            break
    h, hd, gh = c.gaps(x)
    n = gh[gi, :]
    x[3:6] -= hd[gi] * n / float(n @ n)
    return x


def _seg_state(c, g, tau, n):
    z = g.z0[:n].copy() if tau == 0.0 else _seg_step(c, g, tau, n)[0]
    if g.mode:
        z = _project(c, g.mode - 1, z)
    return z


def _gap_at(c, g, tau, gi):
    c.s.root_evals += 1
    x = _seg_state(c, g, tau, NX)
    h, hd, _ = c.gaps(x)
    return x, h[gi], hd[gi]


# ------------------------------------------------------------------ Hermite --
def _herm(y0, d0, y1, d1, T):
    m0, m1 = d0 * T, d1 * T
    return (y0, m0, 3.0 * (y1 - y0) - 2.0 * m0 - m1, 2.0 * (y0 - y1) + m0 + m1)


def _herm_val(H, s):
    a, b, c, d = H
    return a + s * (b + s * (c + s * d))


def _herm_crit(H):
    """Interior critical points (s, kind) in (0, 1), kind +1 minimum, -1 maximum, ascending."""
    _, b, c, d = H
    A, B, C = 3.0 * d, 2.0 * c, b
    roots = []
    if abs(A) < 1e-14 * (abs(B) + abs(C)):
        if B != 0.0:
            roots.append(-C / B)
    else:
        disc = B * B - 4.0 * A * C
        if disc >= 0.0:
            q = -0.5 * (B + math.copysign(math.sqrt(disc), B))
            if q != 0.0:
                roots += [q / A, C / q]
            else:
                roots += [0.0]
    out = [(r, 1 if 2.0 * c + 6.0 * d * r > 0.0 else -1) for r in roots if 0.0 < r < 1.0]
    return sorted(out)


# ------------------------------------------------------------- root finding --
def _root_gap(c, g, gi, a, fa, da, b, fb, guess, tol):
    if a < guess < b:
        tau = guess
    else:
        tau = a - fa / da if da < 0.0 else a + (b - a) * fa / (fa - fb)
    if not (a < tau < b):
        tau = a + (b - a) * fa / (fa - fb)
    if not (a < tau < b):
        tau = 0.5 * (a + b)
    side = 0
    x = None
    for _ in range(200):
        x, f, d = _gap_at(c, g, tau, gi)
        a, fa, b, fb, side = _illinois(tau, f, a, fa, b, fb, side)
        if f == 0.0 or b - a <= tol:
            break
        tn = tau - f / d if d != 0.0 else math.nan
        if math.isfinite(tn) and abs(tn - tau) <= 0.5 * tol:
            break
        if not (math.isfinite(tn) and a < tn < b):
            tn = a + (b - a) * fa / (fa - fb)
        if not (a < tn < b):
            tn = 0.5 * (a + b)
        tau = tn
    return tau, x


def _illinois(tau, f, a, fa, b, fb, side):
    """Shrink the bracket [a, b] (f(a) > 0 >= f(b)) to the new point tau with value f.

    Illinois variant of regula falsi: when the same end is kept twice, the other
    end's value is halved.  Returns (a, fa, b, fb, side).
    """
    if f > 0.0:
        if side == 1:
            fb *= 0.5
        return tau, f, b, fb, 1
    if side == -1:
        fa *= 0.5
    return a, fa, tau, f, -1


def _root_release(c, g, gi, a, fa, b, fb, tol):
    side = 0
    for _ in range(200):
        if b - a <= tol:
            break
        tau = a + (b - a) * fa / (fa - fb)
        if not (a < tau < b):
            tau = 0.5 * (a + b)
        c.s.root_evals += 1
        x = _seg_state(c, g, tau, NX)
        f = c.multiplier(gi, g.t0 + tau, x)
        a, fa, b, fb, side = _illinois(tau, f, a, fa, b, fb, side)
    c.s.root_evals += 1
    return b, _seg_state(c, g, b, NX)


# ------------------------------------------------------------------- events --
def _left_point(c, g, gi, H, te):
    """(tau, h, hdot, guess) of a point with h > 0, or None (mirror of left_point)."""
    a0, hd0 = c.gapacc(g.t0, g.z0)[gi], g.hd0[gi]
    if a0 < 0.0 and hd0 > 0.0 and hd0 / -a0 < te:
        tp = hd0 / -a0
        _, f, d = _gap_at(c, g, tp, gi)
        if f > 0.0:
            return tp, f, d, (2.0 * tp if 2.0 * tp < te else math.nan)
    for s, kind in _herm_crit(H):
        if kind < 0:
            _, f, d = _gap_at(c, g, s * te, gi)
            if f > 0.0:
                return s * te, f, d, math.nan
            break
    tau = 0.5 * te
    for _ in range(40):
        _, f, d = _gap_at(c, g, tau, gi)
        if f > 0.0:
            return tau, f, d, math.nan
        tau *= 0.5
    return None


def _gap_event(c, g, gi, te, h1, hd1):
    just = bool((c.s.just >> gi) & 1) or g.h0[gi] <= 0.0
    lo, ylo, dlo = 0.0, g.h0[gi], g.hd0[gi]
    hi, yhi, dhi = te, h1, hd1
    guess = math.nan
    H = _herm(ylo, dlo, yhi, dhi, hi - lo)
    if h1 < 0.0:
        if just:
            lp = _left_point(c, g, gi, H, te)
            if lp is None:
                return EVK_STUCK, 0.0, None
            lo, ylo, dlo, guess = lp
        tau, x = _root_gap(c, g, gi, lo, ylo, dlo, te, h1, guess, c.o.event_tol)
        return EVK_CROSS, tau, x
    crit = _herm_crit(H)
    if not any(kind > 0 for _, kind in crit):
        return EVK_NONE, 0.0, None
    if just:
        if not (dlo >= 0.0 or len(crit) == 2):
            return EVK_NONE, 0.0, None
        lp = _left_point(c, g, gi, H, te)
        if lp is None:
            return EVK_STUCK, 0.0, None
        lo, ylo, dlo, _ = lp
    a, fa, da = lo, ylo, dlo
    for _ in range(60):
        Hs = _herm(ylo, dlo, yhi, dhi, hi - lo)
        best, sb = math.inf, -1.0
        for s, kind in _herm_crit(Hs):
            if kind > 0:
                v = _herm_val(Hs, s)
                if v < best:
                    best, sb = v, s
        if sb < 0.0:
            return EVK_NONE, 0.0, None
        margin = 0.1 * abs(dhi - dlo) * (hi - lo) + 1e-15
        if best > margin:
            return EVK_NONE, 0.0, None
        tm = lo + sb * (hi - lo)
        _, f, d = _gap_at(c, g, tm, gi)
        if f < 0.0:
            tau, x = _root_gap(c, g, gi, a, fa, da, tm, f, math.nan, c.o.event_tol)
            return EVK_CROSS, tau, x
        if d < 0.0:
            lo, ylo, dlo = tm, f, d
            a, fa, da = tm, f, d
        else:
            hi, yhi, dhi = tm, f, d
        if hi - lo <= c.o.event_tol:
            return EVK_NONE, 0.0, None
    return EVK_NONE, 0.0, None


# ---------------------------------------------------------------- recording --
def _record(c, kind, gi, t, xm, xp):
    if c.n_ev.value >= c.ev_cap:
        return
    r = c.ev[c.n_ev.value]
    r[0], r[1], r[2] = t, kind, gi + 1
    r[3:6], r[6:9], r[9:12] = xm[:3], xm[3:6], xp[3:6]
    c.n_ev.value += 1


def _rest_tol(z):
    return 1e-12 * (1.0 + abs(z[3]) + abs(z[4]) + abs(z[5]))


def _run_reset(s):
    s.run_count = 0


def _run_update(c, gi, t, v):
    """Mirror of run_update (rattle detector): True when the run reaches max_rattle."""
    s = c.s
    dt = t - s.run_t
    if s.run_count > 0 and s.run_gap == gi and v < s.run_v and dt < s.run_dt:
        s.run_count += 1
    else:
        s.run_gap, s.run_count, dt = gi, 1, math.inf
    s.run_t, s.run_dt, s.run_v = t, dt, v
    return c.o.max_rattle > 0 and s.run_count >= c.o.max_rattle


def _stop(c, status, t, gi):
    c.s.status_t = t
    c.s.status_constraint = gi + 1
    return status


def _close_contact(c, t, z):
    gi = c.s.contact - 1
    _record(c, EV_CONTACT_END, gi, t, z, z)
    c.s.contact = 0
    c.s.just |= 1 << gi
    _run_reset(c.s)


def _start_contact(c, gi, t, z):
    z[:NX] = _project(c, gi, z[:NX])
    c.s.contact = gi + 1
    c.s.contact_t0 = t
    c.s.contact_phases += 1
    _record(c, EV_CONTACT_START, gi, t, z, z)
    _run_reset(c.s)


def _salt(c, name, xm, u, z):
    S = np.asarray(c.F[name](xm, u, c.p), float)
    phi = z[NX:NX + 36].reshape(6, 6, order="F")
    z[NX:NX + 36] = (S @ phi).ravel(order="F")


def _enter_contact(c, gi, t, z):
    """Mirror of enter_contact(): returns (status, z)."""
    if not c.o.persistent_contact or c.s.contact:
        return _stop(c, ACCUMULATION, t, gi), z
    z = z.copy()
    _, hd, _ = c.gaps(z)
    eps = _rest_tol(z)
    xm = z[:NX].copy()
    u = c.forcing(t)
    if c.nz > NX and abs(hd[gi]) > eps:
        _salt(c, f"mbx_stick{gi + 1}", xm, u, z)
    xp, _ = c.F[f"mbx_impact{gi + 1}"](xm, c.p_inel)
    z[:NX] = _np(xp)
    if hd[gi] < -eps:
        _record(c, EV_IMPACT, gi, t, xm, z)
        c.s.impacts += 1
    _start_contact(c, gi, t, z)
    return OK, z


def _newton_impact(c, gi, t, z):
    """Mirror of newton_impact(): returns (status, z)."""
    s = c.s
    z = z.copy()
    xm = z[:NX].copy()
    u = c.forcing(t)
    _, hd, _ = c.gaps(xm)
    v = -hd[gi]
    xp = _np(c.F[f"mbx_impact{gi + 1}"](xm, c.p)[0])
    _, hdp, _ = c.gaps(xp)
    enter = False
    if abs(hdp[gi]) <= _rest_tol(xp):
        enter = c.gapacc(t, xp)[gi] < 0.0 and bool(c.o.persistent_contact) and not s.contact
    if c.nz > NX:
        _salt(c, f"mbx_stick{gi + 1}" if enter else f"mbx_salt{gi + 1}", xm, u, z)
    z[:NX] = xp
    _record(c, EV_IMPACT, gi, t, xm, z)
    s.impacts += 1
    if enter:
        _start_contact(c, gi, t, z)
    elif _run_update(c, gi, t, v):
        s.status_reason = 1
        return _stop(c, ACCUMULATION, t, gi), z
    return OK, z


def _touch_tol(c, hd):
    return max(1e-13, 4.0 * c.o.event_tol * abs(hd))


def _resolve(c, t, z, primary, stuck, released):
    """Mirror of resolve(): returns (status, z)."""
    s, o = c.s, c.o
    for _ in range(3 * o.max_events_per_step + 3):
        h, hd, _ = c.gaps(z)
        acted = False
        if s.contact:
            gi = s.contact - 1
            if abs(hd[gi]) > o.v_stick:
                _close_contact(c, t, z)
                continue
        eps = _rest_tol(z)
        for j in range(3):
            if j == s.contact - 1:
                continue
            if j == released and hd[j] >= -eps:
                continue
            touching = j == primary or j == stuck or h[j] <= _touch_tol(c, hd[j])
            if not touching:
                continue
            if hd[j] > eps and j != stuck:
                continue
            resting = hd[j] >= -eps
            wants_contact = False
            if j == stuck or resting or -hd[j] < o.v_stick:
                wants_contact = c.gapacc(t, z)[j] < 0.0
                if j == stuck and not wants_contact:
                    return _stop(c, ACCUMULATION, t, j), z
                if resting and not wants_contact:
                    continue
            s.chain += 1
            if s.chain > o.max_events_per_step:
                return _stop(c, MAX_EVENTS, t, j), z
            st, z = (_enter_contact if wants_contact else _newton_impact)(c, j, t, z)
            if st:
                return st, z
            primary = stuck = -1
            acted = True
            break
        if not acted:
            s.just = 0
            for j in range(3):
                if j != s.contact - 1 and h[j] <= _touch_tol(c, hd[j]):
                    s.just |= 1 << j
            return OK, z
    return _stop(c, MAX_EVENTS, t, primary), z


# ------------------------------------------------------------------- driver --
def _sample(c, g, tau):
    x = _seg_state(c, g, tau, NX)
    h, _, _ = c.gaps(x)
    c.s.min_gap = min(c.s.min_gap, float(h.min()))
    return x


def _write_samples(c, g, t_lim, z_end, t_out, x_out, n_done):
    while n_done.value < len(t_out) and t_out[n_done.value] <= t_lim:
        ts = t_out[n_done.value]
        x_out[n_done.value] = z_end[:NX] if ts >= t_lim else _sample(c, g, ts - g.t0)
        n_done.value += 1


def integrate(p, o, s, t1, t_out, x_out, n_done, ev, ev_cap, n_ev) -> int:
    """Mirror of mbx_integrate (same arguments; n_done, n_ev are ctypes ints)."""
    c = _Ctx(p, o, s, ev, ev_cap, n_ev)
    zs = np.ctypeslib.as_array(s.z)
    need = 3 * o.max_events_per_step + 8
    z = zs[:c.nz].copy()

    def save(zz):
        zs[:c.nz] = zz

    if not np.all(np.isfinite(z)):
        return _stop(c, NONFINITE, s.t, -1)
    h, hd, _ = c.gaps(z)
    for i in range(3):
        if i != s.contact - 1 and h[i] < -o.gap_tol:
            return _stop(c, BAD_INPUT, s.t, i)
        s.min_gap = min(s.min_gap, float(h[i]))
    if ev_cap - n_ev.value < need:
        return BUFFER_FULL
    s.chain = 0
    s.status_reason = 0
    st, z = _resolve(c, s.t, z, -1, -1, -1)
    save(z)
    if st:
        return st
    while n_done.value < len(t_out) and t_out[n_done.value] <= s.t:
        x_out[n_done.value] = z[:NX]
        n_done.value += 1

    anchor = s.t
    k = 0
    fsal_k = None
    while s.t < t1:
        if ev_cap - n_ev.value < need:
            return BUFFER_FULL
        if o.integrator == 0:
            te = anchor + (k + 1) * o.h
            if te > t1 - 1e-6 * o.h:
                te = t1
            s.chain = 0
        else:
            hh = min(s.h_next if s.h_next > 0.0 else o.h, o.hmax)
            te = s.t + hh
            if te > t1 - 1e-9 * hh:
                te = t1
            if s.t >= s.window_end:
                s.chain = 0
                s.window_end = s.t + hh
        g = _Seg(c, s.t, z, fsal_k)
        fsal_k = None
        seg_events = 0
        while True:
            tau = te - g.t0
            if o.integrator == 0:
                z1, _ = _seg_step(c, g, tau, c.nz)
            else:
                while True:
                    z1, err = _seg_step(c, g, tau, c.nz, want_err=True)
                    if not math.isfinite(err):
                        return _stop(c, NONFINITE, g.t0, -1)
                    fac = 0.9 * err ** -0.2 if err > 0.0 else 5.0
                    if err <= 1.0:
                        s.h_next = tau * min(5.0, max(0.2, fac))
                        break
                    s.rejected += 1
                    tau *= max(0.2, fac)
                    te = g.t0 + tau
            if g.mode:
                z1 = z1.copy()
                z1[:NX] = _project(c, g.mode - 1, z1[:NX])
            if not np.all(np.isfinite(z1)):
                return _stop(c, NONFINITE, g.t0, -1)
            s.segments += 1

            h1, hd1, _ = c.gaps(z1)
            kind, gi_ev, tau_ev, x_ev = EVK_NONE, -1, math.inf, None
            for i in range(3):
                if i == g.mode - 1:
                    continue
                kd, tv, xb = _gap_event(c, g, i, tau, h1[i], hd1[i])
                if kd == EVK_STUCK:
                    kind, gi_ev, tau_ev = EVK_STUCK, i, 0.0
                    break
                if kd == EVK_CROSS and tv < tau_ev:
                    kind, gi_ev, tau_ev, x_ev = kd, i, tv, xb
            if g.mode and kind != EVK_STUCK:
                gi = g.mode - 1
                l0 = c.multiplier(gi, g.t0, g.z0)
                l1 = c.multiplier(gi, g.t0 + tau, z1)
                if l1 < 0.0:
                    if l0 > 0.0:
                        tv, xb = _root_release(c, g, gi, 0.0, l0, tau, l1, o.event_tol)
                    else:
                        tv, xb = 0.0, g.z0[:NX].copy()
                    if tv < tau_ev:
                        kind, gi_ev, tau_ev, x_ev = EVK_RELEASE, gi, tv, xb

            if kind == EVK_NONE:
                s.min_gap = min(s.min_gap, float(h1.min()))
                _write_samples(c, g, te, z1, t_out, x_out, n_done)
                s.t = te
                z = z1
                save(z)
                s.just = 0
                if g.mode == 0:
                    for i in range(3):
                        if h1[i] <= 0.0:
                            s.just |= 1 << i
                fsal_k = g.k[6] if (o.integrator == 1 and g.mode == 0) else None
                break

            t_ev = g.t0 + tau_ev
            seg_events += 1
            if seg_events > 3 * o.max_events_per_step + 3:
                return _stop(c, MAX_EVENTS, t_ev, gi_ev)
            if kind == EVK_STUCK:
                z_ev = g.z0.copy()
            else:
                z_ev = _seg_state(c, g, tau_ev, c.nz) if c.nz > NX else np.zeros(NX)
                z_ev[:NX] = x_ev
            _write_samples(c, g, t_ev, z_ev, t_out, x_out, n_done)
            if kind == EVK_RELEASE:
                s.chain += 1
                if s.chain > o.max_events_per_step:
                    return _stop(c, MAX_EVENTS, t_ev, gi_ev)
                _close_contact(c, t_ev, z_ev)
                st, z_ev = _resolve(c, t_ev, z_ev, -1, -1, gi_ev)
                s.just |= 1 << gi_ev
            else:
                st, z_ev = _resolve(c, t_ev, z_ev, gi_ev if kind == EVK_CROSS else -1,
                                    gi_ev if kind == EVK_STUCK else -1, -1)
            s.t = t_ev
            z = z_ev
            save(z)
            if st:
                return st
            if not np.all(np.isfinite(z)):
                return _stop(c, NONFINITE, t_ev, -1)
            h, _, _ = c.gaps(z)
            s.min_gap = min(s.min_gap, float(h.min()))
            if o.integrator == 1:
                break
            if te - s.t <= 1e-12 * o.h:
                s.t = te
                break
            g = _Seg(c, s.t, z)
        s.steps += 1
        k += 1
    return OK
