"""Benchmark the generated C step: tight C loop, ctypes from Python, CasADi from Python.

Run: ``.venv/bin/python benchmarks/bench_codegen.py``. Uses ``smampc.adaptive``'s step Function
when ``build_step_function`` exists, otherwise the pipeline's reference step
(``smampc.codegen.reference_step_function``). All rows are measured in this run; ratios are
against the C tight loop.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from smampc.codegen import (
    CompiledController,
    build_host,
    generate,
    reference_step_function,
)
from smampc.codegen._cli import resolve_step_function
from smampc.codegen._generate import templates_dir


def _step_function():
    try:
        step, man = resolve_step_function()
        return step, dict(man), "smampc.adaptive.build_step_function()"
    except RuntimeError:
        step, man = reference_step_function()
        return step, man, "reference_step_function() (smampc.adaptive not available)"


def _trace(n: int, nw: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    r = np.repeat(rng.uniform(1.0, 6.0, n // 50 + 2), 50)[: n + nw]
    w = np.stack([r[k : k + nw] for k in range(n)])
    y = np.empty(n)
    pos, u = 0.0, 0.0
    for k in range(n):
        pos = 0.9 * pos + 1.5 * u + rng.normal(0.0, 0.02)
        y[k] = pos
        u = float(np.clip(u + 0.05 * (w[k, 0] - pos), 0.0, 0.85))
    return y, w


def _median_per_call(fn, n_calls: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        for k in range(n_calls):
            fn(k)
        times.append((time.perf_counter_ns() - t0) / n_calls)
    return statistics.median(times)


def main() -> int:
    step, man, source = _step_function()
    nw = step.nnz_in(2)
    n = 2000
    y, w = _trace(n, nw)
    with tempfile.TemporaryDirectory(prefix="smampc_bench_") as tmp:
        root = Path(tmp)
        csv = root / "trace.csv"
        csv.write_text("".join(",".join(repr(float(v)) for v in [y[k], *w[k]]) + "\n"
                               for k in range(n)))
        rows: list[tuple[str, float]] = []
        for prec in ("double", "float"):
            g = generate(step, man, root / f"gen_{prec}", precision=prec)
            b = build_host(g.out_dir, root / f"build_{prec}", opt="-O2", replay=False,
                           extra_programs={"bench": [templates_dir() / "bench_main.c"]})
            out = subprocess.run([str(b.executables["bench"]), str(csv), "200"],
                                 capture_output=True, text=True, check=True).stdout
            ns = float(out.split("median_ns=")[1].split()[0])
            rows.append((f"C tight loop, {prec} (-O2, gcc)", ns))
            if prec == "double":
                ctl = CompiledController(b.shared_library, g.manifest)
                ctl.reset()
                ns_ct = _median_per_call(lambda k, c=ctl: c.step(y[k], w[k]), n, 5)
                rows.append(("ctypes CompiledController.step from Python", ns_ct))
        x0 = np.array(man["x0"], dtype=float)
        p0 = np.array(man["p0"], dtype=float)
        state = {"x": x0}

        def casadi_call(k: int) -> None:
            _, xn, _ = step(state["x"], y[k], w[k], p0)
            state["x"] = np.array(xn).ravel()

        rows.append(("casadi.Function called from Python", _median_per_call(casadi_call, n, 3)))
    base = rows[0][1]
    print(f"step Function: {source}; trace {n} steps; NX={step.nnz_in(0)} NW={nw}")
    print(f"{'implementation':48s} {'median ns/step':>15s} {'ratio vs C double':>18s}")
    for name, ns in rows:
        print(f"{name:48s} {ns:15.1f} {ns / base:18.1f}")
    ct = dict(rows)["ctypes CompiledController.step from Python"]
    print(f"ctypes call overhead ≈ {ct - base:.0f} ns per step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
