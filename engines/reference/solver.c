/*
 * mbxval reference engine: the hand-written driver of the compiled route.
 *
 * This file is appended to the CasADi-generated functions (see
 * reference/driver/compiled.py, which also defines MBX_SZ_W, MBX_SZ_IW,
 * MBX_NP, MBX_E_INDEX, MBX_ABI and the return codes: the run statuses
 * MBX_<name> = code of every member of mbxval.reference.results.Status
 * (MBX_SUCCESS, MBX_IMPACT_ACCUMULATION, MBX_NONFINITE, MBX_MAX_EVENTS, ...)
 * and the driver's own codes of compiled.DriverCode (MBX_BUFFER_FULL,
 * MBX_BAD_INPUT, MBX_PAUSED)) and compiled into one shared library.  It does
 * the whole inner loop of the impacting triple pendulum in non-dimensional
 * time: integration (fixed-step RK4 or adaptive Dormand-Prince 5(4)), event
 * detection on the gaps h_i (Eq. 36), the impact map (Eq. 20-23) on an active
 * set of points, persistent contact of any set of points, sampling on a
 * requested grid (with the contact forces), and optionally the 6x6 variational
 * matrix Phi with Muller's saltation rule (Eq. 32-35) and the integral of the
 * divergence tr(df/dx).  Its independent check is reference/driver/oracle.py
 * (scipy's DOP853 with terminal events; nothing of this algorithm is shared).
 *
 * Vocabulary.  A *step* is one RK4 grid step [t_k, t_k + h] (the grid is
 * anchored at the start time of each call) or one accepted Dormand-Prince
 * step.  A step is made of *segments*: a segment starts at the step start or
 * at an event and ends at the step end or at the next event.  Every state the
 * driver reports (samples, events) is a *partial step* of the integrator from
 * the segment start (x_s, t_s): RK4 (or DOPRI5) with step tau = t - t_s, so
 * events and samples lie on the integrator's own trajectory and are exact to
 * its order.  Subsets of the three constraints are bitmasks (bit i:
 * constraint i + 1); the *held set* H (s->contact) is the mode of a segment:
 * the constraints of H are held at zero (mbx_hold{H}, 0 = free flight).
 *
 * Events (per segment [0, tau] relative to its start):
 *   - crossing of a free gap i from h_i > 0 to h_i < 0 at the segment end; or
 *     a penetrating dip inside the segment, found from the cubic Hermite of h_i
 *     built on (h, hdot) at both ends and refined by partial steps
 *     (grazing).  The crossing time is located by a bracketed, safeguarded
 *     Newton iteration on tau -> h_i(partial step(tau)) (derivative hdot_i)
 *     to |dtau| <= event_tol.  If several gaps cross, the earliest is taken.
 *   - a gap that had an event at the segment start (flag `just`, h ~ 0 with
 *     a non-negative rate) is never re-fired at tau = 0: its bracket starts at
 *     a point verified to have h_i > 0 (the apex of its rebound parabola,
 *     else the Hermite maximum, else halving); if there is none the rebound
 *     is unresolvable and the gap is "stuck" (contact, or MBX_IMPACT_ACCUMULATION).
 *   - release: a multiplier Lambda_k of H changes sign (Illinois root
 *     finding, to event_tol; the earliest of the held constraints).
 *
 * The contact rule at an event instant (impacts on an active set of points,
 * the held set, releases, contact records, the saltation of the instant) is
 * in contact.c, which compiled.py appends after this file.
 *
 * Rattle guard: a run of max_rattle consecutive single-point impacts on one
 * gap (no other event between), each with a smaller |hdot-| and a shorter
 * interval than the one before, stops the run with MBX_IMPACT_ACCUMULATION
 * (status_reason 1).  More than max_events_per_step events in one RK4 step
 * (DOPRI5: in a window of one step length) stop the run with MBX_MAX_EVENTS.
 * A non-finite state stops it with MBX_NONFINITE.
 *
 * Pausing and resuming.  mbx_integrate returns MBX_BUFFER_FULL (the event
 * buffer needs draining) or MBX_PAUSED (pause_evals right-hand-side
 * evaluations done in this call, so that the caller can check its wall clock)
 * at a step boundary, with s->resume set: the next call with the same t1
 * continues exactly where this one stopped (same RK4 grid, DOPRI5 step
 * proposal and FSAL stage, event window), so the result does not depend on
 * the pauses.  A call with s->resume = 0 starts a new span: touching gaps
 * are resolved at its start and the RK4 grid is anchored there.
 *
 * The generated functions take sin and cos of the three angles as inputs
 * (compiled.py rewrites them); trig3() computes the six values together.
 *
 * Variational part (Phi, 6x6 column-major, and q = integral of tr A): RK4 /
 * DOPRI5 on z = (x, Phi, q) with dPhi/dt = A Phi, dq/dt = tr A (the error
 * control of DOPRI5 uses x only; A from mbx_jac, in a held phase the
 * full-space Jacobian of the constrained field mbx_hjac{H}; the product in C;
 * Phi is not projected).  At an event instant with impacts Phi <- S Phi, the
 * saltation matrix of the instant (contact.c).
 */
#include <math.h>
#include <string.h>


#define NX 6
#define NZ 43 /* x (6), Phi (36, column-major), q (1) */
#define EV_SIZE 13

/* event records: t, kind, constraint, psi (3), dpsi- (3), dpsi+ (3), force (Lambda of the
   constraint, for EV_CONTACT_START / EV_CONTACT_END / EV_FORCE) */
enum { EV_IMPACT = 0, EV_CONTACT_START = 1, EV_CONTACT_END = 2, EV_FORCE = 3 };
/* status_reason with MBX_IMPACT_ACCUMULATION / MBX_ENGINE_FAILURE */
enum { WHY_NONE = 0, WHY_RATTLE = 1, WHY_NO_CONTACT = 2, WHY_STUCK = 3, WHY_NO_ACTIVE_SET = 4 };

typedef struct {
  int integrator;          /* 0: RK4 fixed step h; 1: DOPRI5 adaptive */
  int variational;         /* propagate Phi and q */
  int persistent_contact;  /* rattling rule allowed (else MBX_IMPACT_ACCUMULATION) */
  int max_events_per_step; /* events in a chain of event-ended segments */
  double h;                /* RK4 step; DOPRI5 first trial step */
  double hmax;             /* DOPRI5 largest step */
  double rtol, atol;       /* DOPRI5 tolerances */
  double event_tol;        /* precision of event times */
  double v_stick;          /* rattling threshold on |hdot-| */
  double gap_tol;          /* h_i < -gap_tol at a call start is an error */
  long long max_rattle;    /* consecutive shrinking impacts on one gap before MBX_IMPACT_ACCUMULATION */
  long long pause_evals;   /* return MBX_PAUSED after this many rhs evaluations in a call (0: never) */
} mbx_options;

typedef struct {
  double t;
  double z[NZ];
  double h_next;     /* DOPRI5 proposed step */
  double min_gap;    /* smallest gap seen at segment ends and samples */
  double status_t;   /* time of the condition that stopped the run */
  double window_end; /* DOPRI5: end of the current window for the event cap */
  long long steps, segments, rejected, rhs_evals, impacts, contact_phases, root_evals;
  long long simultaneous; /* impacts with more than one approaching point in the active set */
  int contact;       /* the held set H: bit i set = constraint i + 1 held at zero */
  int held_max;      /* largest number of constraints held at once since the caller reset it */
  int entered;       /* held constraints whose entry (an impact on their row with e = 0, Phi on)
                        collapsed two directions of Phi */
  int collapsed_max; /* largest number of those held at once since the caller reset it */
  int just;          /* bit i: gap i had an event at the current segment start */
  int status_constraint;
  int chain;         /* events in the current step (RK4) / window of one step (DOPRI5) */
  int status_reason; /* WHY_* with MBX_IMPACT_ACCUMULATION / MBX_ENGINE_FAILURE */
  int run_gap;       /* rattle detector: gap of the current run of impacts (-1: none) */
  long long run_count;        /* impacts in the run, each with a shorter interval and rate */
  double run_t, run_dt, run_v; /* last impact time, interval before it, its |hdot-| */
  int resume;        /* set on MBX_BUFFER_FULL / MBX_PAUSED: the next call continues the span */
  int fsal;          /* DOPRI5: k_fsal holds f at the current state (first stage of the next step) */
  long long grid_k;  /* RK4: steps done on the grid anchored at `anchor` */
  double anchor;     /* RK4: start of the current span's grid */
  double k_fsal[NZ];
} mbx_state;

int mbx_abi(void) { return MBX_ABI; }

/* libm's fmax/fmin are calls (NaN rules); the driver never compares NaNs here */
static inline double dmax(double a, double b) { return a > b ? a : b; }
static inline double dmin(double a, double b) { return a < b ? a : b; }

/* ------------------------------------------------------------ tableau -- */
static const double DP_C[7] = {0.0, 1.0 / 5, 3.0 / 10, 4.0 / 5, 8.0 / 9, 1.0, 1.0};
static const double DP_A[7][7] = {
    {0, 0, 0, 0, 0, 0, 0},
    {1.0 / 5, 0, 0, 0, 0, 0, 0},
    {3.0 / 40, 9.0 / 40, 0, 0, 0, 0, 0},
    {44.0 / 45, -56.0 / 15, 32.0 / 9, 0, 0, 0, 0},
    {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729, 0, 0, 0},
    {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656, 0, 0},
    {35.0 / 384, 0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84, 0}};
static const double DP_B[7] = {35.0 / 384, 0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784,
                               11.0 / 84, 0};
/* error weights: 4th-order minus 5th-order weights (scipy's sign convention) */
static const double DP_E[7] = {-71.0 / 57600, 0, 71.0 / 16695, -71.0 / 1920, 17253.0 / 339200,
                               -22.0 / 525, 1.0 / 40};

void mbx_dopri_tableau(double *A, double *B, double *C, double *E) {
  for (int i = 0; i < 7; i++) {
    for (int j = 0; j < 7; j++) A[7 * i + j] = DP_A[i][j];
    B[i] = DP_B[i]; C[i] = DP_C[i]; E[i] = DP_E[i];
  }
}

/* ------------------------------------------------- generated functions -- */
typedef int (*mbx_fn)(const double **, double **, long long *, double *, int);
/* by held set / active set (bitmask); index 0 of HOLD, HJAC, NEWTON, NEWJAC is never used */
static const mbx_fn HOLD_FN[8] = {0, mbx_hold1, mbx_hold2, mbx_hold3, mbx_hold4, mbx_hold5,
                                  mbx_hold6, mbx_hold7};
static const mbx_fn HJAC_FN[8] = {0, mbx_hjac1, mbx_hjac2, mbx_hjac3, mbx_hjac4, mbx_hjac5,
                                  mbx_hjac6, mbx_hjac7};
static const mbx_fn LCP_FN[8] = {mbx_lcp0, mbx_lcp1, mbx_lcp2, mbx_lcp3, mbx_lcp4, mbx_lcp5,
                                 mbx_lcp6, mbx_lcp7};
static const mbx_fn NEWTON_FN[8] = {0, mbx_newton1, mbx_newton2, mbx_newton3, mbx_newton4,
                                    mbx_newton5, mbx_newton6, mbx_newton7};
static const mbx_fn NEWJAC_FN[8] = {0, mbx_newjac1, mbx_newjac2, mbx_newjac3, mbx_newjac4,
                                    mbx_newjac5, mbx_newjac6, mbx_newjac7};

static inline int popcount3(int m) { return (m & 1) + ((m >> 1) & 1) + ((m >> 2) & 1); }
static inline int has(int m, int i) { return (m >> i) & 1; }

/* sin and cos of the three angles x[0..2] (the generated functions take them
 * as inputs): Cody-Waite reduction by pi/2 (three 30-bit parts, exact for
 * |k| < 2^22) and Taylor polynomials on |r| <= pi/4 (truncation < 1e-19),
 * about 1 ulp; a loop over the three angles that the compiler vectorises.
 * Angles beyond 1e6 rad go to libm. */
static inline void trig3(const double *x, double *sc) {
  if (!(fabs(x[0]) < 1e6 && fabs(x[1]) < 1e6 && fabs(x[2]) < 1e6)) {
    for (int j = 0; j < 3; j++) { sc[j] = sin(x[j]); sc[3 + j] = cos(x[j]); }
    return;
  }
  const double shift = 0x1.8p52; /* round to nearest by adding and removing 1.5 * 2^52 */
  for (int j = 0; j < 3; j++) {
    double k = (x[j] * 0x1.45f306dc9c883p-1 + shift) - shift;      /* x 2/pi */
    double r = ((x[j] - k * 0x1.921fb54000000p+0) - k * 0x1.10b4611800000p-30)
               - k * 0x1.313198a2e0370p-61;                        /* x - k pi/2 */
    double r2 = r * r;
    double ps = 1.0 / 355687428096000.0;
    ps = ps * -r2 + 1.0 / 1307674368000.0;
    ps = ps * -r2 + 1.0 / 6227020800.0;
    ps = ps * -r2 + 1.0 / 39916800.0;
    ps = ps * -r2 + 1.0 / 362880.0;
    ps = ps * -r2 + 1.0 / 5040.0;
    ps = ps * -r2 + 1.0 / 120.0;
    ps = ps * -r2 + 1.0 / 6.0;
    double sr = r - r * r2 * ps;                                     /* sin r */
    double pc = 1.0 / 6402373705728000.0;
    pc = pc * -r2 + 1.0 / 20922789888000.0;
    pc = pc * -r2 + 1.0 / 87178291200.0;
    pc = pc * -r2 + 1.0 / 479001600.0;
    pc = pc * -r2 + 1.0 / 3628800.0;
    pc = pc * -r2 + 1.0 / 40320.0;
    pc = pc * -r2 + 1.0 / 720.0;
    pc = pc * -r2 + 1.0 / 24.0;
    pc = pc * -r2 + 0.5;
    double cr = 1.0 - r2 * pc;                                       /* cos r */
    long q = (long)k & 3;
    double s = (q & 1) ? cr : sr, co = (q & 1) ? sr : cr;
    sc[j] = (q >= 2) ? -s : s;                  /* sin: +sr, +cr, -sr, -cr */
    sc[3 + j] = (q == 1 || q == 2) ? -co : co;  /* cos: +cr, -sr, -cr, +sr */
  }
}

#define CALL(fn, ...)                                   \
  do {                                                  \
    const double *arg_[] = {__VA_ARGS__};               \
    long long iw_[MBX_SZ_IW];                           \
    double w_[MBX_SZ_W];                                \
    fn(arg_, res_, iw_, w_, 0);                         \
  } while (0)

/* a generated function of x (first argument) that also takes sin/cos of its angles */
#define CALLT(fn, ...)                                  \
  do {                                                  \
    const double *targ_[] = {__VA_ARGS__};              \
    double sc_[6];                                      \
    trig3(targ_[0], sc_);                               \
    const double *arg_[8];                              \
    int na_ = (int)(sizeof(targ_) / sizeof(targ_[0]));  \
    for (int i_ = 0; i_ < na_; i_++) arg_[i_] = targ_[i_]; \
    arg_[na_] = sc_; arg_[na_ + 1] = sc_ + 3;           \
    long long iw_[MBX_SZ_IW];                           \
    double w_[MBX_SZ_W];                                \
    fn(arg_, res_, iw_, w_, 0);                         \
  } while (0)

typedef struct {
  const double *p;
  double q1, omega1;     /* forcing u(t) = q1 cos(omega1 t), Eq. 8 */
  double ft[3], fu[3];   /* small cache of u at recent stage times */
  int fi;
  const mbx_options *o;
  mbx_state *s;
  int nz; /* 6 or NZ */
  double *ev; int ev_cap; int *n_ev;
  double *f_out;         /* forces at the samples (n_out x 3; NAN where not held), or NULL */
} ctx_t;

static void ctx_init(ctx_t *c, const double *p) {
  c->p = p;
  c->q1 = p[MBX_Q_INDEX]; c->omega1 = p[MBX_W_INDEX];
  c->ft[0] = c->ft[1] = c->ft[2] = NAN; c->fi = 0;
  c->f_out = 0;
}

/* the forcing torque u(t) = q1 cos(omega1 t) (Eq. 8) */
static inline double forcing(ctx_t *c, double t) {
  if (t == c->ft[0]) return c->fu[0];
  if (t == c->ft[1]) return c->fu[1];
  if (t == c->ft[2]) return c->fu[2];
  double u = c->q1 * cos(c->omega1 * t);
  c->ft[c->fi] = t; c->fu[c->fi] = u; c->fi = (c->fi + 1) % 3;
  return u;
}


/* dz/dt of the held set `mode` (0: free flight) for the first n components */
static inline void flow(ctx_t *c, int mode, int n, double t, const double *z, double *dz) {
  double u = forcing(c, t);
  c->s->rhs_evals++;
  if (n == NX) {
    double *res_[2] = {dz, 0};
    if (mode == 0) CALLT(mbx_rhs, z, &u, c->p);
    else CALLT(HOLD_FN[mode], z, &u, c->p);
  } else {
    /* A = [[0, I], [L]] with L (3 x 6, column-major) from the generated Jacobian:
       A Phi = [rows 3-5 of Phi; L Phi] */
    double L[18];
    double *res_[3] = {dz, L, dz + NX + 36};
    if (mode == 0) CALLT(mbx_jac, z, &u, c->p);
    else CALLT(HJAC_FN[mode], z, &u, c->p);
    const double *Phi = z + NX;
    double *out = dz + NX;
    for (int col = 0; col < 6; col++) {
      const double *pc = Phi + 6 * col;
      double *oc = out + 6 * col;
      oc[0] = pc[3]; oc[1] = pc[4]; oc[2] = pc[5];
      for (int r = 0; r < 3; r++) {
        double acc = 0.0;
        for (int k = 0; k < 6; k++) acc += L[3 * k + r] * pc[k];
        oc[3 + r] = acc;
      }
    }
  }
}

static inline void gaps(ctx_t *c, const double *x, double *h, double *hd, double *gh) {
  double *res_[3] = {h, hd, gh};
  CALLT(mbx_gaps, x, c->p);
}

/* multipliers Lambda (3,; zero outside `mode`) and gap accelerations hddot (3,) with `mode` held */
static void multipliers(ctx_t *c, int mode, double t, const double *x, double *lam, double *hdd) {
  double u = forcing(c, t);
  double *res_[2] = {lam, hdd};
  c->s->rhs_evals++;
  CALLT(LCP_FN[mode], x, &u, c->p);
}

static double multiplier(ctx_t *c, int mode, int gi, double t, const double *x) {
  double lam[3], hdd[3];
  multipliers(c, mode, t, x, lam, hdd);
  return lam[gi];
}

static int finite_n(const double *z, int n) {
  for (int i = 0; i < n; i++) if (!isfinite(z[i])) return 0;
  return 1;
}

/* ------------------------------------------------------------ segments -- */
typedef struct {
  double t0;
  double z0[NZ];
  double k[7][NZ];  /* k[0] = f(z0) cached; DOPRI5 stages */
  int have_k1;
  int mode;
  double h0[3], hd0[3]; /* gaps at the segment start */
} seg_t;

static void seg_start(ctx_t *c, seg_t *g, double t0, const double *z, const double *k1) {
  double gh[9];
  g->t0 = t0;
  memcpy(g->z0, z, sizeof(double) * c->nz);
  g->mode = c->s->contact;
  if (k1) { memcpy(g->k[0], k1, sizeof(double) * c->nz); g->have_k1 = 1; }
  else g->have_k1 = 0;
  gaps(c, z, g->h0, g->hd0, gh);
}

/* Partial step of size tau from the segment start, first n components into z1.
 * With err != NULL (DOPRI5 trial steps) also the scaled error norm and the
 * FSAL stage k[6] = f(z1). */
static void seg_step(ctx_t *c, seg_t *g, double tau, int n, double *z1, double *err) {
  double zt[NZ];
  int i, j, st;
  if (!g->have_k1) { flow(c, g->mode, c->nz, g->t0, g->z0, g->k[0]); g->have_k1 = 1; }
  if (c->o->integrator == 0) {
    double k2[NZ], k3[NZ], k4[NZ];
    const double *k1 = g->k[0];
    for (i = 0; i < n; i++) zt[i] = g->z0[i] + 0.5 * tau * k1[i];
    flow(c, g->mode, n, g->t0 + 0.5 * tau, zt, k2);
    for (i = 0; i < n; i++) zt[i] = g->z0[i] + 0.5 * tau * k2[i];
    flow(c, g->mode, n, g->t0 + 0.5 * tau, zt, k3);
    for (i = 0; i < n; i++) zt[i] = g->z0[i] + tau * k3[i];
    flow(c, g->mode, n, g->t0 + tau, zt, k4);
    for (i = 0; i < n; i++)
      z1[i] = g->z0[i] + tau / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    return;
  }
  double kk[7][NZ];
  memcpy(kk[0], g->k[0], sizeof(double) * n);
  for (st = 1; st < 6; st++) {
    for (i = 0; i < n; i++) {
      double acc = 0.0;
      for (j = 0; j < st; j++) acc += DP_A[st][j] * kk[j][i];
      zt[i] = g->z0[i] + tau * acc;
    }
    flow(c, g->mode, n, g->t0 + DP_C[st] * tau, zt, kk[st]);
  }
  for (i = 0; i < n; i++) {
    double acc = 0.0;
    for (j = 0; j < 6; j++) acc += DP_B[j] * kk[j][i];
    z1[i] = g->z0[i] + tau * acc;
  }
  if (err) {
    const mbx_options *o = c->o;
    flow(c, g->mode, n, g->t0 + tau, z1, kk[6]);
    double sum = 0.0;
    for (i = 0; i < NX; i++) {
      double e = 0.0;
      for (j = 0; j < 7; j++) e += DP_E[j] * kk[j][i];
      double sc = o->atol + o->rtol * dmax(fabs(g->z0[i]), fabs(z1[i]));
      double r = tau * e / sc;
      sum += r * r;
    }
    *err = sqrt(sum / NX);
    for (st = 0; st < 7; st++) memcpy(g->k[st], kk[st], sizeof(double) * n);
  }
}

/* Solve A y = b in place (b <- y) for a symmetric positive definite A (n x n, n <= 3,
   row-major with leading dimension 3) by Cholesky. */
static void spd_solve(int n, const double *A, double *b) {
  double L[9] = {0};
  for (int i = 0; i < n; i++)
    for (int j = 0; j <= i; j++) {
      double s = A[3 * i + j];
      for (int k = 0; k < j; k++) s -= L[3 * i + k] * L[3 * j + k];
      if (i == j) L[3 * i + i] = sqrt(s > 0.0 ? s : 1e-300);
      else L[3 * i + j] = s / L[3 * j + j];
    }
  for (int i = 0; i < n; i++) {
    double s = b[i];
    for (int k = 0; k < i; k++) s -= L[3 * i + k] * b[k];
    b[i] = s / L[3 * i + i];
  }
  for (int i = n - 1; i >= 0; i--) {
    double s = b[i];
    for (int k = i + 1; k < n; k++) s -= L[3 * k + i] * b[k];
    b[i] = s / L[3 * i + i];
  }
}

/* d = J^T (J J^T)^-1 r: the smallest correction (3,) with J d = r, J the rows `rows` (k of them)
   of the column-major 3x3 gradient gh */
static void min_norm(const double *gh, const int *rows, int k, const double *r, double *d) {
  double A[9], y[3];
  for (int a = 0; a < k; a++) {
    for (int b = 0; b < k; b++) {
      double s = 0.0;
      for (int j = 0; j < 3; j++) s += gh[3 * j + rows[a]] * gh[3 * j + rows[b]];
      A[3 * a + b] = s;
    }
    y[a] = r[a];
  }
  spd_solve(k, A, y);
  for (int j = 0; j < 3; j++) {
    double s = 0.0;
    for (int a = 0; a < k; a++) s += gh[3 * j + rows[a]] * y[a];
    d[j] = s;
  }
}

/* Projection onto the held manifolds h_i = 0, hdot_i = 0 (i in mask): Gauss-Newton with the
   smallest (Euclidean) corrections along the rows grad h_i, then the rates. */
static void project(ctx_t *c, int mask, double *x) {
  double h[3], hd[3], gh[9], r[3], d[3];
  int rows[3], k = 0, it, a, j;
  for (j = 0; j < 3; j++) if (has(mask, j)) rows[k++] = j;
  if (!k) return;
  for (it = 0; it < 3; it++) {
    gaps(c, x, h, hd, gh);
    double worst = 0.0;
    for (a = 0; a < k; a++) { r[a] = h[rows[a]]; worst = dmax(worst, fabs(r[a])); }
    min_norm(gh, rows, k, r, d);
    for (j = 0; j < 3; j++) x[j] -= d[j];
    if (worst < 1e-15) break;
  }
  gaps(c, x, h, hd, gh);
  for (a = 0; a < k; a++) r[a] = hd[rows[a]];
  min_norm(gh, rows, k, r, d);
  for (j = 0; j < 3; j++) x[3 + j] -= d[j];
}

/* state (first n comps) at tau in the segment, projected onto the held manifolds */
static void seg_state(ctx_t *c, seg_t *g, double tau, int n, double *z) {
  if (tau == 0.0) memcpy(z, g->z0, sizeof(double) * n);
  else seg_step(c, g, tau, n, z, 0);
  if (g->mode) project(c, g->mode, z);
}

/* gap gi and its rate at tau */
static void gap_at(ctx_t *c, seg_t *g, double tau, int gi, double *x, double *hv, double *dv) {
  double h[3], hd[3], gh[9];
  c->s->root_evals++;
  seg_state(c, g, tau, NX, x);
  gaps(c, x, h, hd, gh);
  *hv = h[gi]; *dv = hd[gi];
}

/* ------------------------------------------------------------- Hermite -- */
/* Cubic Hermite on [0, T] through (0, y0, d0), (T, y1, d1); coefficients in s = tau/T. */
typedef struct { double a, b, c, d, T; } herm_t;

static herm_t herm(double y0, double d0, double y1, double d1, double T) {
  herm_t H;
  double m0 = d0 * T, m1 = d1 * T;
  H.a = y0; H.b = m0; H.c = 3.0 * (y1 - y0) - 2.0 * m0 - m1; H.d = 2.0 * (y0 - y1) + m0 + m1;
  H.T = T;
  return H;
}
static double herm_val(const herm_t *H, double s) { return H->a + s * (H->b + s * (H->c + s * H->d)); }

/* interior critical points in (0, 1); kind +1 minimum, -1 maximum; returns count */
static int herm_crit(const herm_t *H, double *s, int *kind) {
  double A = 3.0 * H->d, B = 2.0 * H->c, C = H->b, r[2];
  int nr = 0, k = 0;
  if (fabs(A) < 1e-14 * (fabs(B) + fabs(C))) {
    if (B != 0.0) r[nr++] = -C / B;
  } else {
    double disc = B * B - 4.0 * A * C;
    if (disc >= 0.0) {
      double q = -0.5 * (B + copysign(sqrt(disc), B));
      if (q != 0.0) r[nr++] = q / A;
      if (q != 0.0) r[nr++] = C / q; else r[nr++] = 0.0;
    }
  }
  for (int i = 0; i < nr; i++) {
    if (r[i] > 0.0 && r[i] < 1.0) {
      double curv = 2.0 * H->c + 6.0 * H->d * r[i];
      s[k] = r[i]; kind[k] = curv > 0.0 ? 1 : -1; k++;
    }
  }
  if (k == 2 && s[0] > s[1]) { double ts = s[0]; s[0] = s[1]; s[1] = ts; int tk = kind[0]; kind[0] = kind[1]; kind[1] = tk; }
  return k;
}

/* ------------------------------------------------------- root finding -- */
/* tau in [a, b] where h_gi(partial(tau)) crosses from + (at a) to - (at b).
 * Safeguarded Newton with the gap rate as derivative, Illinois fallback;
 * stops when the Newton correction or the bracket is below tol; `guess` (NAN:
 * none) is the first iterate if it lies in the bracket.  Returns the
 * last evaluated tau; its state is in x. */
static double root_gap(ctx_t *c, seg_t *g, int gi, double a, double fa, double da, double b,
                       double fb, double guess, double tol, double *x) {
  double tau, f, d;
  int side = 0, it;
  if (guess > a && guess < b) tau = guess;
  else tau = (da < 0.0) ? a - fa / da : a + (b - a) * fa / (fa - fb);
  if (!(tau > a && tau < b)) tau = a + (b - a) * fa / (fa - fb);
  if (!(tau > a && tau < b)) tau = 0.5 * (a + b);
  for (it = 0; it < 200; it++) {
    gap_at(c, g, tau, gi, x, &f, &d);
    if (f > 0.0) { a = tau; fa = f; if (side == 1) fb *= 0.5; side = 1; }
    else { b = tau; fb = f; if (side == -1) fa *= 0.5; side = -1; }
    if (f == 0.0 || b - a <= tol) break;
    double tn = (d != 0.0) ? tau - f / d : NAN;
    if (isfinite(tn) && fabs(tn - tau) <= 0.5 * tol) break;
    if (!(isfinite(tn) && tn > a && tn < b)) tn = a + (b - a) * fa / (fa - fb);
    if (!(tn > a && tn < b)) tn = 0.5 * (a + b);
    tau = tn;
  }
  return tau;
}

/* tau where Lambda_gi changes sign from + (a) to - (b); Illinois to tol; returns b's tau, state in x */
static double root_release(ctx_t *c, seg_t *g, int gi, double a, double fa, double b, double fb,
                           double tol, double *x) {
  int side = 0;
  for (int it = 0; it < 200 && b - a > tol; it++) {
    double tau = a + (b - a) * fa / (fa - fb);
    if (!(tau > a && tau < b)) tau = 0.5 * (a + b);
    c->s->root_evals++;
    seg_state(c, g, tau, NX, x);
    double f = multiplier(c, g->mode, gi, g->t0 + tau, x);
    if (f > 0.0) { a = tau; fa = f; if (side == 1) fb *= 0.5; side = 1; }
    else { b = tau; fb = f; if (side == -1) fa *= 0.5; side = -1; }
  }
  c->s->root_evals++;
  seg_state(c, g, b, NX, x);
  return b;
}

/* ------------------------------------------------------------- events -- */
enum { EVK_NONE = 0, EVK_CROSS = 1, EVK_RELEASE = 2, EVK_STUCK = 3 };

/* A point tau in (0, te) with h_gi > 0 for a gap that starts at the wall
 * (flag `just`): the Hermite maximum, else halving towards 0.  Returns 0 if none. */
static int left_point(ctx_t *c, seg_t *g, int gi, const herm_t *H, double te, double *ta,
                      double *fa, double *da, double *guess) {
  double s[2], x[NX], f, d, acc[3], lam[3];
  int kind[2], k = herm_crit(H, s, kind);
  /* a rebound: the apex of the parabola h0 + hd0 tau + a0 tau^2 / 2 (a0: gap acceleration
     at the start, with the segment's held set held), and its landing point as the root's
     first guess */
  {
    multipliers(c, g->mode, g->t0, g->z0, lam, acc);
    double a0 = acc[gi], hd0 = g->hd0[gi];
    if (a0 < 0.0 && hd0 > 0.0 && hd0 / -a0 < te) {
      double tp = hd0 / -a0;
      gap_at(c, g, tp, gi, x, &f, &d);
      if (f > 0.0) {
        *ta = tp; *fa = f; *da = d;
        *guess = (2.0 * tp < te) ? 2.0 * tp : NAN;
        return 1;
      }
    }
  }
  for (int i = 0; i < k; i++) {
    if (kind[i] < 0) {
      gap_at(c, g, s[i] * te, gi, x, &f, &d);
      if (f > 0.0) { *ta = s[i] * te; *fa = f; *da = d; return 1; }
      break;
    }
  }
  double tau = 0.5 * te;
  for (int i = 0; i < 40; i++, tau *= 0.5) {
    gap_at(c, g, tau, gi, x, &f, &d);
    if (f > 0.0) { *ta = tau; *fa = f; *da = d; return 1; }
  }
  return 0;
}

/* Earliest crossing of gap gi in (0, te] given the end values; EVK_CROSS with
 * its tau and state, EVK_STUCK if the gap starts at the wall and cannot be
 * resolved away from it, EVK_NONE otherwise. */
static int gap_event(ctx_t *c, seg_t *g, int gi, double te, double h1, double hd1,
                     double *tau_ev, double *x_ev) {
  int just = ((c->s->just >> gi) & 1) || g->h0[gi] <= 0.0;
  double lo = 0.0, ylo = g->h0[gi], dlo = g->hd0[gi];
  double hi = te, yhi = h1, dhi = hd1;
  double x[NX], f, d, guess = NAN;
  herm_t H = herm(ylo, dlo, yhi, dhi, hi - lo);
  if (h1 < 0.0) {
    if (just) {
      if (!left_point(c, g, gi, &H, te, &lo, &ylo, &dlo, &guess)) return EVK_STUCK;
    }
    *tau_ev = root_gap(c, g, gi, lo, ylo, dlo, te, h1, guess, c->o->event_tol, x_ev);
    return EVK_CROSS;
  }
  /* h1 >= 0: look for a penetrating dip inside the segment */
  {
    double s[2]; int kind[2], k = herm_crit(&H, s, kind), has_min = 0;
    for (int i = 0; i < k; i++) if (kind[i] > 0) has_min = 1;
    if (!has_min) return EVK_NONE;
    if (just) {
      /* a gap at the wall that rises first: only a minimum after its maximum counts */
      if (!(dlo >= 0.0 || k == 2)) return EVK_NONE;
      if (!left_point(c, g, gi, &H, te, &lo, &ylo, &dlo, &guess)) return EVK_STUCK;
    }
  }
  double a = lo, fa = ylo, da = dlo; /* verified h > 0 (or the segment start) */
  for (int it = 0; it < 60; it++) {
    herm_t Hs = herm(ylo, dlo, yhi, dhi, hi - lo);
    double s[2], best = INFINITY, sb = -1.0;
    int kind[2], k = herm_crit(&Hs, s, kind);
    for (int i = 0; i < k; i++) {
      if (kind[i] > 0) { double v = herm_val(&Hs, s[i]); if (v < best) { best = v; sb = s[i]; } }
    }
    if (sb < 0.0) return EVK_NONE;
    double margin = 0.1 * fabs(dhi - dlo) * (hi - lo) + 1e-15;
    if (best > margin) return EVK_NONE;
    double tm = lo + sb * (hi - lo);
    gap_at(c, g, tm, gi, x, &f, &d);
    if (f < 0.0) {
      *tau_ev = root_gap(c, g, gi, a, fa, da, tm, f, NAN, c->o->event_tol, x_ev);
      return EVK_CROSS;
    }
    if (d < 0.0) { lo = tm; ylo = f; dlo = d; a = tm; fa = f; da = d; }
    else { hi = tm; yhi = f; dhi = d; }
    if (hi - lo <= c->o->event_tol) return EVK_NONE; /* a graze that does not penetrate */
  }
  return EVK_NONE;
}

/* ------------------------------------------------ the contact rule -- */
/* resolve() settles an event instant by the contact rule; it and its helpers (records,
   touching sets, the impact on an active set, the held set, the saltation) are in
   contact.c, appended after this file. */
static int resolve(ctx_t *c, double t, double *z, int primary, int stuck, int released);
static int stop(ctx_t *c, int status, double t, int gi);

/* --------------------------------------------------------------- driver -- */
/* the forces of sample k (f_out row k): Lambda_j of the held set `mode`, NAN where not held */
static void sample_forces(ctx_t *c, int mode, double t, const double *x, int k) {
  if (!c->f_out) return;
  double lam[3], hdd[3], *out = c->f_out + 3 * k;
  if (mode) multipliers(c, mode, t, x, lam, hdd);
  for (int j = 0; j < 3; j++) out[j] = has(mode, j) ? lam[j] : NAN;
}

static void sample(ctx_t *c, seg_t *g, double tau, double *out, int k) {
  double x[NX], h[3], hd[3], gh[9];
  seg_state(c, g, tau, NX, x);
  memcpy(out, x, sizeof(x));
  gaps(c, x, h, hd, gh);
  for (int j = 0; j < 3; j++) if (h[j] < c->s->min_gap) c->s->min_gap = h[j];
  sample_forces(c, g->mode, g->t0 + tau, x, k);
}

/* Samples with t_out in (g->t0, t_lim]; the one at t_lim gets z_end (the state there). */
static void write_samples(ctx_t *c, seg_t *g, double t_lim, const double *z_end, const double *t_out,
                          int n_out, double *x_out, int *n_done) {
  while (*n_done < n_out && t_out[*n_done] <= t_lim) {
    double ts = t_out[*n_done];
    if (ts >= t_lim) {
      memcpy(x_out + NX * (*n_done), z_end, sizeof(double) * NX);
      sample_forces(c, g->mode, ts, z_end, *n_done);
    } else {
      sample(c, g, ts - g->t0, x_out + NX * (*n_done), *n_done);
    }
    (*n_done)++;
  }
}

/* The normal forces Lambda (3,) with the held set `mode` at (t, x) (for the caller's records). */
void mbx_forces(const double *p, int mode, double t, const double *x, double *lam) {
  mbx_state s;
  ctx_t c;
  double hdd[3];
  memset(&s, 0, sizeof(s));
  ctx_init(&c, p);
  c.s = &s;
  multipliers(&c, mode & 7, t, x, lam, hdd);
}

/*
 * Integrate from s->t to t1.  Samples at t_out[*n_done..n_out) (ascending)
 * that fall in [s->t, t1] are written to x_out (shape (n_out, 6)) and, if f_out
 * is not NULL, the normal forces of the held constraints to f_out (shape
 * (n_out, 3), NAN for a constraint not held at the sample); events are
 * appended to ev (records of EV_SIZE doubles).  Returns MBX_SUCCESS at t1;
 * MBX_BUFFER_FULL at a step boundary when fewer than 3 * max_events_per_step + 8
 * event slots remain (call again after draining), or MBX_PAUSED at a step
 * boundary after o->pause_evals rhs evaluations in this call (call again),
 * both with s->resume set (the next call with the same t1 continues exactly);
 * or an error status with s->status_t / s->status_constraint set.
 */
int mbx_integrate(const double *p, const mbx_options *o, mbx_state *s, double t1,
                  const double *t_out, int n_out, double *x_out, double *f_out, int *n_done,
                  double *ev, int ev_cap, int *n_ev) {
  ctx_t c;
  seg_t g;
  double h[3], hd[3], gh[9], z1[NZ];
  int st, i;
  ctx_init(&c, p);
  c.o = o; c.s = s; c.nz = o->variational ? NZ : NX;
  c.ev = ev; c.ev_cap = ev_cap; c.n_ev = n_ev; c.f_out = f_out;
  const int need = 3 * o->max_events_per_step + 8;

  if (!finite_n(s->z, c.nz)) return stop(&c, MBX_NONFINITE, s->t, -1);
  gaps(&c, s->z, h, hd, gh);
  for (i = 0; i < 3; i++) {
    if (!has(s->contact, i) && h[i] < -o->gap_tol) return stop(&c, MBX_BAD_INPUT, s->t, i);
    if (h[i] < s->min_gap) s->min_gap = h[i];
  }
  if (ev_cap - *n_ev < need) return MBX_BUFFER_FULL; /* nothing done: s->resume unchanged */
  s->status_reason = 0;
  if (!s->resume) { /* a new span */
    s->chain = 0;
    st = resolve(&c, s->t, s->z, -1, -1, -1);
    if (st) return st;
    while (*n_done < n_out && t_out[*n_done] <= s->t) {
      memcpy(x_out + NX * (*n_done), s->z, sizeof(double) * NX);
      sample_forces(&c, s->contact, t_out[*n_done], s->z, *n_done);
      (*n_done)++;
    }
    s->anchor = s->t;
    s->grid_k = 0;
    s->fsal = 0;
  }
  s->resume = 0;

  const long long evals0 = s->rhs_evals;
  while (s->t < t1) {
    if (ev_cap - *n_ev < need) { s->resume = 1; return MBX_BUFFER_FULL; }
    if (o->pause_evals > 0 && s->rhs_evals - evals0 >= o->pause_evals) { s->resume = 1; return MBX_PAUSED; }
    double te;
    if (o->integrator == 0) {
      te = s->anchor + (double)(s->grid_k + 1) * o->h;
      if (te > t1 - 1e-6 * o->h) te = t1;
      s->chain = 0;
    } else {
      double hh = dmin(s->h_next > 0.0 ? s->h_next : o->h, o->hmax);
      te = s->t + hh;
      if (te > t1 - 1e-9 * hh) te = t1;
      if (s->t >= s->window_end) { s->chain = 0; s->window_end = s->t + hh; }
    }
    seg_start(&c, &g, s->t, s->z, s->fsal ? s->k_fsal : 0);
    s->fsal = 0;
    int seg_events = 0; /* guard: event-ended segments of this step, acted upon or not */
    for (;;) { /* segments of this step */
      double tau = te - g.t0, err = 0.0;
      if (o->integrator == 0) {
        seg_step(&c, &g, tau, c.nz, z1, 0);
      } else {
        for (;;) { /* error control */
          seg_step(&c, &g, tau, c.nz, z1, &err);
          if (!isfinite(err)) return stop(&c, MBX_NONFINITE, g.t0, -1);
          double fac = err > 0.0 ? 0.9 * pow(err, -0.2) : 5.0;
          if (err <= 1.0) { s->h_next = tau * dmin(5.0, dmax(0.2, fac)); break; }
          s->rejected++;
          tau *= dmax(0.2, fac);
          te = g.t0 + tau;
        }
      }
      if (g.mode) project(&c, g.mode, z1);
      if (!finite_n(z1, c.nz)) return stop(&c, MBX_NONFINITE, g.t0, -1);
      s->segments++;

      /* events in (0, tau] */
      double h1[3], hd1[3], tau_ev = INFINITY, x_ev[NX], xb[NX];
      int kind = EVK_NONE, gi_ev = -1;
      gaps(&c, z1, h1, hd1, gh);
      for (i = 0; i < 3; i++) {
        if (has(g.mode, i)) continue;
        double tv;
        int kd = gap_event(&c, &g, i, tau, h1[i], hd1[i], &tv, xb);
        if (kd == EVK_STUCK) { kind = EVK_STUCK; gi_ev = i; tau_ev = 0.0; break; }
        if (kd == EVK_CROSS && tv < tau_ev) { kind = kd; gi_ev = i; tau_ev = tv; memcpy(x_ev, xb, sizeof(xb)); }
      }
      if (g.mode && kind != EVK_STUCK) { /* releases: a multiplier of H reaching 0 */
        double l0[3], l1[3], a0[3], a1[3];
        multipliers(&c, g.mode, g.t0, g.z0, l0, a0);
        multipliers(&c, g.mode, g.t0 + tau, z1, l1, a1);
        for (i = 0; i < 3; i++) {
          if (!has(g.mode, i) || !(l1[i] < 0.0)) continue;
          double tv = (l0[i] > 0.0) ? root_release(&c, &g, i, 0.0, l0[i], tau, l1[i], o->event_tol, xb)
                                    : 0.0;
          if (l0[i] <= 0.0) memcpy(xb, g.z0, sizeof(xb));
          if (tv < tau_ev) { kind = EVK_RELEASE; gi_ev = i; tau_ev = tv; memcpy(x_ev, xb, sizeof(xb)); }
        }
      }

      if (kind == EVK_NONE) {
        for (i = 0; i < 3; i++) if (h1[i] < s->min_gap) s->min_gap = h1[i];
        write_samples(&c, &g, te, z1, t_out, n_out, x_out, n_done);
        s->t = te;
        memcpy(s->z, z1, sizeof(double) * c.nz);
        s->just = 0;
        for (i = 0; i < 3; i++) if (!has(g.mode, i) && h1[i] <= 0.0) s->just |= 1 << i;
        if (o->integrator == 1 && g.mode == 0) { /* first stage of the next step */
          memcpy(s->k_fsal, g.k[6], sizeof(double) * c.nz);
          s->fsal = 1;
        }
        break;
      }

      /* an event at tau_ev: full state there (with Phi), samples up to it */
      double t_ev = g.t0 + tau_ev;
      if (++seg_events > 3 * o->max_events_per_step + 3) return stop(&c, MBX_MAX_EVENTS, t_ev, gi_ev);
      double z_ev[NZ];
      if (kind == EVK_STUCK) memcpy(z_ev, g.z0, sizeof(double) * c.nz);
      else {
        if (c.nz > NX) seg_state(&c, &g, tau_ev, c.nz, z_ev);
        memcpy(z_ev, x_ev, sizeof(x_ev)); /* the located state itself */
      }
      write_samples(&c, &g, t_ev, z_ev, t_out, n_out, x_out, n_done);
      if (kind == EVK_RELEASE) {
        s->chain++;
        if (s->chain > o->max_events_per_step) return stop(&c, MBX_MAX_EVENTS, t_ev, gi_ev);
        st = resolve(&c, t_ev, z_ev, -1, -1, gi_ev);
        s->just |= 1 << gi_ev;
      } else {
        st = resolve(&c, t_ev, z_ev, kind == EVK_CROSS ? gi_ev : -1, kind == EVK_STUCK ? gi_ev : -1, -1);
      }
      s->t = t_ev;
      memcpy(s->z, z_ev, sizeof(double) * c.nz);
      if (st) return st;
      if (!finite_n(s->z, c.nz)) return stop(&c, MBX_NONFINITE, t_ev, -1);
      gaps(&c, s->z, h, hd, gh);
      for (i = 0; i < 3; i++) if (h[i] < s->min_gap) s->min_gap = h[i];
      if (o->integrator == 1) {
        /* DOPRI5: the event ends the step; the next one starts here */
        break;
      }
      if (te - s->t <= 1e-12 * o->h) { s->t = te; break; } /* event at the step end */
      seg_start(&c, &g, s->t, s->z, 0);
    }
    s->steps++;
    s->grid_k++;
  }
  return MBX_SUCCESS;
}

/* trig3 for the tests: sc = (sin x0, sin x1, sin x2, cos x0, cos x1, cos x2) */
void mbx_sincos3(const double *x, double *sc) { trig3(x, sc); }

/* Benchmark: nsteps plain RK4 steps of the free flow (no events) from (x, t);
 * with the variational part Phi is reset to the identity every 1000 steps
 * (as the Lyapunov loop re-orthonormalises), which keeps it away from
 * overflow and denormals. */
void mbx_bench_rk4(const double *p, double *z, double t, double h, long long nsteps, int variational) {
  mbx_options o;
  mbx_state s;
  ctx_t c;
  seg_t g;
  double z1[NZ];
  memset(&o, 0, sizeof(o));
  memset(&s, 0, sizeof(s));
  ctx_init(&c, p);
  c.o = &o; c.s = &s; c.nz = variational ? NZ : NX;
  for (long long n = 0; n < nsteps; n++) {
    if (variational && n % 1000 == 0) {
      memset(z + NX, 0, sizeof(double) * 37);
      for (int i = 0; i < NX; i++) z[NX + 7 * i] = 1.0;
    }
    g.t0 = t; g.mode = 0; g.have_k1 = 0;
    memcpy(g.z0, z, sizeof(double) * c.nz);
    seg_step(&c, &g, h, c.nz, z1, 0);
    memcpy(z, z1, sizeof(double) * c.nz);
    t += h;
  }
}
