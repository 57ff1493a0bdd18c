"""Speed of the SMA wire simulator: 80 s of plant at Ts = 0.1 s (800 hold intervals).

Measures, in one run and on one core:

* ``SmaActuator.step`` called 800 times (the closed-loop path),
* one ``SmaActuator.simulate`` call over 800 intervals (CasADi ``mapaccum``),
* the baseline: the same model and the same RK4 (same substeps) in plain Python floats
  (``smampc.plant._integrator.python_interval``), 800 intervals.

Prints medians, the factor over real time and the ratio to the baseline. Target (issue 2):
80 s of plant in ≤ 80 ms (≥ 1000× real time). Run: ``.venv/bin/python benchmarks/bench_plant.py``.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np

from smampc.plant import SmaActuator, SmaParameters
from smampc.plant import _integrator as integ

N = 800
REPEATS = 9
BASELINE_REPEATS = 3


def _programme() -> np.ndarray:
    """A closed-loop-like current: heating bursts, holds and cooling, inside [0, 0.85] A."""
    rng = np.random.default_rng(0)
    t = np.arange(N) * 0.1
    u = 0.45 + 0.3 * np.sin(2 * np.pi * t / 20.0) + 0.05 * rng.standard_normal(N)
    return np.clip(u, 0.0, 0.85)


def _median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    params = SmaParameters()
    u = _programme()
    sim_seconds = N * params.dt

    t0 = time.perf_counter()
    act = SmaActuator(params, seed=0)
    t_build = time.perf_counter() - t0  # includes the first CasADi build when not cached

    def run_steps() -> None:
        act.reset()
        for v in u:
            act.step(float(v))

    def run_simulate() -> None:
        act.reset()
        act.simulate(u)

    t0 = time.perf_counter()
    run_simulate()  # builds the power-of-two mapaccum chunks (cached afterwards)
    t_first_sim = time.perf_counter() - t0
    run_steps()

    def run_python() -> None:
        z = [float(v) for v in integ.initial_state(params)]
        for v in u:
            z = integ.python_interval(params, z, float(v), params.dt)

    t_step = _median_time(run_steps, REPEATS)
    t_sim = _median_time(run_simulate, REPEATS)
    t_py = _median_time(run_python, BASELINE_REPEATS)

    print(f"plant benchmark: {N} intervals of {params.dt:g} s = {sim_seconds:g} s of plant, "
          f"RK4 with {integ.n_substeps(params)} substeps per interval")
    print(f"  actuator construction (incl. CasADi build if uncached): {1e3 * t_build:8.1f} ms")
    print(f"  first simulate (builds mapaccum chunks 512+256+32):   {1e3 * t_first_sim:8.1f} ms")
    rows = [
        ("800 x step (CasADi, FunctionBuffer)", t_step),
        ("1 x simulate (CasADi mapaccum)", t_sim),
        ("baseline: plain-Python RK4, same model", t_py),
    ]
    for name, t in rows:
        print(f"  {name:<40} median {1e3 * t:8.1f} ms  {sim_seconds / t:8.0f}x real time  "
              f"{t_py / t:6.1f}x vs baseline")
    target = 0.080
    for name, t in rows[:2]:
        verdict = "meets" if t <= target else "MISSES"
        print(f"  {name}: {verdict} the 80 ms target ({1e3 * t:.1f} ms)")


if __name__ == "__main__":
    main()
