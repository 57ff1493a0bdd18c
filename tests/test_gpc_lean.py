"""The lean forms the adaptive step uses, against the Diophantine / Householder / exact ones.

* ``step_response`` (difference equation) ≡ ``step_coefficients`` (Diophantine E·B);
* ``free_response_recursive`` ≡ direct simulation ≡ the Diophantine free response;
* ``first_move_normal`` (normal equations, Toeplitz shift for GᵀG, UDUᵀ elimination) ≡ exact
  rational arithmetic ≡ the Householder law, on random models, horizons and dead times;
* ``schur_cohn_check`` (division-free decisions) ≡ ``schur_cohn_reflections``;
* the adaptive step with ``law_solver="normal"`` ≡ ``"householder"`` sample by sample.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpc, AdaptiveGpcSettings
from smampc.adaptive.graph import schur_cohn_check, schur_cohn_reflections
from smampc.gpc import gpc_graph
from smampc.gpc import graph as g
from smampc.model import Carima
from tests.test_gpc import exact_plan, random_case, random_model, simulate_free


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


def test_step_response_equals_diophantine(rng: np.random.Generator) -> None:
    for _ in range(40):
        m, _n1, n2, _nu = random_case(rng)
        a, b = list(m.a[1:]), list(m.b)
        e, _ = g.diophantine(g.atilde(a), [1.0], n2)
        ref = g.step_coefficients(e, b, m.delay, n2)
        got = g.step_response(a, b, m.delay, n2)
        assert len(got) == n2 + 1
        assert all(x == 0.0 for x in got[: m.delay + 1])
        scale = max(1.0, max(abs(float(x)) for x in ref))
        assert max(abs(float(x) - float(y)) for x, y in zip(got, ref, strict=True)) < 1e-12 * scale


def test_free_response_recursive_equals_simulation_and_diophantine(
    rng: np.random.Generator,
) -> None:
    for _ in range(40):
        m, n1, n2, nu = random_case(rng)
        yp = rng.normal(size=m.na + 1)
        dp = rng.normal(size=m.nb + m.delay - 1)
        got = np.array(
            g.free_response_recursive(list(m.a[1:]), list(m.b), m.delay, n1, n2, yp, dp),
            dtype=float,
        )
        sim = simulate_free(m, yp, dp, n2)[n1 - 1 :]
        gr = gpc_graph(m.na, m.nb, m.delay, n1, n2, nu, 0.5)
        dio = np.asarray(gr.free_response(m.theta, yp, dp)).ravel()
        scale = max(1.0, float(np.max(np.abs(sim))))
        assert np.max(np.abs(got - sim)) < 1e-11 * scale
        assert np.max(np.abs(got - dio)) < 1e-11 * scale


def test_first_move_matches_exact_and_householder(rng: np.random.Generator) -> None:
    worst_exact = worst_qr = 0.0
    for _ in range(40):
        m, n1, n2, nu = random_case(rng)
        lam = float(10.0 ** rng.uniform(-2, 0.5))
        yp = rng.normal(size=m.na + 1)
        dp = rng.normal(size=m.nb + m.delay - 1)
        w = rng.normal(size=n2 - n1 + 1)
        fn = g.first_move_function(m.na, m.nb, m.delay, n1, n2, nu, lam)
        du = float(fn(m.theta, yp, dp, w))
        gr = gpc_graph(m.na, m.nb, m.delay, n1, n2, nu, lam)
        G = np.asarray(gr.G(m.theta))
        f = np.asarray(gr.free_response(m.theta, yp, dp)).ravel()
        exact = float(exact_plan(G, lam, w - f)[0])
        qr = float(gr.law(m.theta, yp, dp, w)[0])
        # normal equations: error ≈ ε·cond(GᵀG + λI); these designs have cond ≤ ≈ 1e4
        cond = float(np.linalg.cond(G.T @ G + lam * np.eye(nu)))
        tol = 1e-15 * cond * 50 + 1e-13
        worst_exact = max(worst_exact, _rel(du, exact) / tol)
        worst_qr = max(worst_qr, _rel(du, qr) / tol)
        assert _rel(du, exact) <= tol, (du, exact, cond)
        assert _rel(du, qr) <= tol, (du, qr, cond)
    print(f"\nfirst move vs exact: worst error / bound {worst_exact:.3g}; vs QR {worst_qr:.3g}")


def test_first_move_on_the_paper_tuning(rng: np.random.Generator) -> None:
    """na = 5, nb = 4, d = 3, N1 = 4, N2 = 20, Nu = 7, λ = 0.25: ≤ 1e-12 from exact."""
    fn = g.first_move_function(5, 4, 3, 4, 20, 7, 0.25)
    gr = gpc_graph(5, 4, 3, 4, 20, 7, 0.25)
    for _ in range(10):
        m = random_model(rng, 5, 4, 3)
        yp, dp, w = rng.normal(size=6), rng.normal(size=6), rng.normal(size=17)
        G = np.asarray(gr.G(m.theta))
        f = np.asarray(gr.free_response(m.theta, yp, dp)).ravel()
        exact = float(exact_plan(G, 0.25, w - f)[0])
        assert _rel(float(fn(m.theta, yp, dp, w)), exact) < 1e-12


def test_first_move_requires_positive_move_weight() -> None:
    with pytest.raises(ValueError, match="move_weight"):
        g.first_move_normal([0.0, 1.0, 1.0], 1, 2, 1, [1.0, 1.0], 0.0, delay=0)


def test_schur_cohn_check_equals_reflections(rng: np.random.Generator) -> None:
    k_max = 0.999
    n_unstable = 0
    for _ in range(400):
        n = int(rng.integers(1, 7))
        roots = rng.uniform(0.2, 1.3, n) * np.exp(1j * rng.uniform(0, np.pi, n))
        roots = np.concatenate([roots, np.conj(roots)])[:n] if n > 1 else np.real(roots)
        a = np.real(np.poly(roots))[1:]
        ks = schur_cohn_reflections(list(a))
        ref_ok = len(ks) == n and all(abs(k) <= k_max for k in ks)
        ok, k_abs = schur_cohn_check(list(a), k_max)
        assert ok == ref_ok
        n_unstable += not ok
        if ok:
            assert np.allclose(k_abs, np.abs(ks), rtol=1e-12, atol=1e-14)
    assert 50 < n_unstable < 350
    assert schur_cohn_check([float("nan"), 0.1], k_max)[0] is False


def test_adaptive_normal_equals_householder_sample_by_sample(rng: np.random.Generator) -> None:
    """Same measurements into both law solvers (replayed from the normal one's closed loop
    with a linear plant): commands agree to 1e-9 relative at every sample."""
    plant = Carima([1.0, -1.2, 0.35], [0.3, 0.15], delay=1, dt=0.1)
    s = AdaptiveGpcSettings(na=2, nb=2, delay=1, n1=2, n2=12, nu=4, move_weight=0.5,
                            forgetting=0.99, p0=5.0, dc_gain_min=0.2, dc_gain_max=50.0,
                            u_max=2.0)
    a = AdaptiveGpc(plant, s)
    b = AdaptiveGpc(plant, dataclasses.replace(s, law_solver="householder"))
    y_hist = [0.0, 0.0, 0.0]
    u_hist = [0.0, 0.0, 0.0]
    worst = 0.0
    for k in range(400):
        r = 1.0 + 0.5 * np.sin(2 * np.pi * k / 80.0)
        w = np.full(s.horizon + 1, r)
        y = (1.2 * y_hist[-1] - 0.35 * y_hist[-2] + 0.3 * u_hist[-2] + 0.15 * u_hist[-3]
             + 0.002 * rng.normal())
        ua, ub = a.step(y, w), b.step(y, w)
        worst = max(worst, abs(ua - ub) / max(abs(ub), 1e-3))
        y_hist.append(y)
        u_hist.append(ua)
    assert worst < 1e-9, worst
