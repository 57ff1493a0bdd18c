/*
 * firmware_example.c -- the control loop of a microcontroller running the generated smampc.
 *
 * Build: add smampc.c (which #includes the generated core, smampc_core_fast.c or
 * smampc_core.c) and this file to the firmware project, implement hal.h for the board, compile
 * with -std=c99 and never -ffast-math.
 *
 * The controller state is one static object (zero heap, no other state); the loop does one
 * sample per timer tick: read the sensor, get the reference preview, step the controller and
 * write the current at once. Nothing else runs in the tick, so the delay from the ADC read to
 * the PWM write is one step's computation.
 */
#include "hal.h"
#include "smampc.h"

static smampc_state controller; /* owned by the firmware: sizeof(smampc_state) bytes of RAM */

int smampc_firmware_loop(void);

int smampc_firmware_loop(void) {
  smampc_config cfg;
  double w[SMAMPC_NW > 0 ? SMAMPC_NW : 1];
  double y, u;

  smampc_config_default(&cfg);
  /* Adjust run-time parameters here, e.g. the current limit u_max (A) of smampc's adaptive
   * step: cfg.p[SMAMPC_P_U_MAX_OFFSET] = 0.8; (the SMAMPC_P_* names come from the manifest) */
  if (smampc_init(&controller, &cfg) != SMAMPC_OK) {
    hal_pwm_write_current(0.0);
    return 1;
  }
  hal_pwm_write_current(0.0);
  while (hal_timer_wait_tick() == 0) {
    y = hal_adc_read_mm();
    hal_reference_preview(w, SMAMPC_NW);
    u = smampc_step(&controller, y, w);
    hal_pwm_write_current(u); /* always finite, 0 on any internal failure */
  }
  hal_pwm_write_current(0.0);
  return 0;
}

#ifndef SMAMPC_NO_MAIN
int main(void) { return smampc_firmware_loop(); }
#endif
