/*
 * rig_hal_mps2.c -- rig_hal.h on QEMU's mps2-an386 (Cortex-M4F): the link is the CMSDK APB
 * UART0 at 0x40004000 (connect it with qemu-system-arm -serial ...), the clock is SysTick on
 * the 25 MHz processor clock (24-bit counter read by polling). Between bytes the core sleeps
 * in WFI with interrupts masked (PRIMASK): the UART's RX interrupt and SysTick's wrap only wake
 * it, no handler runs, so an idle firmware does not spin (and QEMU idles). There is no wire
 * on the emulated board: the drive records the command and the sensor reads NaN (the
 * hardware-in-the-loop build gets its measurements in SAMPLE frames).
 */
#include <math.h>

#include "rig_hal.h"
#include "rig_protocol.h"

#define UART0_BASE 0x40004000u
#define UART_DATA (*(volatile uint32_t *)(UART0_BASE + 0x00u))
#define UART_STATE (*(volatile uint32_t *)(UART0_BASE + 0x04u))
#define UART_CTRL (*(volatile uint32_t *)(UART0_BASE + 0x08u))
#define UART_BAUDDIV (*(volatile uint32_t *)(UART0_BASE + 0x10u))
#define UART_INTCLEAR (*(volatile uint32_t *)(UART0_BASE + 0x0Cu))
#define NVIC_ISER0 (*(volatile uint32_t *)0xE000E100u)
#define NVIC_ICPR0 (*(volatile uint32_t *)0xE000E280u)
#define SCB_ICSR (*(volatile uint32_t *)0xE000ED04u)
#define UART0_RX_IRQ 0u
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define CPU_HZ 25000000u

#ifndef RIG_I_MAX
#define RIG_I_MAX 0.85
#endif

static struct {
  uint32_t last;       /* last SysTick value read */
  uint64_t ticks;      /* accumulated ticks */
  double applied;
} hal;

int rig_hal_init(int argc, char **argv) {
  (void)argc;
  (void)argv;
  __asm volatile("cpsid i" ::: "memory"); /* wake-ups only: no handler is ever entered */
  UART_BAUDDIV = CPU_HZ / 115200u;
  UART_CTRL = 0x3u | 0x8u; /* TX and RX enabled, RX interrupt (a wake-up source) */
  NVIC_ISER0 = 1u << UART0_RX_IRQ;
  SYST_RVR = 0x00FFFFFFu;
  SYST_CVR = 0u;
  SYST_CSR = 0x7u; /* enable, processor clock, wrap pends SysTick (a wake-up source) */
  hal.last = SYST_CVR;
  return 0;
}

uint32_t rig_hal_time_us(void) {
  uint32_t now = SYST_CVR & 0x00FFFFFFu;
  hal.ticks += (hal.last - now) & 0x00FFFFFFu; /* counts down */
  hal.last = now;
  return (uint32_t)(hal.ticks / (CPU_HZ / 1000000u));
}

int rig_hal_read_byte(uint8_t *b) {
  (void)rig_hal_time_us(); /* keep the 24-bit counter from wrapping unseen */
  if (UART_STATE & 0x2u) {
    *b = (uint8_t)(UART_DATA & 0xFFu);
    return 1;
  }
  /* idle: clear the wake-up sources, look once more, then sleep until one fires */
  UART_INTCLEAR = 0xFu;
  NVIC_ICPR0 = 1u << UART0_RX_IRQ;
  SCB_ICSR = 1u << 25; /* PENDSTCLR */
  if (UART_STATE & 0x2u) {
    *b = (uint8_t)(UART_DATA & 0xFFu);
    return 1;
  }
  __asm volatile("wfi" ::: "memory");
  return 0;
}

void rig_hal_write(const uint8_t *data, unsigned n) {
  unsigned i;
  for (i = 0; i < n; ++i) {
    while (UART_STATE & 0x1u) {
    }
    UART_DATA = data[i];
  }
}

double rig_hal_drive(int mode, double value) {
  hal.applied = (mode == 1) ? value * RIG_I_MAX : value;
  return hal.applied;
}

unsigned rig_hal_sense(uint16_t *adc, double *mm, double *ohm, double *applied) {
  *adc = 0;
  *mm = NAN;
  *ohm = NAN;
  *applied = hal.applied;
  return 0u;
}

double rig_hal_i_max(void) { return RIG_I_MAX; }
