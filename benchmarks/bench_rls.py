"""Median time per RLS update: classic (numpy), Bierman UD (numpy), CasADi UD Function.

n = 9 (the paper's na + nb). Each variant runs the same random record; reported are medians
over repeats of the per-update mean, and ratios against the classic numpy estimator measured
in the same run. Two net configurations: none (eqs. 13a–c) and SafetyNets.sma_default().

Run: ``.venv/bin/python benchmarks/bench_rls.py``
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Callable

import casadi as ca
import numpy as np

from smampc.identification import (
    BiermanRLS,
    RecursiveLeastSquares,
    SafetyNets,
    jit_function,
    pack_u,
    ud_run,
    ud_soak,
    ud_update_function,
)

N, STEPS, REPEATS, SOAK_STEPS = 9, 2000, 5, 200_000


def _median_us(run: Callable[[], None], steps: int) -> float:
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        run()
        times.append((time.perf_counter() - t0) / steps * 1e6)
    return statistics.median(times)


def bench(nets: SafetyNets, Phi: np.ndarray, y: np.ndarray, tmp: str) -> dict[str, float]:
    """Median µs per update of each variant for one net configuration."""
    results: dict[str, float] = {}
    for name, cls in (("classic numpy", RecursiveLeastSquares), ("UD numpy", BiermanRLS)):

        def run(cls: type = cls) -> None:
            est = cls(N, forgetting=0.98, p0=10.0, safety=nets)
            for k in range(STEPS):
                est.update(Phi[k], y[k])

        results[name] = _median_us(run, STEPS)
    fn = ud_update_function(N, forgetting=0.98, safety=nets)
    ref = BiermanRLS(N, forgetting=0.98, p0=10.0)
    th0, u0, d0 = ref.theta, pack_u(ref.U), ref.D

    def call_loop() -> None:
        theta, u, d = th0, u0, d0
        for k in range(STEPS):
            theta, u, d, _, _ = fn(theta, u, d, Phi[k], y[k])

    results["CasADi UD, call per step"] = _median_us(call_loop, STEPS)
    fj = jit_function(fn, directory=tmp)  # dropped before tmp is removed
    for name, f in (("CasADi UD, mapaccum (VM)", fn), ("CasADi UD, mapaccum (JIT)", fj)):

        def run_acc(f: ca.Function = f) -> None:
            for _ in ud_run(f, th0, u0, d0, Phi.T, y, n_steps=STEPS, chunk=STEPS):
                pass

        results[name] = _median_us(run_acc, STEPS)
    del fj

    # the soak path: fold with running statistics, no per-step outputs (constant φ)
    def run_soak() -> None:
        ud_soak(fn, th0, u0, d0, Phi[0], float(y[0]), n_steps=SOAK_STEPS)

    t0 = time.perf_counter()
    run_soak()  # the first call compiles (cached afterwards): reported separately
    compile_and_run = time.perf_counter() - t0
    results["CasADi UD, fold soak (JIT)*"] = _median_us(run_soak, SOAK_STEPS)
    results["  (first soak call incl. compile, us/update)"] = compile_and_run / SOAK_STEPS * 1e6
    return results


def main() -> None:
    rng = np.random.default_rng(0)
    th = rng.normal(size=N) * 0.2
    Phi = rng.normal(size=(STEPS, N)) * 0.3
    y = Phi @ th + 0.02 * rng.normal(size=STEPS)
    with tempfile.TemporaryDirectory() as tmp:
        for label, nets in (("no nets", SafetyNets()), ("SMA nets", SafetyNets.sma_default(5))):
            results = bench(nets, Phi, y, tmp)
            base = results["classic numpy"]
            print(f"RLS update, n = {N}, {label} (median of {REPEATS} x {STEPS} updates)")
            for name, us in results.items():
                print(f"  {name:28s} {us:9.2f} us/update   x{us / base:6.2f} vs classic numpy")
            print("  * constant φ (the soak workload), statistics kept, no per-step outputs")


if __name__ == "__main__":
    main()
