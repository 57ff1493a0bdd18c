/*
 * pmpc_replay.c -- replay a trace through the generated physics-model MPC.
 * stdin: one sample a line, "y w0 w1 ... wN" (N = PMPC_N; nan/inf accepted);
 * stdout: the command of every sample, "%.17g", then "# done".
 */
#include <stdio.h>
#include <stdlib.h>

#include "pmpc.h"

static int read_value(double *v) {
  char tok[64];
  if (scanf("%63s", tok) != 1) return 0;
  *v = strtod(tok, NULL);
  return 1;
}

int main(void) {
  static pmpc_state s; /* static: the state is large (no heap, not on the stack) */
  static double w[PMPC_N + 1];
  double y;
  int i;
  pmpc_init(&s);
  while (read_value(&y)) {
    for (i = 0; i <= PMPC_N; ++i)
      if (!read_value(&w[i])) return 1;
    printf("%.17g\n", pmpc_step(&s, y, w));
  }
  printf("# done\n");
  return 0;
}
