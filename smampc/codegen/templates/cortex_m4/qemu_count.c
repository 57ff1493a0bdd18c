/*
 * qemu_count.c -- instructions and stack per controller step on the Cortex-M4F, under QEMU.
 *
 * Run with `qemu-system-arm -M mps2-an386 -icount shift=0 ...`: in icount mode QEMU advances
 * its virtual clock by exactly 2^shift ns per executed guest instruction, and the SysTick timer
 * (processor clock source, no interrupt) counts that virtual clock. The number of instructions
 * per SysTick tick is calibrated in the same run: a loop of known length (subs + bne, two
 * instructions per pass) is timed for 200,000 and 400,000 passes and the difference gives
 * ticks per 400,000 instructions (the fixed overhead of a measurement cancels). Each step of
 * the trace (trace_data.h, as for qemu_main.c) is then timed alone: ticks between two SysTick
 * reads, less the ticks of an empty measurement.
 *
 * Stack: before the steps, the 16 KiB below the current stack pointer are painted with a
 * pattern; after them, the lowest word no longer holding it gives the deepest stack any step
 * reached (libgcc's and libm's routines included), in bytes below main's stack pointer.
 *
 * Output (semihosting; every line a comment, so parse_replay_output ignores them):
 *   # count ticks_per_400000_insns=T empty_ticks=E n=N
 *   # stack peak_bytes=S painted_bytes=P
 *   # step K TICKS           (one line per step)
 *   # done
 */
#include <stdint.h>
#include <stdio.h>

#include "smampc.h"
#include "trace_data.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define PAINT_WORDS 4096u
#define PAINT 0xA5C3E1F0u

static uint32_t step_ticks[SMAMPC_TRACE_N];

static inline uint32_t now(void) { return SYST_CVR; } /* counts down, 24 bits */

static uint32_t elapsed(uint32_t t0, uint32_t t1) { return (t0 - t1) & 0xFFFFFFu; }

__attribute__((noinline)) static void known_loop(uint32_t n) {
  __asm volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n)::"cc");
}

static uint32_t time_loop(uint32_t n) {
  uint32_t t0 = now();
  known_loop(n);
  return elapsed(t0, now());
}

static uintptr_t stack_pointer(void) {
  uintptr_t sp;
  __asm volatile("mov %0, sp" : "=r"(sp));
  return sp;
}

/* paint PAINT_WORDS words below this function's own frame; returns the lowest painted word */
__attribute__((noinline)) static volatile uint32_t *paint_stack(void) {
  volatile uint32_t *top = (volatile uint32_t *)((stack_pointer() - 64u) & ~(uintptr_t)3u);
  volatile uint32_t *p = top - PAINT_WORDS;
  while (p < top) *p++ = PAINT;
  return top - PAINT_WORDS;
}

int main(void) {
  static smampc_state s; /* .bss, as firmware keeps it */
  volatile uint32_t *low, *p;
  uintptr_t sp_main;
  uint32_t t0, empty, ticks;
  long k;

  SYST_RVR = 0xFFFFFFu;
  SYST_CVR = 0u;
  SYST_CSR = 5u; /* enable, processor clock, no interrupt */
  ticks = time_loop(400000u) - time_loop(200000u) + time_loop(400000u) - time_loop(200000u);
  t0 = now();
  empty = elapsed(t0, now());
  if (smampc_init(&s, NULL) != SMAMPC_OK) {
    printf("# init failed\n");
    return 1;
  }
  if (!SMAMPC_TRACE_START(&s)) { /* the trace's start, as the Python run was reset */
    printf("# history refused\n");
    return 1;
  }
  sp_main = stack_pointer();
  low = paint_stack();
  for (k = 0; k < SMAMPC_TRACE_N; ++k) {
    t0 = now();
    (void)smampc_step(&s, smampc_trace_y[k], smampc_trace_w[k]);
    step_ticks[k] = elapsed(t0, now());
  }
  for (p = low; p < low + PAINT_WORDS && *p == PAINT; ++p) {
  }
  printf("# count ticks_per_400000_insns=%lu empty_ticks=%lu n=%d\n", (unsigned long)ticks / 2u,
         (unsigned long)empty, SMAMPC_TRACE_N);
  printf("# stack peak_bytes=%lu painted_bytes=%lu\n", (unsigned long)(sp_main - (uintptr_t)p),
         (unsigned long)(sp_main - (uintptr_t)low));
  for (k = 0; k < SMAMPC_TRACE_N; ++k) printf("# step %ld %lu\n", k, (unsigned long)step_ticks[k]);
  printf("# done\n");
  return 0;
}
