"""Per-call time of the GPC law, Gpc.increment and ConstrainedGpc.increment (paper tuning).

Paper tuning: na = 5, nb = 4, d = 3, n1 = 4, n2 = 20, nu = 7, λ = 0.25. Baselines, measured in
the same run: a straightforward numpy GPC that rebuilds Diophantine, G and f from θ and solves
the normal equations each call (the adaptive case), and the fixed-model numpy law
``K (w − Fy y − Fu du)``. Prints medians (µs) and ratios.

Run: ``.venv/bin/python benchmarks/bench_gpc.py [--repeat N]``
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from smampc.gpc import Gpc, gpc_graph
from smampc.gpc.constrained import ConstrainedGpc
from smampc.model import Carima

NA, NB, D, N1, N2, NU, LAM = 5, 4, 3, 4, 20, 7, 0.25


def numpy_gpc(theta: np.ndarray, y: np.ndarray, du: np.ndarray, w: np.ndarray) -> float:
    """Textbook GPC in numpy: Diophantine, G, f, normal equations (rebuilt every call)."""
    a = np.concatenate([[1.0], theta[:NA]])
    b = theta[NA:]
    at = np.convolve(a, [1.0, -1.0])
    n = at.size
    rem = np.zeros(n)
    rem[0] = 1.0
    e = np.zeros(N2)
    F = np.zeros((N2, n - 1))
    for j in range(N2):
        e[j] = rem[0]
        rem = np.concatenate([rem[1:] - rem[0] * at[1:], [0.0]])
        F[j] = rem[: n - 1]
    c = np.convolve(e, b)[:N2]
    g = np.concatenate([np.zeros(D + 1), c])[: N2 + 1]
    rows = N2 - N1 + 1
    G = np.zeros((rows, NU))
    for r in range(rows):
        for i in range(NU):
            if N1 + r - i >= 1:
                G[r, i] = g[N1 + r - i]
    f = np.empty(rows)
    for r, j in enumerate(range(N1, N2 + 1)):
        h = np.convolve(e[:j], b)
        acc = F[j - 1] @ y[: n - 1]
        for k in range(h.size):
            m = j - 1 - D - k
            if m < 0:
                acc += h[k] * du[-m - 1]
        f[r] = acc
    plan = np.linalg.solve(G.T @ G + LAM * np.eye(NU), G.T @ (w - f))
    return float(plan[0])


def median_us(fn: Callable[[], object], repeat: int) -> float:
    for _ in range(min(50, repeat)):
        fn()
    times = np.empty(repeat)
    for k in range(repeat):
        t0 = time.perf_counter()
        fn()
        times[k] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2000)
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    model = Carima(np.poly([0.9, 0.7, 0.3, -0.2, 0.1]), [0.1, 0.05, 0.02, 0.01], delay=D, dt=0.1)
    theta = model.theta
    y = rng.normal(scale=0.3, size=NA + 1)
    du = rng.normal(scale=0.02, size=NB + D - 1)
    w = np.full(N2 - N1 + 1, 0.5)
    gr = gpc_graph(NA, NB, D, N1, N2, NU, LAM)
    gpc = Gpc(model, n1=N1, n2=N2, nu=NU, move_weight=LAM)
    free = ConstrainedGpc(model, n1=N1, n2=N2, nu=NU, move_weight=LAM, u_min=-1e3, u_max=1e3)
    lim = ConstrainedGpc(model, n1=N1, n2=N2, nu=NU, move_weight=LAM, du_max=0.02)
    K, Fy, Fu = gpc.gain, gpc.Fy, gpc.Fu

    # agreement check before timing (same numbers, else the comparison is meaningless)
    ref = numpy_gpc(theta, y, du, w)
    law_du = float(gr.law(theta, y, du, w)[0])
    assert abs(law_du - ref) < 1e-9 * max(1.0, abs(ref)), (law_du, ref)
    assert abs(gpc.increment(y, du, w) - ref) < 1e-9 * max(1.0, abs(ref))

    law_fn = gr.law
    rows = [
        ("numpy GPC rebuilt from θ (baseline A)", median_us(lambda: numpy_gpc(theta, y, du, w),
                                                            args.repeat)),
        ("casadi law(θ, y, Δu, w)", median_us(lambda: law_fn(theta, y, du, w), args.repeat)),
        ("numpy fixed law K(w − Fy y − Fu Δu) (baseline B)",
         median_us(lambda: float(K @ (w - Fy @ y - Fu @ du)), args.repeat)),
        ("Gpc.increment", median_us(lambda: gpc.increment(y, du, w), args.repeat)),
        ("ConstrainedGpc.increment, no active limit",
         median_us(lambda: free.increment(y, du, w, u_prev=0.3), args.repeat)),
        ("ConstrainedGpc.increment, slew limit active",
         median_us(lambda: lim.increment(y, du, w, u_prev=0.3), args.repeat)),
    ]
    base_a, base_b = rows[0][1], rows[2][1]
    print(f"GPC per-call time, paper tuning (na={NA}, nb={NB}, d={D}, n1={N1}, n2={N2}, "
          f"nu={NU}, λ={LAM}), median of {args.repeat}")
    print(f"{'what':52s} {'µs':>9s} {'÷ base A':>9s} {'÷ base B':>9s}")
    for name, t in rows:
        print(f"{name:52s} {t:9.1f} {t / base_a:9.3f} {t / base_b:9.2f}")
    info = lim.last_info
    print(f"(slew-limited QP: status {info.status if info else '?'}, "
          f"{info.iterations if info else 0} OSQP iterations in the timed calls)")


if __name__ == "__main__":
    main()
