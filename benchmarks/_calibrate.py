"""Calibration shared by the benchmarks: host, one-core pinning, dependent-latency loops, floors.

Every benchmark prints, before its table,

* the host: CPU model, the frequency the OS reports, cores, load average (timings on a shared
  machine are only comparable at a stated load);
* the core it is pinned to (``os.sched_setaffinity``; the C programs it starts inherit it);
* a calibration in C (``-O2 -ffp-contract=off``, no fast-math): the latency of a dependent
  multiply–add pair ``x = x·a + b``, of a dependent division ``x = 3.3 / x`` and of a
  dependent square root (``x = sqrt(x) + 0.7``, less the add's half of the pair; operands
  away from 1, where dividers and square roots take early exits),
  each the minimum of 101 runs of 2·10⁵ iterations (≈ 1 ms each: shorter than a scheduler
  time slice, so the minimum is a run nobody preempted — on a loaded machine the median is
  not a latency but a share of the CPU; the median is printed beside it). The table of
  :mod:`smampc.codegen._floor` charges 3 + 3 cycles to the pair, so one *table cycle* on
  this host is ``pair / 6`` ns (its inverse is the frequency estimate, in GHz); the measured
  division and square root are printed in those cycles beside the table's 13 and 20.

A step's floor in ns is then ``max(critical path, n_arith / 4)`` table cycles × the table cycle
(:func:`floor_ns`), measured in the same run as the step, so the ratio ``median / floor`` is
comparable across hosts and loads where absolute nanoseconds are not.
"""

from __future__ import annotations

import os
import platform
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca

from smampc.codegen._build import find_compiler
from smampc.codegen._floor import ISSUE_WIDTH, LATENCY, FloorAnalysis, step_floor

_CALIB_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
static double now(void) {
  struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}
static int cmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b; return (x > y) - (x < y);
}
#define N 200000L
#define R 101
int main(void) {
  volatile double va = 0.9999999, vb = 1e-7, vc = 3.3, vd = 0.7;
  double a = va, b = vb, c = vc, d = vd, x, t0, tm[R], td[R], ts[R];
  double sink = 0.0;
  long i; int r;
  for (r = 0; r < R; ++r) {
    x = 1.0; t0 = now();
    for (i = 0; i < N; ++i) x = x * a + b;       /* dependent multiply, then add */
    tm[r] = (now() - t0) / N; sink += x;
    x = 1.7; t0 = now();
    for (i = 0; i < N; ++i) x = c / x;           /* dependent division: 1.94…, 1.7, … */
    td[r] = (now() - t0) / N; sink += x;
    x = 2.0; t0 = now();
    for (i = 0; i < N; ++i) x = sqrt(x) + d;     /* dependent sqrt + add (x → 1.96…) */
    ts[r] = (now() - t0) / N; sink += x;
  }
  qsort(tm, R, sizeof tm[0], cmp); qsort(td, R, sizeof td[0], cmp); qsort(ts, R, sizeof ts[0], cmp);
  printf("madd_ns=%.5f div_ns=%.5f sqrt_ns=%.5f madd_median_ns=%.5f sink=%g\n",
         tm[0], td[0], ts[0], tm[R / 2], sink);
  return 0;
}
"""


@dataclass(frozen=True)
class Calibration:
    """The host's measured latencies (ns) and what follows from them."""

    madd_ns: float
    div_ns: float
    sqrt_ns: float
    madd_median_ns: float = float("nan")

    @property
    def cycle_ns(self) -> float:
        """One table cycle on this host: the multiply–add pair / (3 + 3)."""
        return self.madd_ns / (LATENCY[ca.OP_MUL] + LATENCY[ca.OP_ADD])

    @property
    def ghz(self) -> float:
        """Frequency estimate: table cycles per ns."""
        return 1.0 / self.cycle_ns


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform.processor()`` elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def reported_mhz() -> str:
    """The clock the OS reports (``cpu MHz`` of ``/proc/cpuinfo``), or "n/a"."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("cpu MHz"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "n/a"


def pin_to_one_core() -> str:
    """Pin this process (and the programs it starts) to its last allowed CPU, if possible."""
    if not hasattr(os, "sched_setaffinity"):
        return "not pinned (no sched_setaffinity on this OS)"
    cpus = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpus[-1]})
    return f"pinned to CPU {cpus[-1]} (of {len(cpus)} allowed)"


def load() -> str:
    """The 1/5/15-minute load averages."""
    try:
        a, b, c = os.getloadavg()
    except OSError:
        return "n/a"
    return f"{a:.2f} {b:.2f} {c:.2f}"


def calibrate(compiler: str | None = None) -> Calibration:
    """Compile and run the latency loops (median of 21 runs each)."""
    cc = find_compiler(compiler)
    with tempfile.TemporaryDirectory(prefix="smampc_calib_") as tmp:
        src = Path(tmp) / "calib.c"
        exe = Path(tmp) / "calib"
        src.write_text(_CALIB_C)
        subprocess.run([cc, "-std=c99", "-O2", "-ffp-contract=off", str(src), "-lm", "-o",
                        str(exe)], check=True, capture_output=True)
        out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    vals = dict(kv.split("=") for kv in out.split())
    madd = float(vals["madd_ns"])
    # the sqrt loop's chain is sqrt + add: the add's share (half the pair) taken off
    return Calibration(madd, float(vals["div_ns"]), float(vals["sqrt_ns"]) - madd / 2.0,
                       float(vals["madd_median_ns"]))


def floor_ns(fa: FloorAnalysis, cal: Calibration) -> float:
    """The floor of ``fa`` in ns on the calibrated host."""
    return fa.floor_cycles * cal.cycle_ns


def floors(named: dict[str, Any]) -> dict[str, FloorAnalysis]:
    """:func:`smampc.codegen._floor.step_floor` of every named SX Function."""
    return {k: step_floor(f) for k, f in named.items()}


def header(cal: Calibration, pinned: str) -> str:
    """The host and calibration lines every benchmark prints first."""
    n_cpu = os.cpu_count()
    return "\n".join([
        f"host: {cpu_model()}, {n_cpu} CPUs, OS-reported clock {reported_mhz()} MHz; "
        f"load average {load()}; {pinned}",
        f"calibration (C, -O2, dependent chains, min of 101 × 2e5): multiply–add pair "
        f"{cal.madd_ns:.3f} ns (median {cal.madd_median_ns:.3f}) → 1 table cycle = "
        f"{cal.cycle_ns:.4f} ns "
        f"(frequency estimate {cal.ghz:.2f} GHz); divide {cal.div_ns:.3f} ns = "
        f"{cal.div_ns / cal.cycle_ns:.1f} cycles (table {LATENCY[ca.OP_DIV]}); sqrt "
        f"{cal.sqrt_ns:.3f} ns = {cal.sqrt_ns / cal.cycle_ns:.1f} cycles "
        f"(table {LATENCY[ca.OP_SQRT]})",
        f"floor = max(critical path, arithmetic instructions / {ISSUE_WIDTH}) table cycles, from "
        "the CasADi instruction list (smampc.codegen._floor: div 13, mul/add/sub 3, "
        "compare/select/logic/fabs 1, sqrt 20)",
    ])


def floor_line(name: str, fa: FloorAnalysis, cal: Calibration) -> str:
    """One line per Function: instructions, critical path, issue bound, floor in ns."""
    path = ", ".join(f"{k} {v}" for k, v in fa.path_ops.most_common(4))
    return (f"  {name:34s} {fa.n_instructions:6d} instr, {fa.n_arithmetic:5d} arith; "
            f"critical path {fa.critical_path:5d} cy ({fa.path_ops['div']} div; {path}), "
            f"issue {fa.issue_bound:7.1f} cy → floor {fa.floor_cycles:6.1f} cy "
            f"= {floor_ns(fa, cal):7.1f} ns ({fa.bound_by})")
