/*
 * fuzz_step.c -- libFuzzer harness for the generated controller step.
 *
 * Build (clang):  clang -std=c99 -O2 -g -fsanitize=fuzzer,address,undefined \
 *                   -fno-sanitize-recover=all -I. fuzz/fuzz_step.c smampc.c -lm -o fuzz_step
 * Run:            ./fuzz_step -runs=1000000 -max_len=48
 *
 * Each input drives one sequence of samples from either the initial state or a warmed-up,
 * adapted state (chosen by the first byte). The rest of the input is read in 3-byte records
 * (op, 16-bit value); op selects
 *   0-3  a plausible measurement (-1 ... 11 mm, 16-bit resolution),
 *   4    a raw 8-byte double as the measurement (any bit pattern: NaN payloads, subnormals),
 *   5    a special measurement (NaN, +-Inf, +-1e308, the last valid value: a frozen sensor),
 *   6    a new reference level (plausible, or a raw double when op & 8), the sensor frozen,
 *   7    a run-time parameter change: current limit u_max in [0.05, 2] A or slew du_max
 *        (off or 0.001 ... 0.5 A per sample) through smampc_set_p.
 * Bit 4 of op makes the reference preview a ramp instead of constant.
 *
 * Invariants checked after every step (a violation aborts, which libFuzzer reports):
 *   the command is finite and within [u_min, u_max] of the parameters in use; the status is
 *   SMAMPC_OK (the core never produced a non-finite command or state); every state value is
 *   finite; the UD factor's D > 0.
 */
#include "smampc.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef SMAMPC_X_D_OFFSET
#error "fuzz_step.c needs a state slice named D (the UD factor's diagonal)"
#endif

#define FUZZ_MAX_STEPS 512

static smampc_state warm; /* the harness's own state; the library has none */

static void fail(const char *what, long step, double u) {
  fprintf(stderr, "smampc fuzz: invariant failed at step %ld: %s (u = %.17g)\n", step, what, u);
  abort();
}

/* The current limits as the user gave them, in double (the fuzzer's own parameter changes
 * and the manifest's defaults): the command is compared with these, not with the build's
 * float copies (a float 0.85 is 0.8500000238, which a float clamp would allow). */
static double lim_u_min = SMAMPC_P_U_MIN_DEFAULT, lim_u_max = SMAMPC_P_U_MAX_DEFAULT;

/* The largest build real not above v (a float build rounds an upper limit down). */
static smampc_real real_not_above(double v) {
  smampc_real r = (smampc_real)v;
#if SMAMPC_DOUBLE
  if ((double)r > v) r = nextafter(r, -INFINITY);
#else
  if ((double)r > v) r = nextafterf(r, -INFINITY);
#endif
  return r;
}

static void check(const smampc_state *s, double u, long step) {
  const smampc_real *x = smampc_x(s);
  int i;
  if (!isfinite(u)) fail("non-finite command", step, u);
  if (u < lim_u_min || u > lim_u_max) fail("command outside [u_min, u_max] (double)", step, u);
  if (smampc_status(s) != SMAMPC_OK) fail("status not SMAMPC_OK", step, u);
  for (i = 0; i < SMAMPC_NX; ++i) {
    if (!isfinite(x[i])) fail("non-finite state", step, u);
  }
  for (i = 0; i < SMAMPC_X_D_SIZE; ++i) {
    if (!(x[SMAMPC_X_D_OFFSET + i] > 0)) fail("D <= 0", step, u);
  }
}

static void fill_w(double *w, double level, int ramp) {
  int i;
  for (i = 0; i < SMAMPC_NW; ++i) w[i] = ramp ? level + 0.02 * (double)i : level;
}

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* warm-up: 300 samples of a first-order wire-like plant (pole 0.97, 8 mm/A, delay 3) on a
 * 20 s sine, so that runs can start from an adapted state */
int LLVMFuzzerInitialize(int *argc, char ***argv) {
  double w[SMAMPC_NW > 0 ? SMAMPC_NW : 1], u_hist[4] = {0, 0, 0, 0}, y = 0.0, u;
  int k, j;
  (void)argc;
  (void)argv;
  smampc_init(&warm, NULL);
  for (k = 0; k < 300; ++k) {
    double r = 3.0 + 1.5 * sin(2.0 * 3.14159265358979 * (double)k / 200.0);
    y = 0.97 * y + 0.24 * u_hist[3];
    fill_w(w, r, 0);
    u = smampc_step(&warm, y, w);
    check(&warm, u, -k);
    for (j = 3; j > 0; --j) u_hist[j] = u_hist[j - 1];
    u_hist[0] = u;
  }
  return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  smampc_state s;
  smampc_real p[SMAMPC_NP > 0 ? SMAMPC_NP : 1];
  double w[SMAMPC_NW > 0 ? SMAMPC_NW : 1];
  double level = 3.0, y_last = 2.0, y, u;
  size_t k = 1;
  long step = 0;
  if (size < 1) return 0;
  if (data[0] & 1) {
    s = warm;
  } else {
    smampc_init(&s, NULL);
  }
  memcpy(p, smampc_p(&s), sizeof p);
  lim_u_min = SMAMPC_P_U_MIN_DEFAULT;
  lim_u_max = SMAMPC_P_U_MAX_DEFAULT;
  while (k + 3 <= size && step < FUZZ_MAX_STEPS) {
    unsigned op = data[k];
    unsigned v = (unsigned)data[k + 1] | ((unsigned)data[k + 2] << 8);
    double frac = (double)v / 65535.0;
    k += 3;
    y = y_last;
    switch (op & 7u) {
      case 4:
        if (k + 8 <= size) {
          memcpy(&y, data + k, sizeof y);
          k += 8;
        }
        break;
      case 5: {
        const double special[6] = {NAN, INFINITY, -INFINITY, 1e308, -1e308, 0.0};
        y = (v % 7u) < 6u ? special[v % 7u] : y_last;
        break;
      }
      case 6:
        if ((op & 8u) && k + 8 <= size) {
          memcpy(&level, data + k, sizeof level);
          k += 8;
        } else {
          level = -1.0 + 12.0 * frac;
        }
        break;
      case 7:
        if (v & 1u) {
          double want = 0.05 + 1.95 * frac;
          p[SMAMPC_P_U_MAX_OFFSET] = real_not_above(want);
          lim_u_max = want;
        } else {
          p[SMAMPC_P_DU_MAX_OFFSET] = (v & 2u) ? (smampc_real)(0.001 + 0.499 * frac)
                                               : (smampc_real)1e30;
        }
        if (smampc_set_p(&s, p) != SMAMPC_OK) fail("smampc_set_p rejected a valid p", step, 0);
        break;
      default:
        y = -1.0 + 12.0 * frac;
        break;
    }
    fill_w(w, level, (op & 16u) != 0);
    u = smampc_step(&s, y, w);
    check(&s, u, step);
    if (isfinite(y)) y_last = y;
    ++step;
  }
  return 0;
}
