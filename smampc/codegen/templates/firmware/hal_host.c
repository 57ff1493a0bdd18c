/*
 * hal_host.c -- hal.h implemented on a PC: a first-order wire model
 * y(t) = 0.9 y(t-1) + 2.0 u(t-1) (mm, A) driven by the firmware loop for HAL_TICKS ticks,
 * a square-wave reference, and a CSV log (tick, y, u) on stdout. Lets the firmware example run
 * (and be tested) without a board. Not for the target.
 */
#include "hal.h"

#include <stdio.h>

#ifndef HAL_TICKS
#define HAL_TICKS 400
#endif

/* The simulated board: the only mutable state, as it would be hardware registers. */
static struct {
  long tick;
  double y, u;
} board;

int hal_timer_wait_tick(void) {
  if (board.tick > 0) printf("%ld,%.17g,%.17g\n", board.tick, board.y, board.u);
  board.y = 0.9 * board.y + 2.0 * board.u;
  return ++board.tick > HAL_TICKS;
}

double hal_adc_read_mm(void) { return board.y; }

void hal_pwm_write_current(double current_a) { board.u = current_a; }

void hal_reference_preview(double *w, int nw) {
  int i;
  for (i = 0; i < nw; ++i) w[i] = ((board.tick + i + 1) / 100) % 2 ? 4.0 : 2.0;
}
