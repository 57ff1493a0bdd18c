/*
 * bench_main.c -- time smampc_step over a recorded trace: the tight loop and every step alone.
 *
 * usage: bench TRACE.csv [REPEATS]
 * The trace (y, w_1..w_NW per line, as for replay) is loaded once. Each repeat re-initialises
 * the controller and steps through the whole trace twice:
 *   1. a tight loop timed as a whole (no timer between steps): the mean time per step;
 *   2. every step timed alone with the cycle counter (x86-64: rdtsc between lfences; elsewhere
 *      clock_gettime), less the timer's own median overhead, converted to ns with the
 *      counter's rate measured against CLOCK_MONOTONIC over the run.
 *   3. a calibration chain in the same process, between the two: a dependent multiply-add
 *      pair x = x*a + b (MADD_N iterations, kept unfused), so a step's time can be compared
 *      with the clock it ran at, not one measured at another moment.
 * It prints one line:
 *   rows= repeats= median_ns= min_ns= step_median_ns= step_p99_ns= step_max_ns= timer_ns=
 *   madd_median_ns= madd_min_ns= sink=
 * median_ns / min_ns are the median and minimum over the repeats of the tight loop's mean;
 * step_* are percentiles of the REPEATS x rows single-step times; madd_* the median and
 * minimum over the repeats of the pair's latency. Build with -O2 and never -ffast-math.
 */
#define _POSIX_C_SOURCE 199309L
#include "smampc.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define BENCH_MAX_ROWS 4096

static double trace_y[BENCH_MAX_ROWS];
static double trace_w[BENCH_MAX_ROWS][SMAMPC_NW > 0 ? SMAMPC_NW : 1];

static int cmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

static double now_ns(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
static unsigned long long ticks(void) {
  unsigned int lo, hi;
  __asm__ __volatile__("lfence\n\trdtsc\n\tlfence" : "=a"(lo), "=d"(hi)::"memory");
  return ((unsigned long long)hi << 32) | lo;
}
#else
static unsigned long long ticks(void) { return (unsigned long long)now_ns(); }
#endif

#define MADD_N 20000L

/* ns per dependent multiply-add pair over MADD_N iterations (the empty asm keeps the multiply
 * and the add apart, so even a build with -ffp-contract=fast runs the 3 + 3 cycle pair). */
static double madd_pair_ns(void) {
  volatile double va = 0.9999999, vb = 1e-7;
  double a = va, b = vb, x = 1.0, t0;
  long i;
  t0 = now_ns();
  for (i = 0; i < MADD_N; ++i) {
    x = x * a;
#if (defined(__GNUC__) || defined(__clang__)) && defined(__x86_64__)
    __asm__("" : "+x"(x));
#elif (defined(__GNUC__) || defined(__clang__)) && defined(__aarch64__)
    __asm__("" : "+w"(x));
#endif
    x = x + b;
  }
  va = x;
  return (now_ns() - t0) / (double)MADD_N;
}

int main(int argc, char **argv) {
  static smampc_state s;
  static double per_rep[1000], madd[1000];
  double *per_step, *over;
  char line[65536];
  FILE *in;
  int n = 0, reps = 200, r, k, i;
  long m = 0;
  volatile double sink = 0.0;
  double t_run0, t_run1, ns_per_tick, timer;
  unsigned long long c_run0, c_run1;
  if (argc < 2) {
    fprintf(stderr, "usage: bench TRACE.csv [REPEATS]\n");
    return 2;
  }
  if (argc > 2) reps = atoi(argv[2]);
  if (reps < 1 || reps > 1000) reps = 200;
  in = fopen(argv[1], "r");
  if (in == NULL) return 2;
  while (n < BENCH_MAX_ROWS && fgets(line, sizeof line, in) != NULL) {
    char *p = line, *end;
    if (line[0] == '#' || line[0] == '\n') continue;
    trace_y[n] = strtod(p, &end);
    for (i = 0; i < SMAMPC_NW; ++i) {
      p = end + 1;
      trace_w[n][i] = strtod(p, &end);
    }
    ++n;
  }
  fclose(in);
  if (n == 0) return 2;
  per_step = (double *)malloc(sizeof(double) * (size_t)reps * (size_t)n);
  over = (double *)malloc(sizeof(double) * 10001);
  if (per_step == NULL || over == NULL) return 3;
  /* the timer's own cost: an empty timed region, median of 10 001 */
  for (k = 0; k < 10001; ++k) {
    unsigned long long a = ticks(), b = ticks();
    over[k] = (double)(b - a);
  }
  qsort(over, 10001, sizeof over[0], cmp);
  t_run0 = now_ns();
  c_run0 = ticks();
  for (r = 0; r < reps; ++r) {
    double t0, t1;
    smampc_init(&s, NULL);
    t0 = now_ns();
    for (k = 0; k < n; ++k) sink += smampc_step(&s, trace_y[k], trace_w[k]);
    t1 = now_ns();
    per_rep[r] = (t1 - t0) / n;
    madd[r] = madd_pair_ns();
    smampc_init(&s, NULL);
    for (k = 0; k < n; ++k) {
      unsigned long long a = ticks();
      sink += smampc_step(&s, trace_y[k], trace_w[k]);
      per_step[m++] = (double)(ticks() - a);
    }
  }
  c_run1 = ticks();
  t_run1 = now_ns();
  ns_per_tick = (t_run1 - t_run0) / (double)(c_run1 - c_run0);
  timer = over[5000];
  for (i = 0; i < m; ++i) per_step[i] = (per_step[i] - timer) * ns_per_tick;
  qsort(per_rep, (size_t)reps, sizeof per_rep[0], cmp);
  qsort(per_step, (size_t)m, sizeof per_step[0], cmp);
  qsort(madd, (size_t)reps, sizeof madd[0], cmp);
  printf("rows=%d repeats=%d median_ns=%.2f min_ns=%.2f step_median_ns=%.2f step_p99_ns=%.2f "
         "step_max_ns=%.2f timer_ns=%.2f madd_median_ns=%.4f madd_min_ns=%.4f sink=%g\n",
         n, reps, per_rep[reps / 2], per_rep[0], per_step[m / 2],
         per_step[(long)(0.99 * (double)(m - 1))], per_step[m - 1], timer * ns_per_tick,
         madd[reps / 2], madd[0], (double)sink);
  free(per_step);
  free(over);
  return 0;
}
