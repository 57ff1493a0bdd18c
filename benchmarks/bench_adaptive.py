"""Per-step time of AdaptiveGpc.step (closed form and constrained QP), paper tuning.

Baselines measured in the same run:

* ``numpy recomposition``: the same sample written straightforwardly in numpy — BiermanRLS
  update (numpy), then a fresh ``Gpc`` law from θ (rebuilding G, the Diophantine recursion and
  the solve), then the clamp;
* ``CasADi law only``: the GPC law Function alone (``gpc_graph(...).law``).

``AdaptiveGpc.step`` is timed with each backend (:mod:`smampc.codegen._native`: the compiled
extension module, and the CasADi fallback), both giving the same numbers to the bit. The run is
pinned to one core and prints the host, its load and the calibration first
(``benchmarks/_calibrate.py``); the closed-form rows give their ratio to the step's floor.

Run: ``.venv/bin/python benchmarks/bench_adaptive.py``
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time

import numpy as np
from _calibrate import calibrate, floor_ns, header, load, pin_to_one_core

from smampc.adaptive import AdaptiveGpc, AdaptiveGpcSettings
from smampc.codegen._floor import step_floor
from smampc.codegen._native import StepBackend
from smampc.gpc import Gpc, gpc_graph
from smampc.identification import BiermanRLS
from smampc.model import Carima

MODEL = Carima([1.0, -0.98, 0.0, 0.0, 0.0, 0.0], [0.1, 0.05, 0.03, 0.02], delay=3, dt=0.1)
N = 400
REPEATS = 5


def _trace() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    t = np.arange(N + 30)
    y = 2.5 + np.sin(2 * np.pi * t / 80.0) + 0.005 * rng.normal(size=t.size)
    w = 2.5 + np.sin(2 * np.pi * (t + 3) / 80.0)
    return y, w


def _time_controller(ctrl: AdaptiveGpc, y: np.ndarray, w: np.ndarray) -> float:
    runs = []
    for _ in range(REPEATS):
        ctrl.reset()
        t0 = time.perf_counter()
        for k in range(N):
            ctrl.step(y[k], w[k : k + 21])
        runs.append((time.perf_counter() - t0) / N)
    return statistics.median(runs)


def _time_numpy(y: np.ndarray, w: np.ndarray) -> float:
    s = AdaptiveGpcSettings()
    runs = []
    for _ in range(REPEATS):
        rls = BiermanRLS(9, forgetting=s.forgetting, p0=s.p0, theta0=MODEL.theta, safety=s.nets)
        yh = np.full(6, y[0])
        dh = np.zeros(7)
        u_prev = 0.0
        t0 = time.perf_counter()
        for k in range(N):
            phi = np.concatenate([-(yh[:-1] - yh[1:]), dh[3:7]])
            rls.update(phi, y[k] - yh[0])
            law = Gpc(Carima.from_theta(rls.theta, 5, 4, delay=3, dt=0.1),
                      n1=4, n2=20, nu=7, move_weight=0.25)
            du = law.increment(np.concatenate([[y[k]], yh[:5]]), dh, w[k + 4 : k + 21])
            u = min(max(u_prev + du, 0.0), 0.85)
            dh = np.concatenate([[u - u_prev], dh[:-1]])
            yh = np.concatenate([[y[k]], yh[:-1]])
            u_prev = u
        runs.append((time.perf_counter() - t0) / N)
    return statistics.median(runs)


def _time_law() -> float:
    law = gpc_graph(5, 4, 3, 4, 20, 7, 0.25).law
    th = MODEL.theta
    yp, dp, w = np.ones(6), np.zeros(6), np.ones(17)
    runs = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(N):
            law(th, yp, dp, w)
        runs.append((time.perf_counter() - t0) / N)
    return statistics.median(runs)


def _backend(ctrl: AdaptiveGpc, mode: str) -> AdaptiveGpc:
    if ctrl.settings.law == "closed":
        ctrl._step_fn = StepBackend(ctrl.graph.step, mode=mode)
    else:
        g = ctrl.graph
        ctrl._pre_fn, ctrl._post_fn, ctrl._post_thermal_fn = (
            StepBackend(f, mode=mode) for f in (g.pre, g.post, g.post_thermal))
    return ctrl


def main() -> None:
    pinned = pin_to_one_core()
    cal = calibrate()
    print(header(cal, pinned))
    y, w = _trace()
    with tempfile.TemporaryDirectory(prefix="smampc_bench_") as tmp:
        os.environ["SMAMPC_CACHE_DIR"] = tmp  # a fresh cache: the build is not timed below
        s = AdaptiveGpcSettings()
        closed_c = _backend(AdaptiveGpc(MODEL, s), "compiled")
        closed = _backend(AdaptiveGpc(MODEL, s), "casadi")
        qp_c = _backend(AdaptiveGpc(MODEL, AdaptiveGpcSettings(law="qp")), "compiled")
        qp = _backend(AdaptiveGpc(MODEL, AdaptiveGpcSettings(law="qp")), "casadi")
        fl = floor_ns(step_floor(closed.graph.step), cal)
        rows = [
            ("numpy recomposition (baseline)", _time_numpy(y, w)),
            ("CasADi GPC law alone", _time_law()),
            ("AdaptiveGpc.step, closed form, compiled", _time_controller(closed_c, y, w)),
            ("AdaptiveGpc.step, closed form, CasADi", _time_controller(closed, y, w)),
            ("AdaptiveGpc.step, QP (OSQP), compiled halves", _time_controller(qp_c, y, w)),
            ("AdaptiveGpc.step, QP (OSQP), CasADi halves", _time_controller(qp, y, w)),
        ]
    base = rows[0][1]
    print(f"AdaptiveGpc per-step time, paper tuning (na=5, nb=4, d=3, N2=20, Nu=7), "
          f"median of {REPEATS} x {N} steps; step floor {fl:.0f} ns; load {load()}")
    print(f"{'implementation':46s} {'µs/step':>10s} {'vs numpy':>9s} {'× floor':>9s}")
    for name, sec in rows:
        print(f"{name:46s} {sec * 1e6:10.1f} {sec / base:9.2f} {sec * 1e9 / fl:9.0f}")


if __name__ == "__main__":
    main()
