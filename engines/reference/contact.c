/*
 * mbxval reference engine: the contact rule of the driver (appended after
 * solver.c by reference/driver/compiled.py; it uses that file's types and
 * helpers: ctx_t, gaps(), multipliers(), flow(), project(), has()).
 *
 * The contact rule at an event instant (resolve(), the project's CONTACT_RULE):
 * a point is *touching* if it is held, located, or h_j <= touch_tol; its rate
 * counts as zero when |hdot_j| <= rest_tol (1e-12 (1 + |dpsi|_1), far above
 * the round-off of a projection or of a plastic impact): at rest.
 *   1. Impact (Eq. 20-23, the generalised Newton rule on the active set):
 *      while a touching point approaches (hdot_j < -rest_tol), over the set T
 *      of touching points that do not separate (held ones included) the active
 *      set A (subset of T) and percussions Lambda_A >= 0 with
 *      M dv = J_A^T Lambda_A, J_A v+ = -E J_A v- (mbx_newton{A}) and every
 *      point of T \ A separating or at rest after it; subsets are tried largest
 *      first, ties go to the best margin on Newton's law for T \ A
 *      (hdot_k+ >= -e hdot_k-).  E = e, except the rattling rule: an
 *      approaching point slower than v_stick whose acceleration (with H held)
 *      points into the wall gets e = 0 (with persistent_contact = 0 the run
 *      stops with MBX_IMPACT_ACCUMULATION instead).  One impact record per
 *      approaching point of A (same t and states); an exactly simultaneous
 *      impact of two points is one impact with |A| = 2.
 *   2. Resting contact: over the touching points at rest R (the point just
 *      released excluded) the held set H (subset of R) with Lambda_H >= 0
 *      (mbx_lcp{H}) and hddot_k >= 0 for k in R \ H, found by enumerating
 *      the subsets of R; the subset whose smallest condition value is largest
 *      (unique: the Delassus matrix J M^-1 J^T is positive definite; the
 *      largest margin keeps it well defined when round-off puts a condition
 *      at -1e-17).  Points that join H open a contact phase, points that leave
 *      close one (records with the normal force Lambda, units of M1/l1), points
 *      that stay get a force record before and after an impact or a change of
 *      H.  The state is projected onto every held manifold.
 *   3. Release (Lambda_k reaching 0): resolve with k excluded from R, so the
 *      held set is solved again over the others (another point may leave
 *      too); the field is continuous there and nothing is recorded as an
 *      impact; k is never re-fired at that instant.
 *
 * Saltation (with the variational part).  At an event instant with impacts,
 * Phi <- S Phi with the saltation matrix (Eq. 32-33) of the whole instant,
 *     S = G + (f+(x+) - G f-(x-)) H_p / (H_p f-(x-)),
 * G the product of the impact Jacobians (mbx_newjac{A}, Eq. 35 on the rows of
 * A) of its impacts, f- the field of the held set before the instant, f+ the
 * field of the held set after it, H_p = (grad h_p, 0) the surface of the
 * located constraint p.  With one point and no held set it is Muller's S of
 * Eq. 32-35; a slow point entering persistent contact (e = 0 on its row, f+
 * constrained) gives the entry map, singular: it maps onto the tangent space
 * of {h_p = 0, hdot_p = 0}, and two directions per point collapse (s->entered
 * marks such points while they stay held; s->collapsed_max counts the most of
 * them held at once: 2 collapsed_max directions of the product of the tangent
 * maps are gone for good).  An impact while other points are held (A contains
 * them, their rates stay 0) is smooth for perturbations along the held
 * manifolds, and S is its derivative there.  An exactly simultaneous impact of
 * two approaching points is not generic: the flow map is discontinuous there
 * (a nearby state hits one point first, and the sequential impacts end
 * elsewhere), and S is the derivative along the perturbations that keep the
 * impacts simultaneous (on them the surface of either point gives the same S).
 * Points that join H at rest, and releases, leave Phi unchanged (the field is
 * continuous at a release).
 */

/* ---------------------------------------------------------- recording -- */
static void record(ctx_t *c, int kind, int gi, double t, const double *xm, const double *xp,
                   double force) {
  if (*c->n_ev >= c->ev_cap) return; /* cannot happen: capacity is checked per step */
  double *r = c->ev + EV_SIZE * (*c->n_ev);
  r[0] = t; r[1] = kind; r[2] = gi + 1;
  for (int j = 0; j < 3; j++) { r[3 + j] = xm[j]; r[6 + j] = xm[3 + j]; r[9 + j] = xp[3 + j]; }
  r[12] = force;
  (*c->n_ev)++;
}

static void matmul6(const double *S, double *Phi) { /* Phi <- S Phi, column-major */
  double out[36];
  for (int col = 0; col < 6; col++)
    for (int r = 0; r < 6; r++) {
      double acc = 0.0;
      for (int k = 0; k < 6; k++) acc += S[6 * k + r] * Phi[6 * col + k];
      out[6 * col + r] = acc;
    }
  memcpy(Phi, out, sizeof(out));
}

/* Round-off bound on a normal rate that vanishes in exact arithmetic (after a
 * projection onto the contact manifold, a plastic impact, at a release):
 * |hdot_i| <= rest_tol means "at rest on the wall", neither approaching nor
 * separating.  Percussions of points at rest are compared with it too. */
static double rest_tol(const double *z) {
  return 1e-12 * (1.0 + fabs(z[3]) + fabs(z[4]) + fabs(z[5]));
}

static void run_reset(mbx_state *s) { s->run_count = 0; }

/* Rattle detector: a run is a sequence of impacts on one gap, with no other
 * event between, each with a smaller |hdot-| and a shorter interval than the
 * one before.  Returns 1 when the run reaches max_rattle impacts. */
static int run_update(ctx_t *c, int gi, double t, double v) {
  mbx_state *s = c->s;
  double dt = t - s->run_t;
  if (s->run_count > 0 && s->run_gap == gi && v < s->run_v && dt < s->run_dt) s->run_count++;
  else { s->run_gap = gi; s->run_count = 1; dt = INFINITY; }
  s->run_t = t; s->run_dt = dt; s->run_v = v;
  return c->o->max_rattle > 0 && s->run_count >= c->o->max_rattle;
}

static int stop(ctx_t *c, int status, double t, int gi) {
  c->s->status_t = t; c->s->status_constraint = gi + 1;
  return status;
}

static int stop_why(ctx_t *c, int status, int why, double t, int gi) {
  c->s->status_reason = why;
  return stop(c, status, t, gi);
}

static double touch_tol(ctx_t *c, double hd) { return dmax(1e-13, 4.0 * c->o->event_tol * fabs(hd)); }

/* Phi <- S Phi, S = G + (fp - G fm) H_p / (H_p fm) (Eq. 32-33): G (6x6, column-major) the
   Jacobian of the instant's reset map, fm / fp the fields before / after, n = grad h_p (3,). */
static void saltation(const double *G, const double *fm, const double *fp, const double *n,
                      double *Phi) {
  double S[36], w[6], hf = n[0] * fm[0] + n[1] * fm[1] + n[2] * fm[2];
  for (int r = 0; r < 6; r++) {
    double gf = 0.0;
    for (int k = 0; k < 6; k++) gf += G[6 * k + r] * fm[k];
    w[r] = (fp[r] - gf) / hf;
  }
  for (int col = 0; col < 6; col++)
    for (int r = 0; r < 6; r++) S[6 * col + r] = G[6 * col + r] + (col < 3 ? w[r] * n[col] : 0.0);
  matmul6(S, Phi);
}

/* The touching points of the instant that do not separate (a bitmask): held, located
   (primary, stuck) or within touch_tol of the wall, with hdot <= rest_tol (the stuck gap
   whatever its rate); the point just released only if it approaches. */
static int touching_set(ctx_t *c, const double *h, const double *hd, double eps, int primary,
                        int stuck, int released) {
  int T = 0;
  for (int j = 0; j < 3; j++) {
    if (hd[j] > eps && j != stuck) continue; /* separating */
    if (j == released && hd[j] >= -eps) continue;
    if (has(c->s->contact, j) || j == primary || j == stuck || h[j] <= touch_tol(c, hd[j]))
      T |= 1 << j;
  }
  return T;
}

/* One impact (Eq. 20-23, the generalised Newton rule on the active set) over the touching set
 * T at (t, z): the active set A (returned, 0 if none meets the rule) and z's rates replaced by
 * v+.  e3: restitution per constraint; hd: the rates before.  The subsets of T are tried
 * largest first; A must have percussions >= -eps and leave every point of T \ A separating
 * or at rest; among those of one size, the best margin on Newton's law for T \ A. */
static int newton_active_set(ctx_t *c, int T, const double *e3, const double *hd, double eps,
                             double *z, double *G) {
  double best_x[NX], best_margin = -INFINITY;
  int best = 0;
  for (int size = popcount3(T); size >= 1 && !best; size--) {
    for (int A = 1; A < 8; A++) {
      if ((A & ~T) || popcount3(A) != size) continue;
      double xp[NX], perc[3], h[3], hp[3], gh[9];
      {
        double *res_[2] = {xp, perc};
        CALLT(NEWTON_FN[A], z, c->p, e3);
      }
      gaps(c, xp, h, hp, gh);
      int valid = 1;
      double margin = INFINITY;
      for (int j = 0; j < 3; j++) {
        if (has(A, j)) {
          if (perc[j] < -eps) valid = 0;
          margin = dmin(margin, perc[j]);
        } else if (has(T, j)) {
          if (hp[j] < -eps) valid = 0;
          margin = dmin(margin, hp[j] + e3[j] * hd[j]);
        }
      }
      if (valid && margin > best_margin) {
        best = A; best_margin = margin;
        memcpy(best_x, xp, sizeof(xp));
      }
    }
  }
  if (!best) return 0;
  if (G) {
    double *res_[1] = {G};
    CALLT(NEWJAC_FN[best], z, c->p, e3);
  }
  memcpy(z + 3, best_x + 3, sizeof(double) * 3);
  return best;
}

/* The held set (rule 2): over the points at rest R, the subset H with Lambda_H >= 0 and
 * hddot_k >= 0 for k in R \ H whose smallest condition value is largest; lam: its Lambda. */
static int held_set(ctx_t *c, double t, const double *z, int R, double *lam) {
  int best = 0;
  double best_margin = -INFINITY;
  for (int H = 0; H < 8; H++) {
    if (H & ~R) continue;
    double l[3], a[3], margin = INFINITY;
    multipliers(c, H, t, z, l, a);
    for (int j = 0; j < 3; j++) {
      if (has(H, j)) margin = dmin(margin, l[j]);
      else if (has(R, j)) margin = dmin(margin, a[j]);
    }
    if (margin > best_margin) {
      best = H; best_margin = margin;
      memcpy(lam, l, sizeof(l));
    }
  }
  return best;
}

/*
 * Settle the state at an event instant (t, z) by the contact rule (see the top of the file):
 * impacts while a touching point approaches, then the held set over the points at rest,
 * contact records, projection and (with Phi) the saltation of the instant.
 * primary: the gap located by the root finder (-1: none); stuck: a gap whose rebound cannot
 * be resolved (it must come to rest, else MBX_IMPACT_ACCUMULATION); released: the gap whose
 * multiplier just reached 0 (left out of the held set unless an impact drives it into the wall).
 */
static int resolve(ctx_t *c, double t, double *z, int primary, int stuck, int released) {
  mbx_state *s = c->s;
  const int H0 = s->contact;
  const double e = c->p[MBX_E_INDEX];
  double h[3], hd[3], gh[9], lam0[3], acc[3], lam[3];
  double x0[NX], G[36], Gi[36], n_p[3];
  int impacted = 0, surface = -1, plastic = 0; /* plastic: approaching rows of A with e = 0 */
  multipliers(c, H0, t, z, lam0, acc); /* the forces before the instant */
  memcpy(x0, z, sizeof(x0));
  for (int r = 0; r < 36; r++) G[r] = (r % 7 == 0) ? 1.0 : 0.0;

  for (int round = 0;; round++) {
    if (round > 4) return stop(c, MBX_MAX_EVENTS, t, primary);
    gaps(c, z, h, hd, gh);
    double eps = rest_tol(z);
    int T = touching_set(c, h, hd, eps, primary, stuck, released), approaching = 0;
    for (int j = 0; j < 3; j++) if (has(T, j) && hd[j] < -eps) approaching |= 1 << j;
    int forced = (stuck >= 0 && fabs(hd[stuck]) > eps); /* an unresolvable rebound */
    if (!approaching && !forced) break;
    /* restitution per row; the rattling rule gives a slow point pressed into the wall e = 0 */
    double e3[3] = {e, e, e};
    multipliers(c, s->contact, t, z, lam, acc);
    int slow = 0;
    for (int j = 0; j < 3; j++) {
      if (!has(approaching, j) || has(s->contact, j)) continue;
      if (-hd[j] < c->o->v_stick && acc[j] < 0.0) slow |= 1 << j;
    }
    if (forced) {
      if (!(acc[stuck] < 0.0)) /* cannot rebound and does not rest */
        return stop_why(c, MBX_IMPACT_ACCUMULATION, WHY_STUCK, t, stuck);
      slow |= 1 << stuck;
    }
    if (slow && !c->o->persistent_contact) {
      int j = (slow & 1) ? 0 : (slow & 2) ? 1 : 2;
      return stop_why(c, MBX_IMPACT_ACCUMULATION, WHY_NO_CONTACT, t, j);
    }
    for (int j = 0; j < 3; j++) if (has(slow, j)) e3[j] = 0.0;
    if (++s->chain > c->o->max_events_per_step) return stop(c, MBX_MAX_EVENTS, t, primary);
    double xm[NX];
    memcpy(xm, z, sizeof(xm));
    int A;
    if (forced) { /* the stuck gap comes to rest with the held ones (no choice to make) */
      double xp[NX], perc[3];
      A = s->contact | (1 << stuck);
      {
        double *res_[2] = {xp, perc};
        CALLT(NEWTON_FN[A], z, c->p, e3);
      }
      if (c->nz > NX) {
        double *res_[1] = {Gi};
        CALLT(NEWJAC_FN[A], z, c->p, e3);
      }
      memcpy(z + 3, xp + 3, sizeof(double) * 3);
    } else {
      A = newton_active_set(c, T, e3, hd, eps, z, c->nz > NX ? Gi : 0);
      if (!A) return stop_why(c, MBX_ENGINE_FAILURE, WHY_NO_ACTIVE_SET, t, primary);
    }
    if (c->nz > NX) matmul6(Gi, G);
    /* the surface of the saltation: the located constraint, else an approaching one of A */
    if (surface < 0) {
      if (primary >= 0 && hd[primary] < -eps) surface = primary;
      else if (forced) surface = stuck;
      else for (int j = 2; j >= 0; j--) if (has(A & approaching, j)) surface = j;
      for (int j = 0; j < 3; j++) n_p[j] = gh[3 * j + surface];
    }
    int hits = 0, last = -1;
    for (int j = 0; j < 3; j++) {
      if (!has(A, j) || !(hd[j] < -eps)) continue;
      if (e3[j] == 0.0) plastic |= 1 << j;
      record(c, EV_IMPACT, j, t, xm, z, 0.0);
      s->impacts++;
      hits++; last = j;
    }
    if (hits > 1) s->simultaneous++;
    if (hits == 1 && !slow) {
      if (run_update(c, last, t, -hd[last]))
        return stop_why(c, MBX_IMPACT_ACCUMULATION, WHY_RATTLE, t, last);
    } else {
      run_reset(s);
    }
    impacted = 1;
  }

  /* the held set over the touching points at rest */
  gaps(c, z, h, hd, gh);
  double eps = rest_tol(z);
  int R = 0;
  for (int j = 0; j < 3; j++) {
    if (j == released || fabs(hd[j]) > eps) continue;
    if (has(s->contact, j) || j == primary || j == stuck || h[j] <= touch_tol(c, hd[j])) R |= 1 << j;
  }
  int H = held_set(c, t, z, R, lam);
  if (stuck >= 0 && !has(H, stuck)) /* at rest, but not held: cannot rebound nor rest */
    return stop_why(c, MBX_IMPACT_ACCUMULATION, WHY_STUCK, t, stuck);
  if ((H & ~H0) && !c->o->persistent_contact) {
    int j = has(H & ~H0, 0) ? 0 : has(H & ~H0, 1) ? 1 : 2;
    return stop_why(c, MBX_IMPACT_ACCUMULATION, WHY_NO_CONTACT, t, j);
  }
  if (H) {
    project(c, H, z);
    multipliers(c, H, t, z, lam, acc);
  }
  int changed = impacted || H != H0;
  for (int j = 0; j < 3; j++) {
    if (has(H0, j) && !has(H, j)) record(c, EV_CONTACT_END, j, t, z, z, lam0[j]);
  }
  for (int j = 0; j < 3; j++) {
    if (has(H0, j) && has(H, j) && changed) {
      record(c, EV_FORCE, j, t, z, z, lam0[j]);
      record(c, EV_FORCE, j, t, z, z, lam[j]);
    }
    if (has(H, j) && !has(H0, j)) {
      record(c, EV_CONTACT_START, j, t, z, z, lam[j]);
      s->contact_phases++;
    }
  }
  if (H != H0) run_reset(s);
  s->contact = H;
  if (popcount3(H) > s->held_max) s->held_max = popcount3(H);
  if (impacted && c->nz > NX) s->entered |= H & ~H0 & plastic;
  s->entered &= H;
  if (popcount3(s->entered) > s->collapsed_max) s->collapsed_max = popcount3(s->entered);

  /* the saltation of the instant (Eq. 32-33; see the top of the file) */
  if (impacted && c->nz > NX) {
    double fm[NX], fp[NX];
    flow(c, H0, NX, t, x0, fm);
    flow(c, H, NX, t, z, fp);
    saltation(G, fm, fp, n_p, z + NX);
  }

  /* flags: gaps left at the wall that are not held */
  gaps(c, z, h, hd, gh);
  s->just = 0;
  for (int j = 0; j < 3; j++)
    if (!has(H, j) && h[j] <= touch_tol(c, hd[j])) s->just |= 1 << j;
  return MBX_SUCCESS;
}
