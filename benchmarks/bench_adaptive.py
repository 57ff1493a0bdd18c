"""Per-step time of AdaptiveGpc.step (closed form and constrained QP), paper tuning.

Baselines measured in the same run:

* ``numpy recomposition``: the same sample written straightforwardly in numpy — BiermanRLS
  update (numpy), then a fresh ``Gpc`` law from θ (rebuilding G, the Diophantine recursion and
  the solve), then the clamp;
* ``CasADi law only``: the GPC law Function alone (``gpc_graph(...).law``).

Run: ``.venv/bin/python benchmarks/bench_adaptive.py``
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from smampc.adaptive import AdaptiveGpc, AdaptiveGpcSettings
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


def main() -> None:
    y, w = _trace()
    closed = AdaptiveGpc(MODEL, AdaptiveGpcSettings())
    qp = AdaptiveGpc(MODEL, AdaptiveGpcSettings(law="qp"))
    rows = [
        ("numpy recomposition (baseline)", _time_numpy(y, w)),
        ("CasADi GPC law alone", _time_law()),
        ("AdaptiveGpc.step, closed form", _time_controller(closed, y, w)),
        ("AdaptiveGpc.step, QP (OSQP)", _time_controller(qp, y, w)),
    ]
    base = rows[0][1]
    print(f"AdaptiveGpc per-step time, paper tuning (na=5, nb=4, d=3, N2=20, Nu=7), "
          f"median of {REPEATS} x {N} steps")
    print(f"{'implementation':36s} {'µs/step':>10s} {'vs numpy':>9s}")
    for name, sec in rows:
        print(f"{name:36s} {sec * 1e6:10.1f} {sec / base:9.2f}")


if __name__ == "__main__":
    main()
