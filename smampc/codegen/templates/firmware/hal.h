/*
 * hal.h -- the four hardware hooks the firmware example needs. Implement them for your board
 * (hal_host.c is a host implementation that simulates a wire, for trying the loop on a PC).
 */
#ifndef SMAMPC_HAL_H
#define SMAMPC_HAL_H

/** Block until the next sample tick (a timer interrupt at the controller's dt). Returns 0 to
 *  keep running, non-zero to stop the loop (e.g. a stop request). */
int hal_timer_wait_tick(void);

/** The position sensor, converted to mm. May return NaN for a conversion error: the
 *  controller rejects it. */
double hal_adc_read_mm(void);

/** Drive the wire with current_a amperes (0 .. u_max), e.g. via a PWM duty cycle. */
void hal_pwm_write_current(double current_a);

/** The reference preview in mm, written into w (nw values): w[k] = r(t + k dt), k = 0 .. nw-1
 *  (r(t) first, as smampc's closed-loop harness passes it). */
void hal_reference_preview(double *w, int nw);

#endif /* SMAMPC_HAL_H */
