"""Benchmark: the whole ``smampc reproduce`` suite (target ≤ 60 s on 2 cores).

Prints the stage times of one full run and, as baselines measured in the same run, the
tracking bound with the plant's own 5 ms RK4 inside IPOPT (``max_substep=None``) against the
default 20 ms optimisation model, on the 80 s sine.

    .venv/bin/python benchmarks/bench_reproduce.py [--quick]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from smampc.experiments import EXPERIMENTS
from smampc.experiments.bound import BoundSettings, tracking_bound
from smampc.experiments.reproduce import run_suite, write_outputs


def main() -> int:
    quick = "--quick" in sys.argv
    t0 = time.perf_counter()
    suite = run_suite(seed=0, quick=quick)
    with tempfile.TemporaryDirectory() as tmp:
        write_outputs(suite, Path(tmp))
    total = time.perf_counter() - t0
    print(f"suite ({'quick' if quick else 'full'}): total {total:.1f} s (target <= 60 s)")
    for k, v in suite.stage_times.items():
        print(f"  {k:18s} {v:6.2f} s")
    spec = EXPERIMENTS["sine80"]
    rig = suite.rig
    warm = suite.results["sine80"]["cgpc"].current
    times = {}
    for label, sub in (("20 ms RK4 (default)", 0.02), ("5 ms RK4 (plant's)", None)):
        t1 = time.perf_counter()
        b = tracking_bound(spec.reference, rig.initial_params,
                           duration=spec.run_duration(quick), window=spec.window,
                           warm_start=warm, settings=BoundSettings(block=8, max_substep=sub))
        times[label] = time.perf_counter() - t1
        print(f"bound sine80, {label}: {times[label]:.1f} s, RMSE {b.rmse_mm:.4f} mm "
              f"({b.status}, {b.iterations} it)")
    base, fast = times["5 ms RK4 (plant's)"], times["20 ms RK4 (default)"]
    print(f"speed-up of the 20 ms optimisation model: {base / fast:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
