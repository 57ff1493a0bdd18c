/*
 * qemu_main.c -- replay a recorded trace through the generated physics-model MPC on a
 * Cortex-M4F under QEMU (mps2-an386) and count the instructions of every step.
 *
 * Instruction count: QEMU runs with "-icount shift=0" (the virtual clock advances 1 ns per
 * executed instruction) and SysTick counts the processor clock from that virtual clock; a
 * calibration loop of a known instruction count gives the instructions per SysTick tick.
 * (A count of instructions, not of M4 cycles: loads, divisions and multi-cycle FPU
 * operations take more than one cycle on the silicon.)
 *
 * trace_data.h (written by smampc.codegen.pmpc_c) defines PMPC_TRACE_N,
 * pmpc_trace_y[PMPC_TRACE_N] and pmpc_trace_w[PMPC_TRACE_N][PMPC_N + 1].
 * Output: "# pmpc state_bytes=... real_bytes=... n=..." and "# calibration ticks=...
 * instructions=...", then one line per step "u,ticks" (%.17g), and "# done".
 */
#include <stdint.h>
#include <stdio.h>

#include "pmpc.h"
#include "trace_data.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

static uint32_t elapsed(uint32_t t0, uint32_t t1) { return (t0 - t1) & 0xFFFFFFu; }

int main(void) {
  static pmpc_state s; /* .bss: the firmware way (no heap, not on the stack) */
  uint32_t t0, t1, loops = 200000u;
  long k;
  SYST_RVR = 0xFFFFFFu;
  SYST_CVR = 0u;
  SYST_CSR = 5u; /* enable, processor clock, no interrupt */
  printf("# pmpc state_bytes=%u real_bytes=%d n=%d\n", (unsigned)sizeof s,
         (int)sizeof(pmpc_real), PMPC_TRACE_N);
  /* calibration: 2 instructions per iteration (subs, bne) */
  t0 = SYST_CVR;
  __asm volatile("1: subs %0, %0, #1\n\t bne 1b" : "+r"(loops) : : "cc");
  t1 = SYST_CVR;
  printf("# calibration ticks=%lu instructions=%lu\n", (unsigned long)elapsed(t0, t1),
         (unsigned long)(2u * 200000u));
  pmpc_init(&s);
  for (k = 0; k < PMPC_TRACE_N; ++k) {
    double u;
    t0 = SYST_CVR;
    u = pmpc_step(&s, pmpc_trace_y[k], pmpc_trace_w[k]);
    t1 = SYST_CVR;
    printf("%.17g,%lu\n", u, (unsigned long)elapsed(t0, t1));
  }
  printf("# done\n");
  return 0;
}
