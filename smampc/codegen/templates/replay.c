/*
 * replay.c -- run the generated controller over a recorded trace (CSV) and print its output.
 *
 * usage: replay [TRACE.csv]            (reads stdin when no file is given)
 *
 * Input: one sample per line: y, w_1, ..., w_NW -- exactly NW + 1 numbers separated by commas
 * (y in mm, the reference preview in mm). Each number is what strtod() reads in the C locale,
 * so "nan", "inf", "-inf" are accepted (they exercise the measurement validation). Spaces and
 * tabs may surround a number; after the last number only white space (CR/LF included) may
 * follow. Anything else is a malformed line: fewer or more numbers, an empty field, trailing
 * characters ("3.0garbage"), a trailing comma, a NUL byte, or a line longer than
 * REPLAY_LINE_MAX - 1 characters. Lines that are empty or blank, and lines whose first
 * character is '#', are skipped (they still count in the line numbers of the messages),
 * except the start directive "#!history CURRENT, DURATION" (A, s; "inf" allowed), which,
 * before the first sample, declares the command history the drive applied before the trace
 * (smampc_set_history: e.g. "#!history 0, inf", a wire that has been unpowered); without it
 * the replay starts as smampc_init does (the worst case). A malformed directive, one after
 * the first sample or one the controller refuses is an error (exit 2).
 * Output: one line per sample: u, status, x[0..NX-1], diag[0..ND-1], printed with enough
 * digits to round-trip (%.17g).
 * Exit status: 0; or 2 on a malformed line (a message on stderr names the line and the
 * field), an unreadable file or a write error on stdout. Output already printed for the
 * lines before a malformed one stays on stdout.
 *
 * The program allocates nothing itself; the controller lives on the stack.
 */
#include "smampc.h"

#include <ctype.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define REPLAY_LINE_MAX 65536

/* read_line() results */
#define RL_OK 0   /* a line (without its '\n') is in buf */
#define RL_EOF 1  /* end of input, nothing read */
#define RL_LONG 2 /* the line does not fit into buf */
#define RL_NUL 3  /* the line contains a NUL byte */
#define RL_ERR 4  /* read error */

/* Read one line (up to '\n' or end of input) into buf, NUL-terminated, without the '\n'. */
static int read_line(FILE *in, char *buf, size_t cap) {
  size_t n = 0;
  int c, nul = 0;
  while ((c = getc(in)) != EOF && c != '\n') {
    if (n + 1 >= cap) return RL_LONG;
    if (c == '\0') nul = 1;
    buf[n++] = (char)c;
  }
  buf[n] = '\0';
  if (c == EOF) {
    if (ferror(in)) return RL_ERR;
    if (n == 0) return RL_EOF;
  }
  return nul ? RL_NUL : RL_OK;
}

static const char *skip_blanks(const char *p) {
  while (*p == ' ' || *p == '\t') ++p;
  return p;
}

/* 1 if p holds only white space (or nothing) */
static int only_space(const char *p) {
  while (*p != '\0' && isspace((unsigned char)*p)) ++p;
  return *p == '\0';
}

/*
 * Parse "y, w_1, ..., w_nw" strictly. Returns NULL when the line is well formed, else the
 * reason; *field is then the 1-based field the problem was found in.
 */
static const char *parse_line(const char *line, double *y, double *w, int nw, int *field) {
  const char *p = line;
  char *end;
  double v;
  int i;
  for (i = 0; i <= nw; ++i) {
    *field = i + 1;
    if (i > 0) {
      if (*p != ',') return "too few numbers";
      ++p;
    }
    p = skip_blanks(p);
    /* strtod would skip other white space (CR, VT, FF) too: not inside a line */
    if (*p == '\0' || *p == ',' || isspace((unsigned char)*p)) return "empty field";
    v = strtod(p, &end);
    if (end == p) return "not a number";
    p = skip_blanks(end);
    if (*p != ',' && !only_space(p)) return "unexpected characters after the number";
    if (i == 0) {
      *y = v;
    } else {
      w[i - 1] = v;
    }
  }
  if (*p == ',') {
    *field = nw + 2;
    return "too many fields";
  }
  return NULL;
}

int main(int argc, char **argv) {
  smampc_state s;
  char line[REPLAY_LINE_MAX];
  double w[SMAMPC_NW > 0 ? SMAMPC_NW : 1];
  double y = 0.0, u;
  const smampc_real *x, *d;
  const char *why;
  const char *name = argc > 1 ? argv[1] : "<stdin>";
  FILE *in = stdin;
  long lineno = 0;
  int i, rl, field = 0, rc = 0, samples = 0;
  double hist[2];

  if (argc > 2) {
    fprintf(stderr, "usage: replay [TRACE.csv]\n");
    return 2;
  }
  if (argc > 1) {
    in = fopen(argv[1], "r");
    if (in == NULL) {
      fprintf(stderr, "replay: cannot open %s\n", argv[1]);
      return 2;
    }
  }
  if (smampc_init(&s, NULL) != SMAMPC_OK) {
    fprintf(stderr, "replay: smampc_init failed\n");
    if (in != stdin) fclose(in);
    return 2;
  }
  for (;;) {
    rl = read_line(in, line, sizeof line);
    if (rl == RL_EOF) break;
    ++lineno;
    if (rl == RL_ERR) {
      fprintf(stderr, "replay: %s: read error at line %ld\n", name, lineno);
      rc = 2;
      break;
    }
    if (rl == RL_LONG) {
      fprintf(stderr, "replay: %s: line %ld: longer than %d characters\n", name, lineno,
              REPLAY_LINE_MAX - 1);
      rc = 2;
      break;
    }
    if (rl == RL_NUL) {
      fprintf(stderr, "replay: %s: line %ld: contains a NUL byte\n", name, lineno);
      rc = 2;
      break;
    }
    if (line[0] == '#' && line[1] == '!') {
      why = NULL;
      if (strncmp(line + 2, "history", 7) != 0 || !(line[9] == ' ' || line[9] == '\t')) {
        why = "unknown directive (known: #!history CURRENT, DURATION)";
      } else if (samples > 0) {
        why = "#!history after the first sample";
      } else if (parse_line(line + 9, &hist[0], hist + 1, 1, &field) != NULL) {
        why = "#!history needs two numbers: current (A), duration (s)";
      } else if (smampc_set_history(&s, hist[0], hist[1]) != SMAMPC_OK) {
        why = "#!history refused by smampc_set_history (current outside [0, drive max], "
              "duration negative or NaN, or no thermal estimate)";
      }
      if (why != NULL) {
        fprintf(stderr, "replay: %s: line %ld: %s\n", name, lineno, why);
        rc = 2;
        break;
      }
      continue;
    }
    if (line[0] == '#' || only_space(line)) continue;
    why = parse_line(line, &y, w, SMAMPC_NW, &field);
    if (why != NULL) {
      fprintf(stderr,
              "replay: %s: line %ld, field %d: %s (expected %d comma-separated numbers: "
              "y, w_1..w_%d)\n",
              name, lineno, field, why, SMAMPC_NW + 1, SMAMPC_NW);
      rc = 2;
      break;
    }
    ++samples;
    u = smampc_step(&s, y, w);
    x = smampc_x(&s);
    d = smampc_diag(&s);
    printf("%.17g,%d", u, smampc_status(&s));
    for (i = 0; i < SMAMPC_NX; ++i) printf(",%.17g", (double)x[i]);
    for (i = 0; i < SMAMPC_ND; ++i) printf(",%.17g", (double)d[i]);
    printf("\n");
  }
  if (in != stdin) fclose(in);
  if (fflush(stdout) != 0 || ferror(stdout)) {
    fprintf(stderr, "replay: write error on stdout\n");
    rc = 2;
  }
  return rc;
}
