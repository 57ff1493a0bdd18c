/*
 * bench_main.c -- time smampc_step in a tight loop over a recorded trace.
 *
 * usage: bench TRACE.csv [REPEATS]
 * The trace (y, w_1..w_NW per line, as for replay) is loaded once; each repeat re-initialises
 * the controller and steps through the whole trace; the time per step of every repeat is
 * printed, then "median_ns=<value>". Build with -O2 and never -ffast-math.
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

int main(int argc, char **argv) {
  static smampc_state s;
  static double per_step[1000];
  char line[65536];
  FILE *in;
  int n = 0, reps = 200, r, k, i;
  volatile double sink = 0.0;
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
  for (r = 0; r < reps; ++r) {
    struct timespec t0, t1;
    smampc_init(&s, NULL);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < n; ++k) sink += smampc_step(&s, trace_y[k], trace_w[k]);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    per_step[r] = ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / n;
  }
  qsort(per_step, (size_t)reps, sizeof per_step[0], cmp);
  printf("rows=%d repeats=%d median_ns=%.2f min_ns=%.2f sink=%g\n", n, reps, per_step[reps / 2],
         per_step[0], (double)sink);
  return 0;
}
