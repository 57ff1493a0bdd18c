"""The current-limited GPC with a soft output band against an exact solution of the same QP.

The band's quadratic slack penalty ``ρ Σ s_j²`` equals ``ρ Σ dist(ŷ_j, band)²``, so the QP is
the bounded least-squares problem, in the cumulative increments ``c`` (``Δũ = L⁻¹c``) and the
band's nearest points ``v``,

``min ‖G L⁻¹c + f − w‖² + λ‖L⁻¹c‖² + ρ‖G L⁻¹c + f − v‖²``,  ``c ∈ [u_min − u(t−1),
u_max − u(t−1)]``, ``v ∈ [y_lo, y_hi]``,

which ``scipy.optimize.lsq_linear(method="bvls")`` (an active-set method with finite
termination) solves exactly. 300 cold solves (180 with a 1 mm band, 60 each with 3 and 4.5 mm)
at the default weight ρ = 1e3 from random histories, references and currents: OSQP must solve
every one within 1 000 iterations (no cap, no fallback) and agree with the exact first move.
Before the bound-constrained form: 3 of the 180 hit the 4 000-iteration cap (fallbacks 0.47 and
0.85 A from the exact move), median 1 730 iterations.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from smampc.adaptive import AdaptiveGpcSettings, default_start_model
from smampc.gpc.constrained import ConstrainedGpc, Fallback, SoftOutputBand

S = AdaptiveGpcSettings()  # the paper's horizons and λ, the wire's start-up model
U_MAX = 0.85


def _problems(n: int, seed: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    for _ in range(n):
        y0 = rng.uniform(0.0, 6.0)
        yield (y0 + rng.normal(0.0, 0.05, S.na + 1), rng.normal(0.0, 0.05, S.nb + S.delay - 1),
               np.full(S.n2 - S.n1 + 1, rng.uniform(0.0, 8.0)), float(rng.uniform(0.0, U_MAX)))


def _exact_first_move(G: np.ndarray, f: np.ndarray, w: np.ndarray, u_prev: float,
                      band: SoftOutputBand) -> float:
    rows, nu = G.shape
    Li = np.eye(nu) - np.eye(nu, k=-1)
    GL = G @ Li
    r = np.sqrt(band.weight)
    A = np.block([[GL, np.zeros((rows, rows))],
                  [np.sqrt(S.move_weight) * Li, np.zeros((nu, rows))],
                  [r * GL, -r * np.eye(rows)]])
    b = np.r_[w - f, np.zeros(nu), -r * f]
    lo = np.r_[np.full(nu, -u_prev), np.full(rows, band.lower)]
    hi = np.r_[np.full(nu, U_MAX - u_prev), np.full(rows, band.upper)]
    sol = lsq_linear(A, b, bounds=(lo, hi), method="bvls", tol=1e-14, lsq_solver="exact",
                     max_iter=10_000)
    assert sol.success
    return float(sol.x[0])


@pytest.mark.parametrize(("band", "n"), [((2.0, 3.0), 180), ((1.0, 4.0), 60), ((0.5, 5.0), 60)])
def test_soft_band_cold_solves_match_the_exact_qp(band: tuple[float, float], n: int) -> None:
    soft = SoftOutputBand(*band)
    m = default_start_model(S)
    c = ConstrainedGpc(m, n1=S.n1, n2=S.n2, nu=S.nu, move_weight=S.move_weight, u_max=U_MAX,
                       y_soft=soft)
    G = np.asarray(c.graph.G(c.theta), dtype=float)
    worst, capped, fallbacks, iters = 0.0, 0, 0, []
    for y_past, du_past, w, u_prev in _problems(n, seed=1):
        c.reset()  # every solve cold
        du = c.increment(y_past, du_past, w, u_prev=u_prev)
        info = c.last_info
        assert info is not None and info.cold_start
        capped += info.status == "maximum iterations reached"
        fallbacks += info.fallback != Fallback.NONE
        iters.append(info.iterations)
        f = np.asarray(c.graph.free_response(c.theta, y_past, du_past), dtype=float).ravel()
        worst = max(worst, abs(du - _exact_first_move(G, f, w, u_prev, soft)))
    print(f"\nband {band}: {capped} capped, {fallbacks} fallbacks, iterations max {max(iters)} "
          f"median {int(np.median(iters))}, max |Δu − exact| = {worst:.3g} A")
    assert capped == 0 and fallbacks == 0
    assert max(iters) <= 1000  # a quarter of the cap: the time per step stays bounded
    assert worst <= 1e-5
