/*
 * startup.c -- minimal start-up for a Cortex-M4F under QEMU (machine mps2-an386) or a board
 * whose code memory is RAM-backed at address 0.
 *
 * An M-profile core boots from the vector table at address 0: word 0 is the initial stack
 * pointer, word 1 the reset handler. The reset handler enables the FPU (CP10/CP11 full access
 * in CPACR, then dsb/isb) before any floating-point instruction, then enters newlib's crt0
 * (_start: zeroes .bss, sets up semihosting I/O, calls main, then exit). Any fault ends the
 * run through semihosting SYS_EXIT with ADP_Stopped_RunTimeError, so a crash cannot hang a
 * test.
 */
#include <stdint.h>

extern uint32_t __stack_top; /* linker script: end of SRAM */
extern void _start(void);    /* newlib crt0 */

void Reset_Handler(void);
void Fault_Handler(void);

typedef union {
  void (*handler)(void);
  const void *address;
} vector_entry;

__attribute__((section(".vectors"), used)) const vector_entry smampc_vector_table[16] = {
    {.address = &__stack_top}, /* initial SP */
    {.handler = Reset_Handler},
    {.handler = Fault_Handler}, /* NMI */
    {.handler = Fault_Handler}, /* HardFault */
    {.handler = Fault_Handler}, /* MemManage */
    {.handler = Fault_Handler}, /* BusFault */
    {.handler = Fault_Handler}, /* UsageFault */
    {.handler = 0},
    {.handler = 0},
    {.handler = 0},
    {.handler = 0},
    {.handler = Fault_Handler}, /* SVCall */
    {.handler = Fault_Handler}, /* DebugMonitor */
    {.handler = 0},
    {.handler = Fault_Handler}, /* PendSV */
    {.handler = Fault_Handler}, /* SysTick */
};

void Reset_Handler(void) {
  volatile uint32_t *const cpacr = (volatile uint32_t *)0xE000ED88u;
  *cpacr |= (0xFu << 20); /* CP10, CP11: full access */
  __asm volatile("dsb\n\tisb" ::: "memory");
  _start();
  for (;;) {
  }
}

void Fault_Handler(void) {
  /* semihosting SYS_EXIT (0x18), reason ADP_Stopped_RunTimeError (0x20023) */
  register uint32_t r0 __asm("r0") = 0x18u;
  register uint32_t r1 __asm("r1") = 0x20023u;
  __asm volatile("bkpt 0xab" : : "r"(r0), "r"(r1) : "memory");
  for (;;) {
  }
}
