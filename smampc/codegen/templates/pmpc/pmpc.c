/*
 * pmpc.c -- the step of the physics-model predictive controller around its generated CasADi
 * functions (pmpc_core.c).
 *
 * Every floating-point operation is inside a generated function (the same CasADi Functions
 * smampc.pmpc.PhysicsMpc.step evaluates in Python); this file only compares and copies
 * values, in the order the Python step does: measurement validation and latch, the EKF
 * (start / predict / update / divergence), the candidates and their ranking, Gauss-Newton
 * with damping and backtracking around the active-set QP, and the conditioning. So the
 * command is the Python command to the bit in double.
 */
#include "pmpc.h"

#include <math.h>
#include <string.h>

#if PMPC_FLOAT
/* the float functions of <math.h> for the generated core (exp(x) of a float would be a
 * double call: software floating point on a single-precision FPU) */
#define exp(x) expf(x)
#define log(x) logf(x)
#define sqrt(x) sqrtf(x)
#define tanh(x) tanhf(x)
#define pow(x, y) powf(x, y)
#define fabs(x) fabsf(x)
#define fmin(x, y) fminf(x, y)
#define fmax(x, y) fmaxf(x, y)
#define floor(x) floorf(x)
#define ceil(x) ceilf(x)
#define sin(x) sinf(x)
#define cos(x) cosf(x)
#define erf(x) erff(x)
#endif
#define casadi_real pmpc_real
#define casadi_int int
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#pragma GCC diagnostic ignored "-Wunused-function"
#include "pmpc_core.c"
#pragma GCC diagnostic pop

#define CALL(fn) (void)fn(s->arg, s->res, s->iw, s->w, 0)

static const pmpc_real pmpc_theta[3] = PMPC_THETA;
static const pmpc_real pmpc_empty_memory[PMPC_NM] = PMPC_EMPTY_MEMORY;
static const pmpc_real pmpc_dampings[PMPC_NDAMP] = PMPC_DAMPINGS;

static int all_finite(const pmpc_real *v, int n) {
  int i;
  for (i = 0; i < n; ++i)
    if (!isfinite(v[i])) return 0;
  return 1;
}

static void copy(pmpc_real *dst, const pmpc_real *src, int n) {
  memcpy(dst, src, (size_t)n * sizeof(pmpc_real));
}

static pmpc_real as_real(int b) { return b ? (pmpc_real)1 : (pmpc_real)0; }

/* ------------------------------------------------------------------ estimator */
static void est_start(pmpc_state *s, pmpc_real y) {
  pmpc_real i0 = s->u_prev, x[2], p0[4], t_fb;
  s->arg[0] = &y; s->arg[1] = &i0; s->arg[2] = pmpc_theta;
  s->res[0] = x; s->res[1] = p0; s->res[2] = &t_fb;
  CALL(PMPC_FN_EKF_START);
  if (!isfinite(x[0])) x[0] = t_fb;
  copy(s->x, x, 2);
  copy(s->m, pmpc_empty_memory, PMPC_NM);
  copy(s->P, p0, 4);
  memset(s->window, 0, sizeof s->window);
  s->window_count = 0;
  s->gated = 0;
  s->started = 1;
}

static void est_predict(pmpc_state *s, pmpc_real u) {
  pmpc_real *t = s->tmp; /* x_raw[2], m_next[NM], A[4], x_next[2], P_next[4], P_infl[4] */
  pmpc_real *x_raw = t, *m_next = t + 2, *a = m_next + PMPC_NM, *x_next = a + 4;
  pmpc_real *p_next = x_next + 2, *p_infl = p_next + 4;
  s->arg[0] = s->x; s->arg[1] = s->P; s->arg[2] = s->m; s->arg[3] = &u;
  s->arg[4] = pmpc_theta;
  s->res[0] = x_raw; s->res[1] = m_next; s->res[2] = a; s->res[3] = x_next;
  s->res[4] = p_next; s->res[5] = p_infl;
  CALL(PMPC_FN_EKF_PREDICT);
  if (!(all_finite(x_raw, 2) && all_finite(a, 4) && all_finite(m_next, PMPC_NM))) {
    copy(s->P, p_infl, 4);
    return;
  }
  copy(s->x, x_next, 2);
  copy(s->m, m_next, PMPC_NM);
  copy(s->P, p_next, 4);
}

static int est_update(pmpc_state *s, pmpc_real y) {
  pmpc_real *t = s->tmp; /* x_new[2], m_new[NM], P_new[4] */
  pmpc_real *x_new = t, *m_new = t + 2, *p_new = m_new + PMPC_NM;
  pmpc_real y_pred, nu, big_s, over, nis;
  s->arg[0] = s->x; s->arg[1] = s->P; s->arg[2] = s->m; s->arg[3] = &y;
  s->arg[4] = pmpc_theta;
  s->res[0] = &y_pred; s->res[1] = &nu; s->res[2] = &big_s; s->res[3] = &over;
  s->res[4] = x_new; s->res[5] = m_new; s->res[6] = p_new; s->res[7] = &nis;
  CALL(PMPC_FN_EKF_UPDATE);
  if (!isfinite(nu) || over > (pmpc_real)0.5) {
    if (s->gated < PMPC_GATE_LIMIT) s->gated += 1;
    return 0;
  }
  s->gated = 0;
  if (s->window_count == PMPC_W) {
    memmove(s->window, s->window + 1, (size_t)(PMPC_W - 1) * sizeof(pmpc_real));
    s->window[PMPC_W - 1] = nis;
  } else {
    s->window[s->window_count] = nis;
    s->window_count += 1;
  }
  copy(s->x, x_new, 2);
  copy(s->m, m_new, PMPC_NM);
  copy(s->P, p_new, 4);
  return 1;
}

static int est_diverged(pmpc_state *s) {
  if (s->window_count == PMPC_W) {
    pmpc_real count = (pmpc_real)s->window_count, mean;
    s->arg[0] = s->window; s->arg[1] = &count;
    s->res[0] = &mean;
    CALL(PMPC_FN_EKF_NIS_MEAN);
    if (mean > (pmpc_real)PMPC_NIS_LIMIT) return 1;
  }
  if (s->gated >= PMPC_GATE_LIMIT) return 1;
  return !(isfinite(s->x[0]) && isfinite(s->x[1]));
}

/* ------------------------------------------------------------------ plan */
static int first_min(const pmpc_real *v, int n) {
  int i, b = 0;
  for (i = 1; i < n; ++i)
    if (v[i] < v[b]) b = i;
  return b;
}

static void inf_if_not_finite(pmpc_real *v, int n) {
  int i;
  for (i = 0; i < n; ++i)
    if (!isfinite(v[i])) v[i] = (pmpc_real)INFINITY;
}

/* Gauss-Newton from s->u (cost *cost, key *key); returns 0, or -1 on a non-finite step. */
static int gauss_newton(pmpc_state *s, pmpc_real *x0, pmpc_real *m0, int shifted,
                        pmpc_real *cost, pmpc_real *key) {
  int it, k, c, b;
  pmpc_real sh = as_real(shifted);
  for (it = 0; it < PMPC_GN_ITERATIONS; ++it) {
    int improved = 0;
    s->arg[0] = x0; s->arg[1] = m0; s->arg[2] = pmpc_theta; s->arg[3] = s->u;
    s->arg[4] = &s->u_prev; s->arg[5] = s->ref;
    s->res[0] = s->H; s->res[1] = s->g;
    CALL(PMPC_FN_GN_SETUP);
    if (!(all_finite(s->H, PMPC_N * PMPC_N) && all_finite(s->g, PMPC_N))) return -1;
    for (k = 0; k < PMPC_NDAMP; ++k) {
      pmpc_real damping = pmpc_dampings[k], scale, done;
      s->arg[0] = s->H; s->arg[1] = s->g; s->arg[2] = s->u; s->arg[3] = &damping;
      s->res[0] = s->Hd; s->res[1] = s->lo; s->res[2] = s->hi; s->res[3] = s->d;
      s->res[4] = s->act; s->res[5] = &scale; s->res[6] = &done;
      CALL(PMPC_FN_QP_INIT); /* the first active-set iteration included */
      for (c = 0; c < PMPC_QP_CAP; ++c) {
        if (done > (pmpc_real)0.5) break;
        /* in place: the generated function reads every input before it writes */
        copy(s->tmp, s->d, PMPC_N);
        copy(s->tmp + PMPC_N, s->act, PMPC_N);
        s->arg[0] = s->Hd; s->arg[1] = s->g; s->arg[2] = s->lo; s->arg[3] = s->hi;
        s->arg[4] = s->tmp; s->arg[5] = s->tmp + PMPC_N; s->arg[6] = &scale;
        s->res[0] = s->d; s->res[1] = s->act; s->res[2] = &done;
        CALL(PMPC_FN_QP_ITER);
      }
      s->arg[0] = x0; s->arg[1] = m0; s->arg[2] = pmpc_theta; s->arg[3] = s->u;
      s->arg[4] = s->d; s->arg[5] = s->ref; s->arg[6] = &s->u_prev; s->arg[7] = &sh;
      s->res[0] = s->trials; s->res[1] = s->ck; s->res[2] = s->kk;
      CALL(PMPC_FN_TRIAL);
      inf_if_not_finite(s->ck, PMPC_NA);
      b = first_min(s->ck, PMPC_NA);
      if (s->ck[b] < *cost) {
        copy(s->u, s->trials + b * PMPC_N, PMPC_N);
        *cost = s->ck[b];
        *key = s->kk[b];
        improved = 1;
        break;
      }
    }
    if (!improved) break;
  }
  return 0;
}

/* Candidates, then Gauss-Newton from the best starts; the plan in s->best. 0, or -1. */
static int optimise(pmpc_state *s) {
  pmpc_real x0[2], m0[PMPC_NM], u_hold, rank0, best_key = 0, cost, key;
  int order[PMPC_N_STARTS], n_order = 0, i, j, have = 0;
  copy(x0, s->x, 2);
  copy(m0, s->m, PMPC_NM);
  s->arg[0] = x0; s->arg[1] = pmpc_theta;
  s->res[0] = &u_hold;
  CALL(PMPC_FN_HOLD);
  if (!isfinite(u_hold)) u_hold = s->u_prev;
  s->arg[0] = x0; s->arg[1] = m0; s->arg[2] = pmpc_theta; s->arg[3] = s->plan;
  s->arg[4] = &s->u_prev; s->arg[5] = &u_hold; s->arg[6] = s->ref;
  s->res[0] = s->plans; s->res[1] = s->costs; s->res[2] = &rank0;
  CALL(PMPC_FN_CANDIDATES);
  inf_if_not_finite(s->costs, PMPC_K);
  copy(s->rank, s->costs, PMPC_K);
  s->rank[0] = isfinite(s->costs[0]) ? rank0 : (pmpc_real)INFINITY;
  /* the n_starts smallest ranks, ties by index */
  for (j = 0; j < PMPC_N_STARTS && j < PMPC_K; ++j) {
    int b = -1;
    for (i = 0; i < PMPC_K; ++i) {
      int taken = 0, q;
      for (q = 0; q < n_order; ++q)
        if (order[q] == i) taken = 1;
      if (taken) continue;
      if (b < 0 || s->rank[i] < s->rank[b]) b = i;
    }
    order[n_order++] = b;
  }
  s->candidate = -1;
  for (j = 0; j < n_order; ++j) {
    int ix = order[j];
    if (!isfinite(s->costs[ix])) continue;
    copy(s->u, s->plans + ix * PMPC_N, PMPC_N);
    cost = s->costs[ix];
    key = s->rank[ix];
    if (gauss_newton(s, x0, m0, ix == 0, &cost, &key) != 0) return -1;
    if (!have || key < best_key) {
      have = 1;
      best_key = key;
      copy(s->best, s->u, PMPC_N);
      s->candidate = ix;
    }
  }
  return have ? 0 : -1;
}

/* ------------------------------------------------------------------ API */
void pmpc_init(pmpc_state *s) {
  int i;
  memset(s, 0, sizeof *s);
  s->started = 0;
  s->x[0] = s->x[1] = (pmpc_real)NAN;
  copy(s->m, pmpc_empty_memory, PMPC_NM);
  s->u_prev = (pmpc_real)PMPC_HOLD_CURRENT;
  for (i = 0; i < PMPC_N; ++i) s->plan[i] = (pmpc_real)PMPC_HOLD_CURRENT;
  s->cap = (pmpc_real)NAN;
  s->candidate = -1;
  s->healthy = 1;
}

void pmpc_rearm(pmpc_state *s) {
  s->fault = 0;
  s->reject_run = 0;
}

void pmpc_track(pmpc_state *s, double u_applied) {
  pmpc_real u = (pmpc_real)u_applied;
  if (!isfinite(u)) return;
  if (u < (pmpc_real)0) u = (pmpc_real)0;
  if (u > (pmpc_real)PMPC_U_MAX) u = (pmpc_real)PMPC_U_MAX;
  s->u_prev = u;
}

double pmpc_step(pmpc_state *s, double y_in, const double *w) {
  pmpc_real y = (pmpc_real)y_in, u_req, u, req_ok, t_now, t_ok, tripped, fault, trip, cap;
  int valid = isfinite(y) && (pmpc_real)PMPC_Y_MIN <= y && y <= (pmpc_real)PMPC_Y_MAX;
  int healthy = 1, i;
  if (valid) {
    s->reject_run = 0;
  } else if (s->reject_run < PMPC_LATCH_AFTER) {
    s->reject_run += 1;
  }
  if (s->reject_run >= PMPC_LATCH_AFTER) s->fault = 1;
  /* estimate */
  if (!s->started) {
    if (valid) est_start(s, y);
  } else {
    est_predict(s, s->u_prev);
    if (valid) (void)est_update(s, y);
    if (est_diverged(s)) {
      healthy = 0;
      if (valid) est_start(s, y);
    }
  }
  /* plan */
  u_req = s->u_prev;
  s->candidate = -1;
  if (s->started && valid && healthy && !s->fault) {
    pmpc_real last = y; /* the preview with non-finite entries replaced by the last finite */
    for (i = 0; i < PMPC_N; ++i) {
      pmpc_real r = (pmpc_real)w[i + 1];
      if (isfinite(r)) last = r;
      s->ref[i] = last;
    }
    if (optimise(s) != 0) {
      healthy = 0;
    } else if (all_finite(s->best, PMPC_N)) {
      copy(s->plan, s->best, PMPC_N);
      u_req = s->plan[0];
    }
  }
  /* condition */
  req_ok = as_real(isfinite(u_req));
  t_now = s->started ? s->x[0] : (pmpc_real)NAN;
  t_ok = as_real(isfinite(t_now));
  tripped = as_real(s->tripped);
  fault = as_real(s->fault);
  s->arg[0] = &u_req; s->arg[1] = &req_ok; s->arg[2] = &s->u_prev; s->arg[3] = &t_now;
  s->arg[4] = &t_ok; s->arg[5] = &tripped; s->arg[6] = &fault;
  s->res[0] = &u; s->res[1] = &trip; s->res[2] = &cap;
  CALL(PMPC_FN_CONDITION);
  s->tripped = trip > (pmpc_real)0.5;
  s->cap = cap;
  s->plan[0] = u;
  s->u_prev = u;
  s->healthy = healthy;
  return (double)u;
}
