/*
 * soak_driver.c -- a long soak of the generated adaptive controller, entirely in C.
 *
 * usage: soak_driver N_STEPS SEED
 *
 * Drives smampc_step() for N_STEPS samples against a small lumped SMA-like plant written here
 * (first-order thermal I^2 R vs convection, a logistic contraction of the temperature,
 * Gaussian sensor noise), cycling through three phases of PHASE_LEN samples:
 *
 *   rest      y frozen at 1 mm and w = y: no excitation (the RLS covariance windup case);
 *   tracking  the plant in the loop, a new random reference (1-4 mm) every 300 samples;
 *   faults    the plant in the loop with random bad samples: NaN glitches (1-2 samples),
 *             disconnects (NaN for 10-60 samples, then an explicit re-arm), +-Inf, ADC rails
 *             (y_min - 1, y_max + 1), spikes (+4 mm), frozen values (100 samples).
 *
 * Invariants checked on EVERY step (each failure is counted):
 *   u finite and 0 <= u <= u_max (the run-time p), smampc_status() == SMAMPC_OK,
 *   every state entry finite, every UD factor D entry > 0, theta finite;
 *   a disconnect latches the fault within 3 samples (x[fault] = 1 after the third NaN) and the
 *   command is exactly 0 on every sample after the latch until the explicit re-arm (done by
 *   this driver once the injected fault is over: x[fault] = x[reject_run] = 0).
 * Memory: glibc mallinfo2() in-use heap bytes before the loop, half-way and at the end (the
 * step must not allocate: all three equal), and the maximum RSS half-way and at the end.
 *
 * Output (one line, key=value): steps, violations, nonfinite_u, out_of_limits, bad_status,
 * bad_state, late_latch, late_cutoff, disconnects, faults_latched, min_d, max_d, heap0,
 * heap_half, heap_end, rss_half_kb, rss_end_kb, seconds.
 */
#include "smampc.h"

#include <malloc.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/resource.h>
#include <time.h>

#define PHASE_LEN 20000L
#define DT 0.1

static unsigned long long rng_state;

static double uniform01(void) { /* xorshift64*, (0, 1) */
  rng_state ^= rng_state >> 12;
  rng_state ^= rng_state << 25;
  rng_state ^= rng_state >> 27;
  return ((double)((rng_state * 2685821657736338717ULL) >> 11) + 0.5) / 9007199254740992.0;
}

static double gauss(void) { /* Box-Muller */
  return sqrt(-2.0 * log(uniform01())) * cos(6.283185307179586 * uniform01());
}

/* lumped wire: tau dT/dt = K i^2 - (T - Ta); contraction 5 mm / (1 + exp(-(T - 70)/5)) */
typedef struct {
  double temperature;
} plant;

static double plant_step(plant *pl, double u) {
  const double tau = 1.5, gain = 300.0, t_amb = 25.0;
  pl->temperature += DT / tau * (gain * u * u - (pl->temperature - t_amb));
  return 5.0 / (1.0 + exp(-(pl->temperature - 70.0) / 5.0));
}

static long rss_kb(void) {
  struct rusage r;
  getrusage(RUSAGE_SELF, &r);
  return r.ru_maxrss;
}

static size_t heap_in_use(void) { return mallinfo2().uordblks; }

int main(int argc, char **argv) {
  static smampc_state s; /* no heap: the whole controller is this struct */
  double w[SMAMPC_NW > 0 ? SMAMPC_NW : 1];
  long n_total, k, i;
  long nonfinite_u = 0, out_of_limits = 0, bad_status = 0, bad_state = 0;
  long late_latch = 0, late_cutoff = 0, disconnects = 0, faults_latched = 0;
  long fault_left = 0, nan_run = 0, frozen_left = 0, next_ref = 0;
  int fault_kind = 0, was_latched = 0;
  double y_true, y_frozen = 0.0, u = 0.0, ref = 2.0, u_max, min_d = INFINITY, max_d = 0.0;
  size_t heap0, heap_half = 0, heap_end;
  long rss_half = 0, rss_end;
  plant pl = {25.0};
  clock_t c0;

  if (argc != 3) {
    fprintf(stderr, "usage: soak_driver N_STEPS SEED\n");
    return 2;
  }
  n_total = strtol(argv[1], NULL, 10);
  rng_state = 0x9E3779B97F4A7C15ULL ^ (unsigned long long)strtoull(argv[2], NULL, 10);
  if (n_total < 1 || smampc_init(&s, NULL) != SMAMPC_OK) {
    fprintf(stderr, "soak_driver: bad N_STEPS or smampc_init failed\n");
    return 2;
  }
  u_max = (double)smampc_p(&s)[SMAMPC_P_U_MAX_OFFSET];
  for (i = 0; i < SMAMPC_NW; ++i) w[i] = ref;
  y_true = plant_step(&pl, 0.0);
  heap0 = heap_in_use();
  c0 = clock();
  for (k = 0; k < n_total; ++k) {
    const long phase = (k / PHASE_LEN) % 3; /* 0 rest, 1 tracking, 2 faults */
    const smampc_real *x;
    double y;
    int latched;
    if (k % PHASE_LEN == 0) { /* phase boundary: end any fault */
      fault_left = frozen_left = 0;
    }
    /* explicit re-arm once the injected fault is over (a latched fault stays until then) */
    if (fault_left == 0 && frozen_left == 0) {
      nan_run = 0;
      if (smampc_x(&s)[SMAMPC_X_FAULT_OFFSET] > 0.5) {
        smampc_real xr[SMAMPC_NX];
        for (i = 0; i < SMAMPC_NX; ++i) xr[i] = smampc_x(&s)[i];
        xr[SMAMPC_X_FAULT_OFFSET] = 0;
        xr[SMAMPC_X_REJECT_RUN_OFFSET] = 0;
        if (smampc_set_x(&s, xr) != SMAMPC_OK) ++bad_status;
      }
    }
    if (phase == 0) {
      y = 1.0;
      for (i = 0; i < SMAMPC_NW; ++i) w[i] = 1.0;
    } else {
      if (k >= next_ref) {
        ref = 1.0 + 3.0 * uniform01();
        next_ref = k + 300;
      }
      for (i = 0; i < SMAMPC_NW; ++i) w[i] = ref;
      y = y_true + 0.005 * gauss();
      if (phase == 2) {
        if (fault_left == 0 && frozen_left == 0 && uniform01() < 0.01) {
          fault_kind = (int)(7.0 * uniform01());
          if (fault_kind == 0) fault_left = 1 + (long)(2.0 * uniform01());   /* glitch */
          else if (fault_kind == 1) { fault_left = 10 + (long)(51.0 * uniform01()); ++disconnects; }
          else if (fault_kind == 6) { frozen_left = 100; y_frozen = y; }
          else fault_left = 1;
        }
        if (frozen_left > 0) {
          y = y_frozen;
          --frozen_left;
        } else if (fault_left > 0) {
          switch (fault_kind) {
            case 0: case 1: y = NAN; break;
            case 2: y = (uniform01() < 0.5) ? INFINITY : -INFINITY; break;
            case 3: y = (double)smampc_p(&s)[SMAMPC_P_Y_MIN_OFFSET] - 1.0; break;
            case 4: y = (double)smampc_p(&s)[SMAMPC_P_Y_MAX_OFFSET] + 1.0; break;
            default: y = y_true + 4.0; break; /* spike */
          }
          --fault_left;
        }
      }
    }
    nan_run = isnan(y) ? nan_run + 1 : 0;
    was_latched = smampc_x(&s)[SMAMPC_X_FAULT_OFFSET] > 0.5;
    u = smampc_step(&s, y, w);
    x = smampc_x(&s);
    latched = x[SMAMPC_X_FAULT_OFFSET] > 0.5;
    if (latched && !was_latched) ++faults_latched;
    if (!isfinite(u)) ++nonfinite_u;
    if (!(u >= 0.0 && u <= u_max)) ++out_of_limits;
    if (smampc_status(&s) != SMAMPC_OK) ++bad_status;
    for (i = 0; i < SMAMPC_NX; ++i) {
      if (!isfinite((double)x[i])) { ++bad_state; break; }
    }
    for (i = 0; i < SMAMPC_X_D_SIZE; ++i) {
      const double d = (double)x[SMAMPC_X_D_OFFSET + i];
      if (!(d > 0.0)) ++bad_state;
      if (d < min_d) min_d = d;
      if (d > max_d) max_d = d;
    }
    if (nan_run >= 3 && !latched) ++late_latch; /* latched by the third bad sample */
    if (was_latched && u != 0.0) ++late_cutoff; /* and zero current from the next one on */
    y_true = plant_step(&pl, u);
    if (k == n_total / 2) {
      heap_half = heap_in_use();
      rss_half = rss_kb();
    }
  }
  heap_end = heap_in_use();
  rss_end = rss_kb();
  printf("steps=%ld violations=%ld nonfinite_u=%ld out_of_limits=%ld bad_status=%ld "
         "bad_state=%ld late_latch=%ld late_cutoff=%ld disconnects=%ld faults_latched=%ld "
         "min_d=%.6g max_d=%.6g heap0=%zu heap_half=%zu heap_end=%zu rss_half_kb=%ld "
         "rss_end_kb=%ld seconds=%.3f\n",
         n_total,
         nonfinite_u + out_of_limits + bad_status + bad_state + late_latch + late_cutoff,
         nonfinite_u, out_of_limits, bad_status, bad_state, late_latch, late_cutoff, disconnects,
         faults_latched, min_d, max_d, heap0, heap_half, heap_end, rss_half, rss_end,
         (double)(clock() - c0) / CLOCKS_PER_SEC);
  return 0;
}
