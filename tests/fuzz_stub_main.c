/* A libFuzzer-free driver for examples/fuzz/fuzz_step.c (for compilers without libFuzzer):
 * feeds argv[1] pseudo-random 48-byte inputs (seed argv[2]), a third of them changing the
 * current limit; the harness aborts on any invariant failure. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerInitialize(int *argc, char ***argv);

int main(int argc, char **argv) {
  uint8_t buf[48];
  long runs = argc > 1 ? atol(argv[1]) : 1000, r;
  unsigned long x = argc > 2 ? strtoul(argv[2], NULL, 10) : 1UL;
  size_t i;
  LLVMFuzzerInitialize(&argc, &argv);
  for (r = 0; r < runs; ++r) {
    for (i = 0; i < sizeof buf; ++i) {
      x = x * 6364136223846793005UL + 1442695040888963407UL; /* LCG, seeded */
      buf[i] = (uint8_t)(x >> 56);
    }
    if (r % 3 == 0) buf[1] = 7; /* a run-time limit change first */
    LLVMFuzzerTestOneInput(buf, sizeof buf);
  }
  printf("runs=%ld\n", runs);
  return 0;
}
