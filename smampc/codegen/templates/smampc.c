/*
 * smampc.c -- the hand-written C API around the CasADi-generated step (see smampc.h).
 *
 * Copied verbatim by smampc.codegen.generate() next to the generated core, which it
 * #includes: smampc_core_fast.c (the typed C of smampc.codegen._emit) where SMAMPC_FAST_CORE
 * is 1 and SMAMPC_NO_FAST_CORE is not defined, else CasADi's smampc_core.c. The whole
 * controller is one translation unit, so the compiler can inline the core into smampc_step()
 * and the library exports only smampc_* symbols.
 *
 * No dynamic memory, no mutable static data: every byte of run-time state is in smampc_state.
 */
#include "smampc.h"

#include <float.h>
#include <math.h>
#include <string.h>

/* The CasADi core, compiled in this translation unit with our types. CasADi's generated
 * function signatures carry parameters (iw, w, mem) that a given graph may not use; that one
 * warning is silenced for the generated file only, everything else stays -Wall -Wextra. */
#define casadi_real smampc_real
#define casadi_int int
#if SMAMPC_FAST_CORE && !defined(SMAMPC_NO_FAST_CORE)
#define SMAMPC_USE_FAST_CORE 1
/* On x86-64 GNU/Linux with gcc the typed core is compiled twice, for baseline x86-64 (SSE2)
 * and for AVX, and the dynamic loader picks the one this CPU runs (target_clones: an ifunc,
 * resolved once). AVX's three-operand encoding needs no register-to-register copies: about
 * a fifth fewer machine instructions per step at -O2. Both clones are the same IEEE
 * operations in the same order (AVX has no fused multiply-add, and C99 does not contract),
 * so they give the same bits. -DSMAMPC_NO_TARGET_CLONES compiles the baseline alone. */
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 6 && defined(__x86_64__) && \
    defined(__ELF__) && defined(__GLIBC__) && !defined(SMAMPC_NO_TARGET_CLONES)
#define SMAMPC_CORE_ATTRIBUTES __attribute__((target_clones("avx", "default")))
#else
#define SMAMPC_CORE_ATTRIBUTES
#endif
/* the step as typed single-assignment C (smampc.codegen._emit): only this core is compiled */
#include "smampc_core_fast.c"
#else
#define SMAMPC_USE_FAST_CORE 0
#if defined(__GNUC__) || defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
#include "smampc_core.c"
#if defined(__GNUC__) || defined(__clang__)
#pragma GCC diagnostic pop
#endif
#endif

#include "smampc_defaults.h" /* smampc_default_p[], smampc_default_x0[] (read-only) */

static int all_finite(const smampc_real *v, int n) {
  int i;
  for (i = 0; i < n; ++i) {
    if (!isfinite(v[i])) return 0;
  }
  return 1;
}

/* The step's own check of its new state: v - v is +0 for every finite entry and NaN for a NaN
 * or an infinity, so the sum of the differences is NaN exactly when some entry is not finite
 * (summing the entries themselves would also flag finite entries whose sum overflows, such as
 * a corrupted history of 1e308 mm, and then differ from Python, which keeps such a state).
 * Eight partial sums keep the chains of dependent additions short (this runs at the end of
 * every sample). */
static int state_finite(const smampc_real *v) {
  smampc_real a0 = 0, a1 = 0, a2 = 0, a3 = 0, a4 = 0, a5 = 0, a6 = 0, a7 = 0;
  int i;
  for (i = 0; i < SMAMPC_NX / 8 * 8; i += 8) {
    a0 += v[i] - v[i];
    a1 += v[i + 1] - v[i + 1];
    a2 += v[i + 2] - v[i + 2];
    a3 += v[i + 3] - v[i + 3];
    a4 += v[i + 4] - v[i + 4];
    a5 += v[i + 5] - v[i + 5];
    a6 += v[i + 6] - v[i + 6];
    a7 += v[i + 7] - v[i + 7];
  }
  for (i = SMAMPC_NX / 8 * 8; i < SMAMPC_NX; ++i) a0 += v[i] - v[i];
  return isfinite(((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7)));
}

#if SMAMPC_TRACE_CARRIED && defined(SMAMPC_X_TR_P_OFFSET) && defined(SMAMPC_X_U_OFFSET) && \
    defined(SMAMPC_X_D_OFFSET)
/* tr_P is a cache of tr(U D Uᵀ) = Σ_j d_j (1 + Σ_(i<j) u_ij²) that every applied update of
 * the step re-derives from the new U and D; a state written from outside could leave it stale
 * until then (held samples carry it). Summed in the order of smampc.adaptive.graph.sync_trace
 * and of the step, so Python, C and the step give the same bits; a value that agrees (within
 * SMAMPC_TRACE_SYNC_RTOL, 0 by default: exactly) is kept as it is. */
static void sync_trace(smampc_real *x) {
  const smampc_real *u = x + SMAMPC_X_U_OFFSET;
  const smampc_real *d = x + SMAMPC_X_D_OFFSET;
  smampc_real t = 0, c, diff;
  int i, j, k = 0;
  for (j = 0; j < SMAMPC_X_D_SIZE; ++j) {
    c = 1;
    for (i = 0; i < j; ++i, ++k) c += u[k] * u[k];
    t += d[j] * c;
  }
  diff = x[SMAMPC_X_TR_P_OFFSET] - t;
  if (!(fabs(diff) <= SMAMPC_TRACE_SYNC_RTOL * fabs(t))) x[SMAMPC_X_TR_P_OFFSET] = t;
}
#else
static void sync_trace(smampc_real *x) { (void)x; }
#endif

/* ------------------------------------------------------------------ state ranges */
/* Index of the first of v[off .. off+n-1] outside [lo, hi] (lo excluded with lo_open, whole
 * numbers only with integer), or -1. A NaN fails every comparison, so it is outside. */
static int range_bad(const smampc_real *v, int off, int n, smampc_real lo, smampc_real hi,
                     int lo_open, int integer) {
  int i;
  for (i = off; i < off + n; ++i) {
    smampc_real a = v[i];
    if (!(a >= lo && a <= hi)) return i;
    if (lo_open && a == lo) return i;
    if (integer && (double)a != floor((double)a)) return i;
  }
  return -1;
}

#define SMAMPC_RANGE(name, lo, hi, lo_open, integer)                                          \
  do {                                                                                       \
    int bad_ = range_bad(x, SMAMPC_X_##name##_OFFSET, SMAMPC_X_##name##_SIZE, (lo), (hi),    \
                         (lo_open), (integer));                                              \
    if (bad_ >= 0) return bad_;                                                              \
  } while (0)

/* Every named field of x inside its physical range (smampc.safety.state_ranges, documented in
 * smampc.h), with the limits p; -1, or the index of the first entry outside. tr_P is checked
 * as it stands (smampc_set_x and smampc_init re-derive it first). */
static int state_bad(const smampc_real *x, const smampc_real *p) {
  smampc_real zero = 0, one = 1;
  smampc_real u_max = (smampc_real)SMAMPC_U_DRIVE_MAX, y_lo = -(smampc_real)FLT_MAX,
              y_hi = (smampc_real)FLT_MAX;
  (void)p;
  (void)zero;
  (void)one;
#ifdef SMAMPC_P_U_MAX_OFFSET
  u_max = p[SMAMPC_P_U_MAX_OFFSET];
#endif
#if defined(SMAMPC_P_Y_MIN_OFFSET) && defined(SMAMPC_P_Y_MAX_OFFSET)
  /* (0 mm: the placeholder of a history no valid sample has filled yet) */
  y_lo = p[SMAMPC_P_Y_MIN_OFFSET] < zero ? p[SMAMPC_P_Y_MIN_OFFSET] : zero;
  y_hi = p[SMAMPC_P_Y_MAX_OFFSET] > zero ? p[SMAMPC_P_Y_MAX_OFFSET] : zero;
#endif
  (void)u_max;
  (void)y_lo;
  (void)y_hi;
#ifdef SMAMPC_X_THETA_OFFSET
  SMAMPC_RANGE(THETA, -(smampc_real)SMAMPC_THETA_ABS_MAX, (smampc_real)SMAMPC_THETA_ABS_MAX, 0, 0);
#endif
#ifdef SMAMPC_X_U_OFFSET
  SMAMPC_RANGE(U, -(smampc_real)SMAMPC_FACTOR_ABS_MAX, (smampc_real)SMAMPC_FACTOR_ABS_MAX, 0, 0);
#endif
#ifdef SMAMPC_X_D_OFFSET
  SMAMPC_RANGE(D, zero, (smampc_real)SMAMPC_D_MAX, 1, 0);
#endif
#ifdef SMAMPC_X_THETA_LAW_OFFSET
  SMAMPC_RANGE(THETA_LAW, -(smampc_real)SMAMPC_THETA_ABS_MAX, (smampc_real)SMAMPC_THETA_ABS_MAX,
               0, 0);
#endif
#ifdef SMAMPC_X_Y_HIST_OFFSET
  SMAMPC_RANGE(Y_HIST, y_lo, y_hi, 0, 0);
#endif
#ifdef SMAMPC_X_DU_HIST_OFFSET
  SMAMPC_RANGE(DU_HIST, -u_max, u_max, 0, 0);
#endif
#ifdef SMAMPC_X_U_PREV_OFFSET
  SMAMPC_RANGE(U_PREV, zero, u_max, 0, 0);
#endif
#ifdef SMAMPC_X_PRIMED_OFFSET
  SMAMPC_RANGE(PRIMED, zero, one, 0, 1);
#endif
#ifdef SMAMPC_X_CLEAN_RUN_OFFSET
  SMAMPC_RANGE(CLEAN_RUN, zero, (smampc_real)SMAMPC_COUNT_MAX, 0, 1);
#endif
#ifdef SMAMPC_X_REJECT_RUN_OFFSET
  SMAMPC_RANGE(REJECT_RUN, zero, (smampc_real)SMAMPC_COUNT_MAX, 0, 1);
#endif
#ifdef SMAMPC_X_FAULT_OFFSET
  SMAMPC_RANGE(FAULT, zero, one, 0, 1);
#endif
#ifdef SMAMPC_X_T_EST_OFFSET
  SMAMPC_RANGE(T_EST, (smampc_real)SMAMPC_T_EST_MIN, (smampc_real)SMAMPC_T_EST_MAX, 0, 0);
#endif
#ifdef SMAMPC_X_TRIPPED_OFFSET
  SMAMPC_RANGE(TRIPPED, zero, one, 0, 1);
#endif
#ifdef SMAMPC_X_TR_P_OFFSET
  SMAMPC_RANGE(TR_P, zero, (smampc_real)SMAMPC_TR_P_MAX, 1, 0);
#endif
#ifdef SMAMPC_X_HOT_TIME_OFFSET
  SMAMPC_RANGE(HOT_TIME, zero, (smampc_real)SMAMPC_COUNT_MAX, 0, 0);
#endif
#ifdef SMAMPC_X_FROZEN_TIME_OFFSET
  SMAMPC_RANGE(FROZEN_TIME, zero, (smampc_real)SMAMPC_COUNT_MAX, 0, 0);
#endif
#ifdef SMAMPC_X_FROZEN_Y_OFFSET
  SMAMPC_RANGE(FROZEN_Y, y_lo, y_hi, 0, 0);
#endif
#ifdef SMAMPC_X_FROZEN_T0_OFFSET
  SMAMPC_RANGE(FROZEN_T0, (smampc_real)(SMAMPC_T_EST_MIN - 1.0), (smampc_real)SMAMPC_T_EST_MAX,
               0, 0);
#endif
#ifdef SMAMPC_X_RULE_OFFSET
  SMAMPC_RANGE(RULE, zero, (smampc_real)SMAMPC_RULE_MAX, 0, 1);
#endif
#ifdef SMAMPC_X_T_EXCESS_OFFSET
  SMAMPC_RANGE(T_EXCESS, zero, (smampc_real)(SMAMPC_T_EST_MAX - SMAMPC_T_EST_MIN), 0, 0);
#endif
  /* the online cooling estimate (present when the settings learn the cooling) */
#ifdef SMAMPC_X_COOL_ENERGY_OFFSET
  SMAMPC_RANGE(COOL_ENERGY, zero, (smampc_real)SMAMPC_COOL_BIG, 0, 0);
#endif
#ifdef SMAMPC_X_COOL_TIME_OFFSET
  SMAMPC_RANGE(COOL_TIME, zero, (smampc_real)SMAMPC_COOL_BIG, 0, 0);
#endif
#ifdef SMAMPC_X_COOL_CONDUCTANCE_OFFSET
  SMAMPC_RANGE(COOL_CONDUCTANCE, (smampc_real)SMAMPC_COOL_G_MIN, (smampc_real)SMAMPC_COOL_G_MAX,
               0, 0);
#endif
#ifdef SMAMPC_X_COOL_Y_LAST_OFFSET
  SMAMPC_RANGE(COOL_Y_LAST, -(smampc_real)SMAMPC_COOL_BIG, (smampc_real)SMAMPC_COOL_BIG, 0, 0);
#endif
#ifdef SMAMPC_X_COOL_FROZEN_RUN_OFFSET
  SMAMPC_RANGE(COOL_FROZEN_RUN, zero, (smampc_real)SMAMPC_COOL_BIG, 0, 0);
#endif
#ifdef SMAMPC_X_COOL_INSIDE_OFFSET
  SMAMPC_RANGE(COOL_INSIDE, zero, one, 0, 1);
#endif
  return -1;
}
#undef SMAMPC_RANGE

int smampc_check_x(const smampc_state *s, const smampc_real *x) {
  if (x == NULL) return 0;
  if (!all_finite(x, SMAMPC_NX)) {
    int i;
    for (i = 0; i < SMAMPC_NX; ++i) {
      if (!isfinite(x[i])) return i;
    }
  }
  return state_bad(x, s != NULL ? s->p : smampc_default_p);
}

/* CRC-32 (IEEE 802.3: reflected polynomial 0xEDB88320, initial value and final XOR
 * 0xFFFFFFFF), bitwise: no table, no static data. */
static uint32_t crc32_update(uint32_t crc, const unsigned char *b, size_t n) {
  size_t i;
  int k;
  for (i = 0; i < n; ++i) {
    crc ^= b[i];
    for (k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return crc;
}

uint32_t smampc_x_crc32(const smampc_real *x) {
  unsigned char head[8];
  uint32_t crc = 0xFFFFFFFFu, nx = (uint32_t)SMAMPC_NX, rs = (uint32_t)sizeof(smampc_real);
  int i;
  if (x == NULL) return 0u;
  for (i = 0; i < 4; ++i) {
    head[i] = (unsigned char)((nx >> (8 * i)) & 0xFFu);
    head[4 + i] = (unsigned char)((rs >> (8 * i)) & 0xFFu);
  }
  crc = crc32_update(crc, head, sizeof head);
  crc = crc32_update(crc, (const unsigned char *)x, SMAMPC_NX * sizeof(smampc_real));
  return crc ^ 0xFFFFFFFFu;
}

/* The run-time parameters: finite, and limits that make sense (as AdaptiveGpcSettings
 * checks them in Python): 0 <= u_min < u_max (the drive can only heat; a negative current
 * would heat the wire past the thermal cap, which bounds the command from above),
 * du_max > 0, y_min < y_max. */
static int params_ok(const smampc_real *p) {
  if (!all_finite(p, SMAMPC_NP)) return 0;
#if defined(SMAMPC_P_U_MIN_OFFSET) && defined(SMAMPC_P_U_MAX_OFFSET)
  if (!(p[SMAMPC_P_U_MIN_OFFSET] >= (smampc_real)0)) return 0;
  if (!(p[SMAMPC_P_U_MIN_OFFSET] < p[SMAMPC_P_U_MAX_OFFSET])) return 0;
  if (!(p[SMAMPC_P_U_MAX_OFFSET] <= (smampc_real)SMAMPC_U_DRIVE_MAX)) return 0;
#endif
#ifdef SMAMPC_P_DU_MAX_OFFSET
  if (!(p[SMAMPC_P_DU_MAX_OFFSET] > (smampc_real)0)) return 0;
#endif
#if defined(SMAMPC_P_Y_MIN_OFFSET) && defined(SMAMPC_P_Y_MAX_OFFSET)
  if (!(p[SMAMPC_P_Y_MIN_OFFSET] < p[SMAMPC_P_Y_MAX_OFFSET])) return 0;
#endif
#ifdef SMAMPC_P_DT_OFFSET
  if (!(p[SMAMPC_P_DT_OFFSET] > (smampc_real)0)) return 0; /* the nominal period */
#endif
  return 1;
}

void smampc_config_default(smampc_config *c) {
  if (c == NULL) return;
  memcpy(c->p, smampc_default_p, sizeof c->p);
  memcpy(c->x0, smampc_default_x0, sizeof c->x0);
}

int smampc_init(smampc_state *s, const smampc_config *c) {
  smampc_config d;
  int rc = SMAMPC_OK;
  if (s == NULL) return SMAMPC_E_NULL;
  memset(s, 0, sizeof *s);
  smampc_config_default(&d);
  if (c != NULL) {
    if (params_ok(c->p) && all_finite(c->x0, SMAMPC_NX)) {
      memcpy(s->x[0], c->x0, sizeof s->x[0]);
      sync_trace(s->x[0]);
      if (state_bad(s->x[0], c->p) < 0) {
        d = *c;
      } else {
        rc = SMAMPC_E_STATE;
      }
    } else {
      rc = SMAMPC_E_CONFIG;
    }
  }
  memcpy(s->p, d.p, sizeof s->p);
  memcpy(s->x[0], d.x0, sizeof s->x[0]);
  sync_trace(s->x[0]);
  s->cur = 0;
  s->status = rc;
  /* the event log is empty (memset above); a fault latched in x0 is not an event */
#ifdef SMAMPC_X_FAULT_OFFSET
  s->fault_seen = s->x[0][SMAMPC_X_FAULT_OFFSET] > (smampc_real)0.5;
#endif
  return rc;
}

/* ------------------------------------------------------------------ event log */
static void log_event(smampc_state *s, int kind, smampc_real value) {
  smampc_event *e = &s->events[s->n_events % (unsigned long)SMAMPC_EVENT_LOG_SIZE];
  e->step = s->n_steps;
  e->kind = kind;
  e->value = value;
  s->n_events++;
}

/* The events of a committed step: s->diag is this step's, x_next its next state, u its
 * command. Called before n_steps is advanced, so the events carry this sample's index. */
static void log_step_events(smampc_state *s, const smampc_real *x_next, smampc_real u) {
  int fault = s->fault_seen;
  (void)x_next;
  (void)u;
#ifdef SMAMPC_DIAG_MEASUREMENT_OK_OFFSET
  if (!(s->diag[SMAMPC_DIAG_MEASUREMENT_OK_OFFSET] > (smampc_real)0.5)) {
    log_event(s, SMAMPC_EV_MEASUREMENT_REJECTED, s->y);
  }
#endif
#if defined(SMAMPC_DIAG_FAULT_OFFSET)
  fault = s->diag[SMAMPC_DIAG_FAULT_OFFSET] > (smampc_real)0.5;
#elif defined(SMAMPC_X_FAULT_OFFSET)
  fault = x_next[SMAMPC_X_FAULT_OFFSET] > (smampc_real)0.5;
#endif
  if (fault && !s->fault_seen) log_event(s, SMAMPC_EV_FAULT_LATCHED, s->y);
  if (!fault && s->fault_seen) log_event(s, SMAMPC_EV_FAULT_CLEARED, (smampc_real)0);
  s->fault_seen = fault;
#ifdef SMAMPC_DIAG_MODEL_OK_OFFSET
  if (!(s->diag[SMAMPC_DIAG_MODEL_OK_OFFSET] > (smampc_real)0.5)) {
#ifdef SMAMPC_DIAG_DC_GAIN_OFFSET
    log_event(s, SMAMPC_EV_MODEL_REJECTED, s->diag[SMAMPC_DIAG_DC_GAIN_OFFSET]);
#else
    log_event(s, SMAMPC_EV_MODEL_REJECTED, (smampc_real)0);
#endif
  }
#endif
#ifdef SMAMPC_DIAG_QP_FALLBACK_OFFSET
  if (s->diag[SMAMPC_DIAG_QP_FALLBACK_OFFSET] > (smampc_real)0) {
    log_event(s, SMAMPC_EV_QP_FALLBACK, s->diag[SMAMPC_DIAG_QP_FALLBACK_OFFSET]);
  }
#endif
#ifdef SMAMPC_DIAG_U_REQUEST_OFFSET
  if (s->diag[SMAMPC_DIAG_U_REQUEST_OFFSET] != u) {
    log_event(s, SMAMPC_EV_COMMAND_LIMITED, s->diag[SMAMPC_DIAG_U_REQUEST_OFFSET]);
  }
#endif
}

int smampc_rearm(smampc_state *s) {
  if (s == NULL) return SMAMPC_E_NULL;
#ifdef SMAMPC_X_FAULT_OFFSET
  s->x[s->cur][SMAMPC_X_FAULT_OFFSET] = (smampc_real)0;
#ifdef SMAMPC_X_REJECT_RUN_OFFSET
  s->x[s->cur][SMAMPC_X_REJECT_RUN_OFFSET] = (smampc_real)0;
#endif
#ifdef SMAMPC_X_RULE_OFFSET /* the plausibility timers restart, as AdaptiveGpc.rearm */
  s->x[s->cur][SMAMPC_X_RULE_OFFSET] = (smampc_real)0;
  s->x[s->cur][SMAMPC_X_HOT_TIME_OFFSET] = (smampc_real)0;
  s->x[s->cur][SMAMPC_X_FROZEN_TIME_OFFSET] = (smampc_real)0;
  s->x[s->cur][SMAMPC_X_FROZEN_Y_OFFSET] = (smampc_real)0; /* adaptive._NO_RUN_Y */
#endif
  if (s->fault_seen) log_event(s, SMAMPC_EV_FAULT_CLEARED, (smampc_real)0);
  s->fault_seen = 0;
  return SMAMPC_OK;
#else
  return SMAMPC_E_CONFIG;
#endif
}

unsigned long smampc_event_count(const smampc_state *s) { return s == NULL ? 0UL : s->n_events; }

int smampc_event_get(const smampc_state *s, unsigned long i, smampc_event *out) {
  unsigned long kept, first;
  if (s == NULL || out == NULL) return SMAMPC_E_NULL;
  kept = (unsigned long)SMAMPC_EVENT_LOG_SIZE;
  if (s->n_events < kept) kept = s->n_events;
  if (i >= kept) return SMAMPC_E_RANGE;
  first = s->n_events - kept; /* number of the oldest retained event */
  *out = s->events[(first + i) % (unsigned long)SMAMPC_EVENT_LOG_SIZE];
  return SMAMPC_OK;
}

int smampc_event_log_size(void) { return SMAMPC_EVENT_LOG_SIZE; }

size_t smampc_event_size(void) { return sizeof(smampc_event); }

/* ------------------------------------------------------------------ box-constrained QP */
#if SMAMPC_DOUBLE
#define SMAMPC_EPS 2.220446049250313e-16
#else
#define SMAMPC_EPS 1.1920929e-07f
#endif

/* Solve H_FF v_F = -g_F - H_FW v_W over the free set F (st[i] == 0); the fixed entries of
 * vnew are copied from v. Returns 0, or -1 when a pivot is not positive and finite. */
static int solve_free(int n, const smampc_real *H, const smampc_real *g, const smampc_real *v,
                      const int *st, smampc_real *L, smampc_real *rhs, int *idx,
                      smampc_real *vnew) {
  int m = 0, a, b, c, i, j;
  for (i = 0; i < n; ++i) {
    vnew[i] = v[i];
    if (st[i] == 0) idx[m++] = i;
  }
  for (a = 0; a < m; ++a) {
    smampc_real r = -g[idx[a]];
    for (j = 0; j < n; ++j) {
      if (st[j] != 0) r -= H[idx[a] + j * n] * v[j];
    }
    rhs[a] = r;
    for (b = 0; b <= a; ++b) L[a + b * m] = H[idx[a] + idx[b] * n];
  }
  /* Cholesky L L' of the free block, lower triangle, in place */
  for (b = 0; b < m; ++b) {
    smampc_real d = L[b + b * m];
    for (c = 0; c < b; ++c) d -= L[b + c * m] * L[b + c * m];
    if (!(d > 0) || !isfinite(d)) return -1;
    d = (smampc_real)sqrt(d);
    L[b + b * m] = d;
    for (a = b + 1; a < m; ++a) {
      smampc_real t = L[a + b * m];
      for (c = 0; c < b; ++c) t -= L[a + c * m] * L[b + c * m];
      L[a + b * m] = t / d;
    }
  }
  for (a = 0; a < m; ++a) { /* forward: L z = rhs */
    smampc_real t = rhs[a];
    for (c = 0; c < a; ++c) t -= L[a + c * m] * rhs[c];
    rhs[a] = t / L[a + a * m];
  }
  for (a = m - 1; a >= 0; --a) { /* backward: L' v_F = z */
    smampc_real t = rhs[a];
    for (c = a + 1; c < m; ++c) t -= L[c + a * m] * rhs[c];
    rhs[a] = t / L[a + a * m];
  }
  for (a = 0; a < m; ++a) {
    if (!isfinite(rhs[a])) return -1;
    vnew[idx[a]] = rhs[a];
  }
  return 0;
}

int smampc_box_qp(int n, const smampc_real *H, const smampc_real *g, const smampc_real *lb,
                  const smampc_real *ub, int max_iter, smampc_real *v, smampc_real *work,
                  int *iw, int *iterations) {
  smampc_real *L = work, *rhs = work + n * n, *vnew = rhs + n, *grad = vnew + n;
  int *st = iw, *idx = iw + n;
  int i, j, it = 1;
  if (iterations != NULL) *iterations = 0;
  for (i = 0; i < n; ++i) {
    if (!(lb[i] <= ub[i])) return SMAMPC_QP_BAD_BOUNDS;
    st[i] = 0;
    v[i] = (smampc_real)0;
  }
  /* iteration 1: the unconstrained minimiser, clipped onto the box (a feasible start); the
   * clipped variables form the first working set */
  if (solve_free(n, H, g, v, st, L, rhs, idx, vnew) != 0) return SMAMPC_QP_NOT_PD;
  for (i = 0; i < n; ++i) {
    if (vnew[i] < lb[i]) {
      v[i] = lb[i];
      st[i] = -1;
    } else if (vnew[i] > ub[i]) {
      v[i] = ub[i];
      st[i] = 1;
    } else {
      v[i] = vnew[i];
    }
  }
  for (i = 0; i < n; ++i) {
    if (st[i] != 0) break;
  }
  if (i == n) { /* the unconstrained minimiser is inside the box */
    if (iterations != NULL) *iterations = it;
    return SMAMPC_QP_SOLVED;
  }
  for (;;) {
    smampc_real worst = 0, gmax = 0, alpha = 1;
    int drop = -1, block = -1, side = 0;
    if (it >= max_iter) {
      if (iterations != NULL) *iterations = it;
      return SMAMPC_QP_MAX_ITER_HIT;
    }
    ++it;
    /* minimiser with the working set fixed at its bounds */
    if (solve_free(n, H, g, v, st, L, rhs, idx, vnew) != 0) return SMAMPC_QP_NOT_PD;
    /* step toward it; stop at the first bound it crosses (ratio test) */
    for (i = 0; i < n; ++i) {
      smampc_real d = vnew[i] - v[i], t;
      if (st[i] != 0) continue;
      if (d < 0 && vnew[i] < lb[i]) {
        t = (lb[i] - v[i]) / d;
        if (t < alpha) {
          alpha = t;
          block = i;
          side = -1;
        }
      } else if (d > 0 && vnew[i] > ub[i]) {
        t = (ub[i] - v[i]) / d;
        if (t < alpha) {
          alpha = t;
          block = i;
          side = 1;
        }
      }
    }
    if (alpha < 0) alpha = 0;
    for (i = 0; i < n; ++i) {
      if (st[i] != 0) continue;
      v[i] = block < 0 ? vnew[i] : v[i] + alpha * (vnew[i] - v[i]);
      if (v[i] < lb[i]) v[i] = lb[i]; /* rounding never leaves the box */
      if (v[i] > ub[i]) v[i] = ub[i];
    }
    if (block >= 0) { /* a new active bound */
      v[block] = side < 0 ? lb[block] : ub[block];
      st[block] = side;
      continue;
    }
    /* stationary on the free set: multipliers of the working set, grad_i >= 0 at a lower
     * bound and <= 0 at an upper bound; release the most negative one */
    for (i = 0; i < n; ++i) {
      smampc_real t = g[i];
      for (j = 0; j < n; ++j) t += H[i + j * n] * v[j];
      grad[i] = t;
      if (fabs(t) > gmax) gmax = (smampc_real)fabs(t);
    }
    for (i = 0; i < n; ++i) {
      smampc_real mu = st[i] < 0 ? grad[i] : -grad[i];
      if (st[i] != 0 && mu < worst) {
        worst = mu;
        drop = i;
      }
    }
    if (drop < 0 || worst >= -(smampc_real)1e3 * SMAMPC_EPS * (1 + gmax)) break;
    st[drop] = 0;
  }
  if (iterations != NULL) *iterations = it;
  return SMAMPC_QP_SOLVED;
}

#if SMAMPC_CONSTRAINED
/* Python's ConstrainedGpc._clip: the increment to +-du_max, then u to [u_min, u_max]. */
static smampc_real clip_du(const smampc_state *s, smampc_real du, smampc_real up) {
  smampc_real dmax = s->p[SMAMPC_P_DU_MAX_OFFSET], u;
  if (du > dmax) du = dmax;
  if (du < -dmax) du = -dmax;
  u = up + du;
  if (u < s->p[SMAMPC_P_U_MIN_OFFSET]) u = s->p[SMAMPC_P_U_MIN_OFFSET];
  if (u > s->p[SMAMPC_P_U_MAX_OFFSET]) u = s->p[SMAMPC_P_U_MAX_OFFSET];
  return u - up;
}

/* pre -> (QP | fallback chain) -> post; the same sequence as AdaptiveGpc._step_qp. */
static int constrained_core(smampc_state *s, smampc_real *u, int next) {
  smampc_real du = 0, up, status = 0, fallback = 0, iters = 0;
  int rc, i, valid, fault;
  /* smampc_core_pre(x, y, w, p) -> (x_mid, gate, y_used, H, g, du_cf, diag) */
  s->arg[0] = s->x[s->cur];
  s->arg[1] = &s->y;
  s->arg[2] = s->w;
  s->arg[3] = s->p_run;
  s->res[0] = s->x_mid;
  s->res[1] = s->gate;
  s->res[2] = &s->y_used;
  s->res[3] = s->qp_h;
  s->res[4] = s->qp_g;
  s->res[5] = &s->du_cf;
  s->res[6] = s->diag;
  rc = smampc_core_pre(s->arg, s->res, s->iw, s->work, 0);
  if (rc != 0) return rc;
  valid = s->gate[0] > (smampc_real)0.5;
  fault = s->gate[1] > (smampc_real)0.5;
  up = s->x_mid[SMAMPC_X_U_PREV_OFFSET];
  if (valid && !fault) {
    int st = 0, n_it = 0;
    int ok = all_finite(s->qp_h, SMAMPC_NU * SMAMPC_NU) && all_finite(s->qp_g, SMAMPC_NU) &&
             isfinite(up);
    for (i = 0; i < SMAMPC_NU; ++i) {
      s->qp_lb[i] = s->p[SMAMPC_P_U_MIN_OFFSET];
      s->qp_ub[i] = s->p[SMAMPC_P_U_MAX_OFFSET];
    }
    if (ok) {
      st = smampc_box_qp(SMAMPC_NU, s->qp_h, s->qp_g, s->qp_lb, s->qp_ub, SMAMPC_QP_MAX_ITER,
                         s->qp_v, s->qp_work, s->qp_iw, &n_it);
      status = (smampc_real)st;
      iters = (smampc_real)n_it;
      ok = st == SMAMPC_QP_SOLVED && all_finite(s->qp_v, SMAMPC_NU);
    }
    if (ok) {
      for (i = 0; i < SMAMPC_NU; ++i) s->qp_plan[i] = s->qp_v[i] - (i ? s->qp_v[i - 1] : up);
      s->qp_plan_age = 0;
      s->qp_have_plan = 1;
      du = clip_du(s, s->qp_plan[0], up);
    } else { /* fallback chain: clipped closed form -> previous plan shifted -> zero current */
      s->qp_plan_age++;
      if (isfinite(s->du_cf)) {
        fallback = 1;
        du = clip_du(s, s->du_cf, up);
      } else if (s->qp_have_plan && s->qp_plan_age < SMAMPC_NU) {
        fallback = 2;
        du = clip_du(s, s->qp_plan[s->qp_plan_age], up);
      } else {
        fallback = 3;
        du = -up;
      }
    }
  }
  /* smampc_core_post(x_mid, du, gate, y_used, p) -> (u, x_next) */
  s->arg[0] = s->x_mid;
  s->arg[1] = &du;
  s->arg[2] = s->gate;
  s->arg[3] = &s->y_used;
  s->arg[4] = s->p_run;
  s->res[0] = u;
  s->res[1] = s->x[next];
  rc = smampc_core_post(s->arg, s->res, s->iw, s->work, 0);
  if (rc != 0) return rc;
  s->diag[SMAMPC_DIAG_DU_LAW_OFFSET] = du;
  s->diag[SMAMPC_DIAG_U_REQUEST_OFFSET] = valid ? up + du : up;
  s->diag[SMAMPC_DIAG_RLS_UPDATED_OFFSET] =
      isnan(s->diag[SMAMPC_DIAG_PREDICTION_ERROR_OFFSET]) ? (smampc_real)0 : (smampc_real)1;
  s->diag[SMAMPC_DIAG_QP_STATUS_OFFSET] = status;
  s->diag[SMAMPC_DIAG_QP_FALLBACK_OFFSET] = fallback;
  s->diag[SMAMPC_DIAG_QP_ITERATIONS_OFFSET] = iters;
  return 0;
}
#endif

/* One sample with s->p_run (the parameters of this step, measured elapsed time included). */
static smampc_real step_run(smampc_state *s, smampc_real y, const smampc_real *w_future) {
  smampc_real u;
  int next, rc;
  if (w_future != NULL && SMAMPC_NW > 0) {
    memcpy(s->w, w_future, SMAMPC_NW * sizeof(smampc_real));
  }
  next = 1 - s->cur;
  s->y = y;
  u = (smampc_real)0;
#if SMAMPC_CONSTRAINED
  rc = constrained_core(s, &u, next);
#else
  /* smampc_core(x, y, w, p) -> (u, x_next, diag) */
  s->arg[0] = s->x[s->cur];
  s->arg[1] = &s->y;
  s->arg[2] = s->w;
  s->arg[3] = s->p_run;
  s->res[0] = &u;
  s->res[1] = s->x[next];
  s->res[2] = s->diag;
#if SMAMPC_USE_FAST_CORE
  /* the same Function emitted as typed C by smampc.codegen._emit (bit-identical results) */
  rc = smampc_core_fast(s->arg, s->res);
#else
  rc = smampc_core(s->arg, s->res, s->iw, s->work, 0);
#endif
#endif
  if (rc != 0) {
    s->status = SMAMPC_E_CORE;
    s->u = (smampc_real)0;
    log_event(s, SMAMPC_EV_CORE_ERROR, (smampc_real)rc);
    return s->u;
  }
  if (!isfinite(u) || !state_finite(s->x[next])) {
    s->status = SMAMPC_E_NONFINITE;
    s->u = (smampc_real)0;
    log_event(s, SMAMPC_EV_NONFINITE, (smampc_real)0);
    return s->u;
  }
  log_step_events(s, s->x[next], u);
  s->cur = next;
  s->status = SMAMPC_OK;
  s->n_steps++;
  s->u = u;
  return u;
}

smampc_real smampc_step_native(smampc_state *s, smampc_real y, const smampc_real *w_future) {
  if (s == NULL) return (smampc_real)0;
  memcpy(s->p_run, s->p, sizeof s->p_run); /* the nominal period as the elapsed time */
  return step_run(s, y, w_future);
}

smampc_real smampc_step_native_dt(smampc_state *s, smampc_real y, const smampc_real *w_future,
                                  smampc_real dt_s) {
  if (s == NULL) return (smampc_real)0;
  memcpy(s->p_run, s->p, sizeof s->p_run);
#ifdef SMAMPC_P_DT_OFFSET
  s->p_run[SMAMPC_P_DT_OFFSET] = dt_s; /* any value: the step latches a fault on a bad one */
#else
  (void)dt_s;
#endif
  return step_run(s, y, w_future);
}

/* ------------------------------------------------------------------ restart (thermal) */
#if SMAMPC_THERMAL && defined(SMAMPC_X_T_EST_OFFSET)
/* e^(-x) from + and * only, as smampc.safety.protection.exp_neg: x clipped to [0, 40] (NaN -> 0),
 * scaled by 2^-8, degree-12 Taylor polynomial (Horner), squared 8 times; coefficients
 * (-1)^k / k! correctly rounded as Python's (-1.0)**k / math.factorial(k). */
static double exp_neg(double x) {
  double c[13], f = 1, y, acc;
  int k;
  c[0] = 1.0;
  for (k = 1; k <= 12; ++k) {
    f *= (double)k; /* k! is exact in double for k <= 18 */
    c[k] = (k % 2 ? -1.0 : 1.0) / f;
  }
  x = x > 0.0 ? x : 0.0;
  x = x < 40.0 ? x : 40.0;
  y = x * (1.0 / 256);
  acc = c[12];
  for (k = 11; k >= 0; --k) acc = c[k] + y * acc;
  for (k = 0; k < 8; ++k) acc = acc * acc;
  return acc;
}

/* The estimate starts at temp (deg C), excess K of it the worst case's assumption
 * (smampc.safety.start_excess), as AdaptiveGpc's _set_temperature: the trip latch as the
 * estimate says, the plausibility timers from the estimate without the excess. */
static void start_estimate(smampc_real *x, double temp, double excess) {
  x[SMAMPC_X_T_EST_OFFSET] = (smampc_real)temp;
#ifdef SMAMPC_X_TRIPPED_OFFSET
  x[SMAMPC_X_TRIPPED_OFFSET] = (smampc_real)(temp >= SMAMPC_THERMAL_T_TRIP ? 1 : 0);
#endif
#ifdef SMAMPC_X_T_EXCESS_OFFSET
  x[SMAMPC_X_T_EXCESS_OFFSET] = (smampc_real)excess;
#endif
#ifdef SMAMPC_X_FROZEN_T0_OFFSET
  x[SMAMPC_X_FROZEN_T0_OFFSET] = (smampc_real)(temp - excess);
#endif
#ifdef SMAMPC_X_HOT_TIME_OFFSET
  x[SMAMPC_X_HOT_TIME_OFFSET] = (smampc_real)0;
#endif
  (void)excess;
}

int smampc_set_temperature(smampc_state *s, double t, double age_s) {
  double temp;
  if (s == NULL) return SMAMPC_E_NULL;
  if (!(t > -273.15 && t < 1000.0) || !(age_s >= 0.0)) return SMAMPC_E_CONFIG;
  /* smampc.safety.protection.start_temperature: cooled at zero current over the age */
  temp = SMAMPC_THERMAL_T_AMB + (t - SMAMPC_THERMAL_T_AMB) * exp_neg(age_s * SMAMPC_THERMAL_INV_TAU);
  start_estimate(s->x[s->cur], temp, 0.0); /* measured or persisted: no assumed excess */
  return SMAMPC_OK;
}

int smampc_set_history(smampc_state *s, double current, double duration_s) {
  smampc_real *x;
  double t_ss, decay, temp, excess;
  if (s == NULL) return SMAMPC_E_NULL;
  if (!(current >= 0.0 && current <= SMAMPC_U_DRIVE_MAX) || !(duration_s >= 0.0))
    return SMAMPC_E_CONFIG;
  /* smampc.safety.protection.start_temperature / start_excess with a history: the worst case
   * advanced over the duration at the current (inf: the steady state) */
  t_ss = SMAMPC_THERMAL_T_AMB + current * current * SMAMPC_THERMAL_HEATING_GAIN;
  decay = exp_neg(duration_s * SMAMPC_THERMAL_INV_TAU);
  temp = t_ss + (SMAMPC_THERMAL_T_TRIP - t_ss) * decay;
  excess = SMAMPC_THERMAL_T_TRIP - SMAMPC_THERMAL_T_AMB;
  excess = excess > 0.0 ? excess : 0.0;
  excess = isinf(duration_s) ? 0.0 : excess * decay;
  x = s->x[s->cur];
  start_estimate(x, temp, excess);
  (void)x;
#if defined(SMAMPC_X_U_PREV_OFFSET) && defined(SMAMPC_P_U_MIN_OFFSET) && \
    defined(SMAMPC_P_U_MAX_OFFSET)
  { /* the last applied command is that current, inside the limits (AdaptiveGpc.reset) */
    double u = current, lo = (double)s->p[SMAMPC_P_U_MIN_OFFSET];
    double hi = (double)s->p[SMAMPC_P_U_MAX_OFFSET];
    u = u > lo ? u : lo;
    x[SMAMPC_X_U_PREV_OFFSET] = (smampc_real)(u < hi ? u : hi);
  }
#endif
  return SMAMPC_OK;
}

static unsigned long crc32_ieee(const unsigned char *p, int n) {
  unsigned long c = 0xFFFFFFFFUL;
  int i, k;
  for (i = 0; i < n; ++i) {
    c ^= (unsigned long)p[i];
    for (k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320UL & (0UL - (c & 1UL)));
  }
  return (c ^ 0xFFFFFFFFUL) & 0xFFFFFFFFUL;
}

/* little-endian bytes of a double / u32, whatever the host's byte order */
static void put_f64(unsigned char *b, double v) {
  const unsigned int one = 1;
  unsigned char t[8];
  int i, le = *(const unsigned char *)&one == 1;
  memcpy(t, &v, 8);
  for (i = 0; i < 8; ++i) b[i] = le ? t[i] : t[7 - i];
}

static double get_f64(const unsigned char *b) {
  const unsigned int one = 1;
  unsigned char t[8];
  double v;
  int i, le = *(const unsigned char *)&one == 1;
  for (i = 0; i < 8; ++i) t[i] = le ? b[i] : b[7 - i];
  memcpy(&v, t, 8);
  return v;
}

int smampc_thermal_save(const smampc_state *s, double now_s, unsigned char *out) {
  unsigned long crc;
  int i;
  if (s == NULL || out == NULL) return SMAMPC_E_NULL;
  if (!isfinite(now_s)) return SMAMPC_E_CONFIG;
  memcpy(out, "SMAT", 4);
  out[4] = 1; /* version, u16 little endian */
  out[5] = 0;
  out[6] = 0; /* reserved */
  out[7] = 0;
  put_f64(out + 8, (double)s->x[s->cur][SMAMPC_X_T_EST_OFFSET]);
  put_f64(out + 16, now_s);
  crc = crc32_ieee(out, 24);
  for (i = 0; i < 4; ++i) out[24 + i] = (unsigned char)((crc >> (8 * i)) & 0xFFUL);
  return SMAMPC_OK;
}

int smampc_thermal_restore(smampc_state *s, const unsigned char *rec, double now_s,
                           double max_age_s) {
  unsigned long crc = 0;
  double temp, age;
  int i;
  if (s == NULL || rec == NULL) return SMAMPC_E_NULL;
  for (i = 0; i < 4; ++i) crc |= (unsigned long)rec[24 + i] << (8 * i);
  if (crc != crc32_ieee(rec, 24) || memcmp(rec, "SMAT", 4) != 0 || rec[4] != 1 || rec[5] != 0)
    return SMAMPC_E_RANGE;
  temp = get_f64(rec + 8);
  age = now_s - get_f64(rec + 16);
  if (!(temp > -273.15 && temp < 1000.0) || !(age >= 0.0 && age <= max_age_s))
    return SMAMPC_E_RANGE;
  return smampc_set_temperature(s, temp, age) == SMAMPC_OK ? SMAMPC_OK : SMAMPC_E_RANGE;
}
#else
int smampc_set_history(smampc_state *s, double current, double duration_s) {
  (void)current;
  (void)duration_s;
  return s == NULL ? SMAMPC_E_NULL : SMAMPC_E_CONFIG;
}
int smampc_set_temperature(smampc_state *s, double t, double age_s) {
  (void)t;
  (void)age_s;
  return s == NULL ? SMAMPC_E_NULL : SMAMPC_E_CONFIG;
}
int smampc_thermal_save(const smampc_state *s, double now_s, unsigned char *out) {
  (void)now_s;
  return (s == NULL || out == NULL) ? SMAMPC_E_NULL : SMAMPC_E_CONFIG;
}
int smampc_thermal_restore(smampc_state *s, const unsigned char *rec, double now_s,
                           double max_age_s) {
  (void)now_s;
  (void)max_age_s;
  return (s == NULL || rec == NULL) ? SMAMPC_E_NULL : SMAMPC_E_RANGE;
}
#endif

#if !SMAMPC_DOUBLE
/* double -> float without undefined behaviour: C99 leaves the conversion of a value outside
 * the float range undefined, so those saturate to +-infinity explicitly (and are then rejected
 * by the measurement validation like any infinity); NaN stays NaN. */
static smampc_real to_real(double v) {
  if (v > FLT_MAX) return (smampc_real)HUGE_VALF;
  if (v < -FLT_MAX) return (smampc_real)-HUGE_VALF;
  return (smampc_real)v;
}
#endif

double smampc_step(smampc_state *s, double y, const double *w_future) {
#if SMAMPC_DOUBLE
  return smampc_step_native(s, y, w_future);
#else
  int i;
  if (s == NULL) return 0.0;
  if (w_future != NULL) {
    for (i = 0; i < SMAMPC_NW; ++i) s->w[i] = to_real(w_future[i]);
  }
  return (double)smampc_step_native(s, to_real(y), NULL);
#endif
}

double smampc_step_dt(smampc_state *s, double y, const double *w_future, double dt_s) {
#if SMAMPC_DOUBLE
  return smampc_step_native_dt(s, y, w_future, dt_s);
#else
  int i;
  if (s == NULL) return 0.0;
  if (w_future != NULL) {
    for (i = 0; i < SMAMPC_NW; ++i) s->w[i] = to_real(w_future[i]);
  }
  return (double)smampc_step_native_dt(s, to_real(y), NULL, to_real(dt_s));
#endif
}

const smampc_real *smampc_x(const smampc_state *s) { return s == NULL ? NULL : s->x[s->cur]; }

int smampc_set_x(smampc_state *s, const smampc_real *x) {
  int next;
  if (s == NULL || x == NULL) return SMAMPC_E_NULL;
  if (!all_finite(x, SMAMPC_NX)) return SMAMPC_E_CONFIG;
  /* into the idle buffer: a refused state leaves the current one untouched */
  next = 1 - s->cur;
  memcpy(s->x[next], x, SMAMPC_NX * sizeof(smampc_real));
  sync_trace(s->x[next]);
  if (state_bad(s->x[next], s->p) >= 0) return SMAMPC_E_STATE;
  s->cur = next;
  return SMAMPC_OK;
}

int smampc_restore_x(smampc_state *s, const smampc_real *x, uint32_t crc) {
  if (s == NULL || x == NULL) return SMAMPC_E_NULL;
  if (smampc_x_crc32(x) != crc) return SMAMPC_E_CHECKSUM;
  return smampc_set_x(s, x);
}

int smampc_set_p(smampc_state *s, const smampc_real *p) {
  if (s == NULL || p == NULL) return SMAMPC_E_NULL;
  if (!params_ok(p)) return SMAMPC_E_CONFIG;
  memcpy(s->p, p, SMAMPC_NP * sizeof(smampc_real));
  return SMAMPC_OK;
}

const smampc_real *smampc_diag(const smampc_state *s) { return s == NULL ? NULL : s->diag; }

const smampc_real *smampc_p(const smampc_state *s) { return s == NULL ? NULL : s->p; }

int smampc_status(const smampc_state *s) { return s == NULL ? SMAMPC_E_NULL : s->status; }

size_t smampc_state_size(void) { return sizeof(smampc_state); }

size_t smampc_config_size(void) { return sizeof(smampc_config); }

int smampc_real_size(void) { return (int)sizeof(smampc_real); }

int smampc_sizes(int *nx, int *nw, int *np, int *nd) {
  if (nx) *nx = SMAMPC_NX;
  if (nw) *nw = SMAMPC_NW;
  if (np) *np = SMAMPC_NP;
  if (nd) *nd = SMAMPC_ND;
  return 0;
}
