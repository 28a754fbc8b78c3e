/* The condensed OCP's Gauss-Newton SQP and its dense QP solver (replay/stack/mpc/condensed.py).
 *
 * Compiled at run time and linked with the CasADi-generated C of the functions
 * condensed_lin (r, dr/dU, diag R, g, dg/dv) and condensed_fg (f, g, X); the Python side
 * prepends the sizes (NV, NU, NR, NG, NX, NXP: features per state, HAS_TERMINAL: a (9d)
 * row last in g), the work sizes of the two functions and their
 * prototypes.
 *
 * QP: minimise 1/2 x'Hx + h'x subject to C x >= d, by the dual active-set method of
 * Goldfarb and Idnani (Math. Programming 27, 1983): start at the unconstrained minimum,
 * add the most violated row, drop rows whose multiplier would turn negative; the active
 * set's system is solved afresh at every step (no factor updates: exact and cheap at
 * this size), with H^-1 n_j (from the Cholesky factor of H) kept for each active row.
 *
 * Plain C99, no allocation, no global state between calls: same data, same bits.
 */
#include <math.h>
#include <string.h>
#ifdef KERNEL_DEBUG
#include <stdio.h>
#endif

#define NROW_MAX (2 * (NV + NG))

typedef struct {
  double v[NV], dv[NV], trial[NV], lam[NROW_MAX], lam_new[NROW_MAX];
  double lin[NR + NR * NU + NU + NG + NG * NV], fg[1 + NG + NX];
  double hess[NV * NV], grad[NV];
  double c[NROW_MAX * NV], d[NROW_MAX];
  int kind[NROW_MAX], index[NROW_MAX]; /* kind: 0 lbx, 1 ubx, 2 lbg, 3 ubg */
  int nrow;
  /* QP work */
  int active[NV + 1];
  double act_lam[NV + 1], hn[NV], z[NV], hnt[NV * (NV + 1)], m[(NV + 1) * (NV + 1)], r[NV + 1];
  /* CasADi work */
  const casadi_real* arg[LIN_SZ_ARG > FG_SZ_ARG ? LIN_SZ_ARG : FG_SZ_ARG];
  casadi_real* res[LIN_SZ_RES > FG_SZ_RES ? LIN_SZ_RES : FG_SZ_RES];
  casadi_int iw[(LIN_SZ_IW > FG_SZ_IW ? LIN_SZ_IW : FG_SZ_IW) + 1];
  casadi_real w[(LIN_SZ_W > FG_SZ_W ? LIN_SZ_W : FG_SZ_W) + 1];
} Work;

enum { OK = 0, ITER_LIMIT = 1, QP_INFEASIBLE = 2, QP_ITER_LIMIT = 3, NUMERICAL = 4 };

#define FEAS_TOL 1e-12
#define DEP_TOL 1e-14
#define QP_MAX_ITER 200
#define ARMIJO 1e-4
#define MAX_BACKTRACK 12

/* Cholesky factor (lower, in place, row-major n x n); 0 if not positive definite. */
static int chol(double* a, int n) {
  for (int j = 0; j < n; ++j) {
    double s = a[j * n + j];
    for (int k = 0; k < j; ++k) s -= a[j * n + k] * a[j * n + k];
    if (!(s > 0.0)) return 0;
    a[j * n + j] = sqrt(s);
    for (int i = j + 1; i < n; ++i) {
      double t = a[i * n + j];
      for (int k = 0; k < j; ++k) t -= a[i * n + k] * a[j * n + k];
      a[i * n + j] = t / a[j * n + j];
    }
  }
  return 1;
}

/* Solve L L' x = b in place (L from chol). */
static void chol_solve(const double* l, int n, double* b) {
  for (int i = 0; i < n; ++i) {
    double t = b[i];
    for (int k = 0; k < i; ++k) t -= l[i * n + k] * b[k];
    b[i] = t / l[i * n + i];
  }
  for (int i = n - 1; i >= 0; --i) {
    double t = b[i];
    for (int k = i + 1; k < n; ++k) t -= l[k * n + i] * b[k];
    b[i] = t / l[i * n + i];
  }
}

static double dot(const double* a, const double* b, int n) {
  double t = 0.0;
  for (int k = 0; k < n; ++k) t += a[k] * b[k];
  return t;
}

/* Make row p active (dropping rows on the way); 0 if the QP is infeasible. hess holds
 * the Cholesky factor of H; hnt row j holds H^-1 n_j of active row j. */
static int add_row(Work* W, double* x, int* na, int p) {
  const double* np_ = W->c + p * NV;
  double lam_p = 0.0;
  memcpy(W->hn, np_, sizeof W->hn);
  chol_solve(W->hess, NV, W->hn);
  for (int guard = 0; guard < NV + 2 + *na; ++guard) {
    int a = *na;
    for (int i = 0; i < a; ++i) {
      const double* ni = W->c + W->active[i] * NV;
      for (int j = 0; j <= i; ++j) {
        double t = dot(ni, W->hnt + j * NV, NV);
        W->m[i * a + j] = t;
        W->m[j * a + i] = t;
      }
      W->r[i] = dot(ni, W->hn, NV);
    }
    if (a && !chol(W->m, a)) return 0;
    if (a) chol_solve(W->m, a, W->r);
    for (int k = 0; k < NV; ++k) {
      double t = W->hn[k];
      for (int j = 0; j < a; ++j) t -= W->hnt[j * NV + k] * W->r[j];
      W->z[k] = t;
    }
    int drop = -1;
    double t1 = INFINITY;
    for (int j = 0; j < a; ++j)
      if (W->r[j] > DEP_TOL && W->act_lam[j] / W->r[j] < t1) {
        t1 = W->act_lam[j] / W->r[j];
        drop = j;
      }
    double zn = dot(W->z, np_, NV);
    double t2 = zn > DEP_TOL ? (W->d[p] - dot(np_, x, NV)) / zn : INFINITY;
    double t = t1 < t2 ? t1 : t2;
    if (!isfinite(t)) return 0;
    if (isfinite(t2))
      for (int k = 0; k < NV; ++k) x[k] += t * W->z[k];
    for (int j = 0; j < a; ++j) W->act_lam[j] -= t * W->r[j];
    lam_p += t;
    if (t == t2) {
      W->active[a] = p;
      W->act_lam[a] = lam_p;
      memcpy(W->hnt + a * NV, W->hn, sizeof W->hn);
      *na = a + 1;
      return 1;
    }
    for (int j = drop; j + 1 < a; ++j) {
      W->active[j] = W->active[j + 1];
      W->act_lam[j] = W->act_lam[j + 1];
      memcpy(W->hnt + j * NV, W->hnt + (j + 1) * NV, sizeof W->hn);
    }
    *na = a - 1;
  }
  return 0;
}

/* The QP of the current data (factor of H in hess, grad, c, d): x = dv, lam_new = multipliers. */
static int solve_qp(Work* W, double* x, int* iters) {
  int na = 0;
  for (int k = 0; k < NV; ++k) x[k] = -W->grad[k];
  chol_solve(W->hess, NV, x);
  for (int it = 0; it < QP_MAX_ITER; ++it) {
    int p = -1;
    double worst = -FEAS_TOL;
    for (int i = 0; i < W->nrow; ++i) {
      int kind = W->kind[i];
      double s = (kind == 0 ? x[W->index[i]] : kind == 1 ? -x[W->index[i]]
                  : dot(W->c + i * NV, x, NV)) - W->d[i];
      if (s < worst) {
        worst = s;
        p = i;
      }
    }
    if (p < 0) {
      memset(W->lam_new, 0, sizeof(double) * W->nrow);
      for (int j = 0; j < na; ++j) W->lam_new[W->active[j]] = W->act_lam[j];
      *iters = it;
      return OK;
    }
    if (na > NV) return QP_INFEASIBLE;
    if (!add_row(W, x, &na, p)) return QP_INFEASIBLE;
  }
  return QP_ITER_LIMIT;
}

static void eval_lin(Work* W, const double* v, const double* s, const double* zd,
                     const double* k) {
  W->arg[0] = v; W->arg[1] = s; W->arg[2] = zd; W->arg[3] = k;
  W->res[0] = W->lin;
  condensed_lin(W->arg, W->res, W->iw, W->w, 0);
}

static void eval_fg(Work* W, const double* v, const double* s, const double* zd,
                    const double* k) {
  W->arg[0] = v; W->arg[1] = s; W->arg[2] = zd; W->arg[3] = k;
  W->res[0] = W->fg;
  condensed_fg(W->arg, W->res, W->iw, W->w, 0);
}

static double violation(const double* g, const double* lbg, const double* ubg) {
  double t = 0.0;
  for (int i = 0; i < NG; ++i) {
    if (g[i] < lbg[i]) t += lbg[i] - g[i];
    if (g[i] > ubg[i]) t += g[i] - ubg[i];
  }
  return t;
}

/* H, gradient, rows C dv >= d at W->v from W->lin; returns the primal infeasibility.
 * H = scale2 (J'J + diag R + lam_e J_N'J_N) on U: the state residuals' J from
 * condensed_lin, R apart, and the Gauss-Newton curvature of the (9d) row
 * p |e_N|^2 / cost_scale weighted by its multiplier lam_e (J_N: the last NXP rows of J,
 * sqrt(p) e_N). */
static double build_qp(Work* W, const double* lbx, const double* ubx, const double* lbg,
                       const double* ubg, double scale2, double penalty, double t_curv,
                       double lam_e) {
  const double* r = W->lin;
  const double* jr = W->lin + NR;           /* column-major NR x NU */
  const double* hu = jr + NR * NU;          /* diag R over U */
  const double* g = hu + NU;
  const double* jg = g + NG;                /* column-major NG x NV */
  memset(W->hess, 0, sizeof W->hess);
  for (int i = 0; i < NU; ++i) {
    for (int j = 0; j <= i; ++j) {
      double t = dot(jr + i * NR, jr + j * NR, NR);
      if (lam_e > 0.0)
        t += lam_e * dot(jr + i * NR + NR - NXP, jr + j * NR + NR - NXP, NXP);
      t *= scale2;
      W->hess[i * NV + j] = t;
      W->hess[j * NV + i] = t;
    }
    W->hess[i * NV + i] += scale2 * hu[i];
    W->grad[i] = scale2 * (dot(jr + i * NR, r, NR) + hu[i] * W->v[i]);
  }
  if (NV > NU) { /* the soft-(9d) slack */
    W->hess[(NV - 1) * NV + NV - 1] = t_curv;
    W->grad[NV - 1] = penalty;
  }
  double pr = 0.0;
  for (int i = 0; i < W->nrow; ++i) {
    int j = W->index[i];
    double* row = W->c + i * NV;
    double di;
    switch (W->kind[i]) {
      case 0: memset(row, 0, sizeof(double) * NV); row[j] = 1.0; di = lbx[j] - W->v[j]; break;
      case 1: memset(row, 0, sizeof(double) * NV); row[j] = -1.0; di = W->v[j] - ubx[j]; break;
      case 2: for (int k = 0; k < NV; ++k) row[k] = jg[k * NG + j]; di = lbg[j] - g[j]; break;
      default: for (int k = 0; k < NV; ++k) row[k] = -jg[k * NG + j]; di = g[j] - ubg[j]; break;
    }
    W->d[i] = di;
    if (di > pr) pr = di;
  }
  return pr;
}

static double dual_infeasibility(const Work* W) {
  double worst = 0.0;
  for (int k = 0; k < NV; ++k) {
    double t = W->grad[k];
    for (int i = 0; i < W->nrow; ++i) t -= W->c[i * NV + k] * W->lam[i];
    if (fabs(t) > worst) worst = fabs(t);
  }
  return worst;
}

int mpc_work_size(void) { return (int)sizeof(Work); }

/* v: the inputs clipped to (6) and, for the soft (9d), the smallest feasible slack. */
static void feasible_point(Work* W, const double* s, const double* zd, const double* k,
                           const double* lbx, const double* ubx, const double* ubg) {
  for (int j = 0; j < NU; ++j)
    W->v[j] = W->v[j] < lbx[j] ? lbx[j] : W->v[j] > ubx[j] ? ubx[j] : W->v[j];
  if (NV > NU) {
    W->v[NV - 1] = 0.0;
    eval_fg(W, W->v, s, zd, k);
    double t = W->fg[NG] - ubg[NG - 1]; /* the (9d) row at t = 0, minus its level */
    W->v[NV - 1] = t > 0.0 ? t : 0.0;
  }
}

/* The SQP from the inputs in v0 (rti = 0: to the tolerance; rti = 1: one full step, no
 * line search), started and ended at feasible_point. scal = [2 / cost_scale, penalty,
 * slack curvature]. Returns the status; v_out the last point, x_out its states X_1..X_N
 * rolled by (5), fv_out = [f, the largest violation of a row's bounds] there,
 * info = [SQP iterations, QP iterations (total)]. */
int mpc_sqp(const double* v0, const double* s, const double* zd, const double* k,
            const double* lbx, const double* ubx, const double* lbg, const double* ubg,
            const double* scal, int max_iter, double tol, int rti, double* v_out,
            double* x_out, double* fv_out, int* info, void* work) {
  Work* W = (Work*)work; /* scratch of mpc_work_size() bytes: written before it is read */
  W->nrow = 0;
  for (int j = 0; j < NV; ++j) {
    if (isfinite(lbx[j])) { W->kind[W->nrow] = 0; W->index[W->nrow++] = j; }
    if (isfinite(ubx[j])) { W->kind[W->nrow] = 1; W->index[W->nrow++] = j; }
  }
  for (int j = 0; j < NG; ++j) {
    if (isfinite(lbg[j])) { W->kind[W->nrow] = 2; W->index[W->nrow++] = j; }
    if (isfinite(ubg[j])) { W->kind[W->nrow] = 3; W->index[W->nrow++] = j; }
  }
  memcpy(W->v, v0, sizeof W->v);
  feasible_point(W, s, zd, k, lbx, ubx, ubg);
  double sigma = 0.0;
  int status = ITER_LIMIT, have_lam = 0;
  info[0] = 0; info[1] = 0;
  for (int it = 0; it <= max_iter; ++it) {
    eval_lin(W, W->v, s, zd, k);
    double lam_e = 0.0; /* the multiplier of the (9d) row's upper bound, if any */
    if (HAS_TERMINAL && have_lam)
      for (int i = 0; i < W->nrow; ++i)
        if (W->kind[i] == 3 && W->index[i] == NG - 1) lam_e = W->lam[i];
    double pr = build_qp(W, lbx, ubx, lbg, ubg, scal[0], scal[1], scal[2], lam_e);
#ifdef KERNEL_DEBUG
    fprintf(stderr, "it %d pr %.3e du %.3e lam_e %.3e sigma %.3e v_t %.3e\n", it, pr,
            have_lam ? dual_infeasibility(W) : -1.0, lam_e, sigma, W->v[NV - 1]);
#endif
    if (!rti && have_lam && pr <= tol && dual_infeasibility(W) <= tol) { status = OK; break; }
    if (it == max_iter) break;
    status = NUMERICAL;
    if (!chol(W->hess, NV)) break;
    int qp_iters = 0;
    status = solve_qp(W, W->dv, &qp_iters);
    info[0] = it + 1;
    info[1] += qp_iters;
    if (status != OK) break;
    for (int i = 0; i < W->nrow; ++i) {
      W->lam[i] = W->lam_new[i];
      if (2.0 * fabs(W->lam[i]) > sigma) sigma = 2.0 * fabs(W->lam[i]);
    }
    have_lam = 1;
    if (rti) {
      for (int j = 0; j < NV; ++j) W->v[j] += W->dv[j];
      break;
    }
    /* backtracking on the L1 merit f + sigma * violation */
    eval_fg(W, W->v, s, zd, k);
    double phi0 = W->fg[0] + sigma * violation(W->fg + 1, lbg, ubg);
    double slope = dot(W->grad, W->dv, NV) - sigma * violation(W->fg + 1, lbg, ubg);
    double a = 1.0;
    int accepted = 0;
    for (int b = 0; b < MAX_BACKTRACK && !accepted; ++b, a *= 0.5) {
      for (int j = 0; j < NV; ++j) W->trial[j] = W->v[j] + a * W->dv[j];
      eval_fg(W, W->trial, s, zd, k);
      double phi = W->fg[0] + sigma * violation(W->fg + 1, lbg, ubg);
      if (phi <= phi0 + ARMIJO * a * slope) accepted = 1;
    }
    if (accepted) memcpy(W->v, W->trial, sizeof W->v);
    else for (int j = 0; j < NV; ++j) W->v[j] += W->dv[j];
    status = ITER_LIMIT;
    for (int j = 0; j < NV; ++j)
      if (!isfinite(W->v[j])) status = NUMERICAL;
    if (status == NUMERICAL) break;
  }
  feasible_point(W, s, zd, k, lbx, ubx, ubg);
  eval_fg(W, W->v, s, zd, k);
  memcpy(v_out, W->v, sizeof W->v);
  memcpy(x_out, W->fg + 1 + NG, sizeof(double) * NX);
  fv_out[0] = W->fg[0];
  fv_out[1] = 0.0;
  for (int i = 0; i < NG; ++i) {
    double gi = W->fg[1 + i];
    double over = gi < lbg[i] ? lbg[i] - gi : gi > ubg[i] ? gi - ubg[i] : 0.0;
    if (!(over <= fv_out[1])) fv_out[1] = over; /* NaN propagates */
  }
  return status;
}
