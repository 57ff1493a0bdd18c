/*
 * rig_hal.h -- what the rig firmware needs from a board: a byte link, a microsecond clock, the
 * drive and the sensor. rig_hal_posix.c implements it on a PC (serial device or pty; drive and
 * sensor bridged to a simulated wire over stdin/stdout), rig_hal_mps2.c on QEMU's mps2-an386
 * (CMSDK UART0, SysTick).
 */
#ifndef SMAMPC_RIG_HAL_H
#define SMAMPC_RIG_HAL_H

#include <stdint.h>

/* 0 on success. argc/argv: the host build's command line (ignored on a board). */
int rig_hal_init(int argc, char **argv);
/* One received byte into *b: 1 if there was one, 0 if none is pending, -1 if the link closed.
 * May wait up to about 1 ms for a byte (the firmware's idle time; no busy-waiting). */
int rig_hal_read_byte(uint8_t *b);
void rig_hal_write(const uint8_t *data, unsigned n);
/* Microseconds since start, wrapping at 2^32. */
uint32_t rig_hal_time_us(void);
/* Drive the wire: mode RIG_MODE_CURRENT (A) or RIG_MODE_PWM (duty 0..1); the value is already
 * clamped. Returns the current applied, A. */
double rig_hal_drive(int mode, double value);
/* Read the sensor: ADC code, position in mm, wire resistance in ohm (NaN if not measured),
 * mean current over the last interval in A. Returns RIG_MF_* flags of the valid fields. */
unsigned rig_hal_sense(uint16_t *adc, double *mm, double *ohm, double *applied);
/* Largest current the drive accepts, A. */
double rig_hal_i_max(void);

#endif /* SMAMPC_RIG_HAL_H */
