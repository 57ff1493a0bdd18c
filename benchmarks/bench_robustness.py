"""Benchmark of the robustness study: runs per second, and scaling from 1 to 2 workers.

Usage: ``python benchmarks/bench_robustness.py [N]`` (default N = 8 wires, all experiments and
controllers). Prints the wall time and runs/s of the in-process (synchronous) baseline and of
a LocalCluster with 1 and 2 worker processes, measured in the same run, and their ratios.
"""

from __future__ import annotations

import statistics
import sys
import time

from smampc.experiments.robustness import RobustnessSettings, run_study


def _time(settings: RobustnessSettings, scheduler: str | None, workers: int, repeat: int
          ) -> tuple[float, int]:
    walls, runs = [], 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        rec = run_study(settings, scheduler=scheduler, workers=workers, progress=False)
        walls.append(time.perf_counter() - t0)
        runs = len([r for r in rec if "error" not in r])
    return statistics.median(walls), runs


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    s = RobustnessSettings(n=n, seed=11)
    base, runs = _time(s, "synchronous", 1, 1)
    print(f"synchronous (baseline): {base:.1f} s, {runs / base:.2f} runs/s")
    for w in (1, 2):
        wall, runs = _time(s, None, w, 1)
        print(f"LocalCluster {w} worker(s): {wall:.1f} s, {runs / wall:.2f} runs/s, "
              f"speed-up vs synchronous {base / wall:.2f}x")


if __name__ == "__main__":
    main()
