"""Step times of the physics-model MPC over a sine20 run: Python (compiled and pure CasADi
VM) and the generated C on the host.

Usage::

    .venv/bin/python benchmarks/bench_pmpc.py [--steps 200] [--horizon 50] [--no-vm]
        [--callgrind] [--cortex-m4 [--m4-steps 60]]

Method: a closed loop of ``PhysicsMpc`` (the suite's default tuning unless ``--horizon``)
on the simulated nominal wire, started at the hold of 2.5 mm, following the sine20 reference
(2.5 ± 1.5 mm, period 20 s) for ``--steps`` samples; every ``step`` is timed alone with
``time.process_time`` (CPU time of this process). The recorded trace is then replayed
through the generated C (``smampc.codegen.pmpc_c``, gcc ``-O2``, double), whose replay
program times each ``pmpc_step`` with ``clock()`` (CPU time) — the C commands are checked
equal to the Python ones to the bit first. The pure-VM row re-runs the same trace with
``compiled=False`` (its first ``--vm-steps`` samples: it is slow). Figures: median and p99
(and max), ms. The load average at start and end is printed: on a shared machine every
figure is inflated by the load.

``--callgrind`` also counts the instructions of every C ``pmpc_step`` under valgrind's
callgrind (``--toggle-collect=pmpc_step --dump-after=pmpc_step``: one count per step, the
same binary): a figure that does not depend on the machine's load (median, p99, max, mean,
millions). ``--cortex-m4`` measures the embedded tuning (:data:`smampc.pmpc.EMBEDDED_TUNING`)
instead of the timing rows' tuning as the test suite's Cortex-M4F build does, over
``--m4-steps`` samples of its own closed-loop sine20 run: generated in float, built with
``arm-none-eabi-gcc -O2``, run under QEMU (mps2-an386, ``-icount shift=0``); instructions per
step (median, max), ``pmpc.o``'s flash and ``sizeof(pmpc_state)``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from smampc.codegen.pmpc_c import build_pmpc_host, generate_pmpc
from smampc.experiments import settle_current
from smampc.plant import SmaActuator, SmaParameters
from smampc.pmpc import PhysicsMpc, PhysicsMpcSettings

_TIMED_MAIN = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "pmpc.h"
int main(void) {
  static pmpc_state s;
  static double w[PMPC_N + 1];
  double y;
  char tok[64];
  int i;
  pmpc_init(&s);
  while (scanf("%63s", tok) == 1) {
    clock_t t0, t1;
    double u;
    y = strtod(tok, NULL);
    for (i = 0; i <= PMPC_N; ++i) {
      if (scanf("%63s", tok) != 1) return 1;
      w[i] = strtod(tok, NULL);
    }
    t0 = clock();
    u = pmpc_step(&s, y, w);
    t1 = clock();
    printf("%.17g %.9g\n", u, (double)(t1 - t0) / CLOCKS_PER_SEC);
  }
  return 0;
}
"""


def _stats(t: np.ndarray) -> str:
    ms = 1e3 * np.asarray(t)
    return (f"median {np.median(ms):7.2f} ms   p99 {np.percentile(ms, 99):7.2f} ms   "
            f"max {ms.max():7.2f} ms   (n = {ms.size})")


def _sine20(k: int, n: int) -> np.ndarray:
    t = (k + np.arange(n + 1)) * 0.1
    return 2.5 + 1.5 * np.sin(2.0 * np.pi * t / 20.0)


def _run(ctrl: PhysicsMpc, params: SmaParameters, i0: float, steps: int):
    plant = SmaActuator(params, seed=0)
    y = plant.step(i0)
    ys, ws, us, ts = [], [], [], []
    for k in range(steps):
        w = _sine20(k, ctrl.horizon)
        t0 = time.process_time()
        u = ctrl.step(y, w)
        ts.append(time.process_time() - t0)
        ys.append(y)
        ws.append(w)
        us.append(u)
        y = plant.step(u)
    return np.array(ys), np.array(ws), np.array(us), np.array(ts)


def _callgrind(exe: Path, stdin: str, work: Path) -> np.ndarray:
    """Instructions of every ``pmpc_step`` call of ``exe`` (callgrind, one dump per call)."""
    dumps = work / "callgrind"
    dumps.mkdir()
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={dumps / 'cg.out'}",
                    "--toggle-collect=pmpc_step", "--dump-after=pmpc_step", str(exe)],
                   input=stdin, capture_output=True, text=True, check=True)
    counts = []
    for f in sorted(dumps.iterdir()):
        m = re.search(r"^(?:summary|totals): (\d+)", f.read_text(), re.M)
        if m and int(m.group(1)) > 0:
            counts.append(int(m.group(1)))
    return np.array(counts, dtype=float)


def _mstats(v: np.ndarray) -> str:
    m = np.asarray(v) / 1e6
    return (f"median {np.median(m):7.2f} M   p99 {np.percentile(m, 99):7.2f} M   "
            f"max {m.max():7.2f} M   mean {m.mean():7.2f} M   (n = {m.size})")


def _cortex_m4(p: SmaParameters, i0: float, steps: int) -> None:
    from smampc.codegen.pmpc_c import build_pmpc_cortex_m4, run_pmpc_qemu
    from smampc.pmpc import EMBEDDED_TUNING

    s = PhysicsMpcSettings(**EMBEDDED_TUNING)
    ctrl = PhysicsMpc(i0, settings=s)
    ys, ws, us, _ = _run(ctrl, p, i0, steps)
    with tempfile.TemporaryDirectory(prefix="bench_pmpc_m4_") as tmp:
        root = Path(tmp)
        generate_pmpc(root / "gen", s, theta=ctrl.theta, hold_current=i0, precision="float")
        cb = build_pmpc_cortex_m4(root / "gen", root / "arm", ys, ws, opt="-O2")
        run = run_pmpc_qemu(cb.elf, timeout=1800)
    dev = float(np.max(np.abs(run.u - us)))
    print(f"Cortex-M4F, embedded tuning, float, -O2, QEMU: {_mstats(run.instructions)} "
          f"instructions per step; pmpc.o flash {cb.controller_size.flash} B, pmpc_state "
          f"{run.state_bytes} B; max |u_float - u_python| = {dev:.3g} A")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--horizon", type=int, default=None)
    ap.add_argument("--vm-steps", type=int, default=40)
    ap.add_argument("--no-vm", action="store_true")
    ap.add_argument("--callgrind", action="store_true",
                    help="also count the C step's instructions under callgrind")
    ap.add_argument("--cortex-m4", action="store_true",
                    help="also measure the embedded tuning on the Cortex-M4F (QEMU)")
    ap.add_argument("--m4-steps", type=int, default=60)
    args = ap.parse_args()
    print(f"load average at start: {os.getloadavg()}")
    kw = {}
    if args.horizon is not None:
        kw = {"horizon": args.horizon,
              "candidate_lengths": tuple(m for m in PhysicsMpcSettings.candidate_lengths
                                         if m < args.horizon)}
    p = SmaParameters()
    i0, state = settle_current(p, 2.5)
    p = dataclasses.replace(p, initial_temperature=float(state[0]),
                            initial_martensite=float(state[1]))
    s = PhysicsMpcSettings(**kw)
    t0 = time.perf_counter()
    ctrl = PhysicsMpc(i0, settings=s)
    print(f"N = {s.horizon}; Python controller built (compiled={ctrl.compiled}) in "
          f"{time.perf_counter() - t0:.1f} s")
    ys, ws, us, ts = _run(ctrl, p, i0, args.steps)
    print(f"Python, compiled      : {_stats(ts)}")
    with tempfile.TemporaryDirectory(prefix="bench_pmpc_") as tmp:
        root = Path(tmp)
        generate_pmpc(root / "gen", s, theta=ctrl.theta, hold_current=i0)
        (root / "gen" / "timed_main.c").write_text(_TIMED_MAIN)
        b = build_pmpc_host(root / "gen", root / "build", opt="-O2")
        exe = root / "build" / "pmpc_timed"
        subprocess.run(["gcc", *b.flags, f"-I{root / 'gen'}", "-o", str(exe),
                        str(root / "gen" / "timed_main.c"), str(root / "gen" / "pmpc.c"),
                        "-lm"], check=True)
        lines = [" ".join(repr(float(v)) for v in (y, *w)) for y, w in zip(ys, ws, strict=True)]
        out = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True,
                             text=True, check=True).stdout.split()
        uc = np.array(out[0::2], dtype=float)
        tc = np.array(out[1::2], dtype=float)
        same = bool(np.array_equal(uc, us))
        print(f"C (gcc -O2, double)   : {_stats(tc)}   bit-identical to Python: {same}")
        if args.callgrind:
            if shutil.which("valgrind") is None:
                print("C instructions        : valgrind not found")
            else:
                counts = _callgrind(exe, "\n".join(lines) + "\n", root)
                print(f"C instructions        : {_mstats(counts)} per step (callgrind)")
    if not args.no_vm:
        vm = PhysicsMpc(i0, settings=dataclasses.replace(s, compiled=False))
        n_vm = min(args.vm_steps, args.steps)
        tv = []
        for y, w in zip(ys[:n_vm], ws[:n_vm], strict=True):
            t0 = time.process_time()
            vm.step(y, w)
            tv.append(time.process_time() - t0)
        print(f"Python, CasADi VM     : {_stats(np.array(tv))}")
    if args.cortex_m4:
        _cortex_m4(p, i0, args.m4_steps)
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
