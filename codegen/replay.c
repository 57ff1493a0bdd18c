/*
 * replay.c -- run the generated controller over a recorded trace (CSV) and print its output.
 *
 * usage: replay [TRACE.csv]            (reads stdin when no file is given)
 *
 * Input: one sample per line, comma separated: y, w_1, ..., w_NW (NW + 1 numbers; y in mm,
 * the reference preview in mm). "nan", "inf" are accepted (they exercise the measurement
 * validation). Lines that are empty or start with '#' are skipped.
 * Output: one line per sample: u, status, x[0..NX-1], diag[0..ND-1], printed with enough
 * digits to round-trip (%.17g).
 * Exit status: 0, or 2 on a malformed line / unreadable file.
 *
 * The program allocates nothing itself; the controller lives on the stack.
 */
#include "smampc.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define REPLAY_LINE_MAX 65536

static int parse_line(char *line, double *y, double *w, int nw) {
  char *p = line, *end;
  int i;
  *y = strtod(p, &end);
  if (end == p) return 0;
  for (i = 0; i < nw; ++i) {
    p = end;
    while (*p == ' ' || *p == '\t') ++p;
    if (*p != ',') return 0;
    ++p;
    w[i] = strtod(p, &end);
    if (end == p) return 0;
  }
  return 1;
}

int main(int argc, char **argv) {
  smampc_state s;
  char line[REPLAY_LINE_MAX];
  double w[SMAMPC_NW > 0 ? SMAMPC_NW : 1];
  double y, u;
  const smampc_real *x, *d;
  FILE *in = stdin;
  long lineno = 0;
  int i;

  if (argc > 1) {
    in = fopen(argv[1], "r");
    if (in == NULL) {
      fprintf(stderr, "replay: cannot open %s\n", argv[1]);
      return 2;
    }
  }
  if (smampc_init(&s, NULL) != SMAMPC_OK) {
    fprintf(stderr, "replay: smampc_init failed\n");
    return 2;
  }
  while (fgets(line, sizeof line, in) != NULL) {
    ++lineno;
    if (line[0] == '#' || line[0] == '\n' || line[0] == '\r' || line[0] == '\0') continue;
    if (!parse_line(line, &y, w, SMAMPC_NW)) {
      fprintf(stderr, "replay: line %ld: expected %d comma-separated numbers\n", lineno,
              SMAMPC_NW + 1);
      if (in != stdin) fclose(in);
      return 2;
    }
    u = smampc_step(&s, y, w);
    x = smampc_x(&s);
    d = smampc_diag(&s);
    printf("%.17g,%d", u, smampc_status(&s));
    for (i = 0; i < SMAMPC_NX; ++i) printf(",%.17g", (double)x[i]);
    for (i = 0; i < SMAMPC_ND; ++i) printf(",%.17g", (double)d[i]);
    printf("\n");
  }
  if (in != stdin) fclose(in);
  return 0;
}
