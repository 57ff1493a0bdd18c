/*
 * smampc.c -- the hand-written C API around the CasADi-generated step (see smampc.h).
 *
 * Copied verbatim by smampc.codegen.generate() next to the generated smampc_core.c, which it
 * #includes: the whole controller is one translation unit, so the compiler can inline the core
 * into smampc_step() and the library exports only smampc_* symbols.
 *
 * No dynamic memory, no mutable static data: every byte of run-time state is in smampc_state.
 */
#include "smampc.h"

#include <math.h>
#include <string.h>

/* The CasADi core, compiled in this translation unit with our types. CasADi's generated
 * function signatures carry parameters (iw, w, mem) that a given graph may not use; that one
 * warning is silenced for the generated file only, everything else stays -Wall -Wextra. */
#define casadi_real smampc_real
#define casadi_int int
#if defined(__GNUC__) || defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
#include "smampc_core.c"
#if defined(__GNUC__) || defined(__clang__)
#pragma GCC diagnostic pop
#endif

#include "smampc_defaults.h" /* smampc_default_p[], smampc_default_x0[] (read-only) */

static int all_finite(const smampc_real *v, int n) {
  int i;
  for (i = 0; i < n; ++i) {
    if (!isfinite(v[i])) return 0;
  }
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
    if (all_finite(c->p, SMAMPC_NP) && all_finite(c->x0, SMAMPC_NX)) {
      d = *c;
    } else {
      rc = SMAMPC_E_CONFIG;
    }
  }
  memcpy(s->p, d.p, sizeof s->p);
  memcpy(s->x[0], d.x0, sizeof s->x[0]);
  s->cur = 0;
  s->status = rc;
  return rc;
}

smampc_real smampc_step_native(smampc_state *s, smampc_real y, const smampc_real *w_future) {
  smampc_real u;
  int next, rc;
  if (s == NULL) return (smampc_real)0;
  if (w_future != NULL && SMAMPC_NW > 0) {
    memcpy(s->w, w_future, SMAMPC_NW * sizeof(smampc_real));
  }
  next = 1 - s->cur;
  s->y = y;
  /* smampc_core(x, y, w, p) -> (u, x_next, diag) */
  s->arg[0] = s->x[s->cur];
  s->arg[1] = &s->y;
  s->arg[2] = s->w;
  s->arg[3] = s->p;
  s->res[0] = &u;
  s->res[1] = s->x[next];
  s->res[2] = s->diag;
  u = (smampc_real)0;
  rc = smampc_core(s->arg, s->res, s->iw, s->work, 0);
  if (rc != 0) {
    s->status = SMAMPC_E_CORE;
    s->u = (smampc_real)0;
    return s->u;
  }
  if (!isfinite(u) || !all_finite(s->x[next], SMAMPC_NX)) {
    s->status = SMAMPC_E_NONFINITE;
    s->u = (smampc_real)0;
    return s->u;
  }
  s->cur = next;
  s->status = SMAMPC_OK;
  s->n_steps++;
  s->u = u;
  return u;
}

double smampc_step(smampc_state *s, double y, const double *w_future) {
#if SMAMPC_DOUBLE
  return smampc_step_native(s, y, w_future);
#else
  int i;
  if (s == NULL) return 0.0;
  if (w_future != NULL) {
    for (i = 0; i < SMAMPC_NW; ++i) s->w[i] = (smampc_real)w_future[i];
  }
  return (double)smampc_step_native(s, (smampc_real)y, NULL);
#endif
}

const smampc_real *smampc_x(const smampc_state *s) { return s->x[s->cur]; }

int smampc_set_x(smampc_state *s, const smampc_real *x) {
  if (s == NULL || x == NULL) return SMAMPC_E_NULL;
  if (!all_finite(x, SMAMPC_NX)) return SMAMPC_E_CONFIG;
  memcpy(s->x[s->cur], x, SMAMPC_NX * sizeof(smampc_real));
  return SMAMPC_OK;
}

const smampc_real *smampc_diag(const smampc_state *s) { return s->diag; }

const smampc_real *smampc_p(const smampc_state *s) { return s->p; }

int smampc_status(const smampc_state *s) { return s->status; }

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
