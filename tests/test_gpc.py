"""Tests of smampc.gpc against independent, simpler constructions."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from scipy import signal

from smampc.gpc import Gpc, GpcSettings, gpc_graph, t_filter_history
from smampc.model import Carima


# ----------------------------------------------------------------------------- helpers
def random_model(rng: np.random.Generator, na: int, nb: int, delay: int) -> Carima:
    """A random model with poles of modulus < 0.95 (real or conjugate pairs)."""
    roots: list[complex] = []
    while len(roots) < na:
        if na - len(roots) >= 2 and rng.random() < 0.5:
            r = rng.uniform(0.1, 0.95) * np.exp(1j * rng.uniform(0.1, 3.0))
            roots += [r, np.conj(r)]
        else:
            roots.append(rng.uniform(-0.95, 0.95))
    a = np.real(np.poly(roots)) if na else np.array([1.0])
    b = rng.normal(size=nb)
    b[0] = np.sign(b[0]) * max(abs(b[0]), 0.1)
    return Carima(a, b, delay=delay, dt=0.1)


def random_case(rng: np.random.Generator) -> tuple[Carima, int, int, int]:
    na = int(rng.integers(0, 6))
    nb = int(rng.integers(1, 5))
    d = int(rng.integers(0, 4))
    n1 = int(rng.integers(1, 6))
    n2 = n1 + int(rng.integers(0, 15))
    nu = int(rng.integers(1, n2 - n1 + 2))
    return random_model(rng, na, nb, d), n1, n2, nu


def simulate_free(model: Carima, y_past: np.ndarray, du_past: np.ndarray, n2: int) -> np.ndarray:
    """ŷ(t+1 … t+n2) by running the incremental model Ã y = B Δu(t−1−d) with future Δu = 0."""
    na, nb, d = model.na, model.nb, model.delay
    a, b = model.a, model.b
    # time index: position p ↔ time t + p; y known for p ≤ 0, Δu known for p ≤ −1.
    y = {-i: float(y_past[i]) for i in range(na + 1)}
    du = {-(i + 1): float(du_past[i]) for i in range(len(du_past))}
    for p in range(1, n2 + 1):
        dy = -sum(a[i] * (y[p - i] - y[p - i - 1]) for i in range(1, na + 1))
        dy += sum(b[i] * du.get(p - 1 - d - i, 0.0) for i in range(nb))
        y[p] = y[p - 1] + dy
    return np.array([y[p] for p in range(1, n2 + 1)])


def exact_plan(G: np.ndarray, lam: float, r: np.ndarray) -> np.ndarray:
    """(GᵀG + λI)⁻¹ Gᵀ r in exact rational arithmetic (Gauss–Jordan on Fractions)."""
    Gf = [[Fraction(float(x)) for x in row] for row in G]
    rf = [Fraction(float(x)) for x in r]
    n = G.shape[1]
    lf = Fraction(lam)
    M = [[sum(Gf[k][i] * Gf[k][j] for k in range(len(Gf))) + (lf if i == j else 0)
          for j in range(n)] + [sum(Gf[k][i] * rf[k] for k in range(len(Gf)))] for i in range(n)]
    for c in range(n):
        p = next(i for i in range(c, n) if M[i][c] != 0)
        M[c], M[p] = M[p], M[c]
        piv = M[c][c]
        M[c] = [x / piv for x in M[c]]
        for i in range(n):
            if i != c and M[i][c] != 0:
                fac = M[i][c]
                M[i] = [x - fac * y for x, y in zip(M[i], M[c], strict=True)]
    return np.array([float(M[i][n]) for i in range(n)])


# ----------------------------------------------------------------------------- worked example
def test_worked_example_camacho_bordons() -> None:
    m = Carima([1.0, -0.8], [0.4, 0.6], dt=1.0)
    c = Gpc(m, n1=1, n2=3, nu=3, move_weight=0.8)
    np.testing.assert_allclose(c.G, [[0.4, 0, 0], [1.32, 0.4, 0], [2.056, 1.32, 0.4]], atol=5e-5)
    np.testing.assert_allclose(c.gain, [0.1334, 0.2859, 0.1471], atol=5e-5)
    assert c.G.shape == (3, 3)


def test_paper_tuning_shapes() -> None:
    m = Carima(np.poly([0.9, 0.5, 0.3, -0.2, 0.1]), [0.1, 0.05, 0.02, 0.01], delay=3, dt=0.1)
    c = Gpc(m, n1=4, n2=20, nu=7, move_weight=0.25)
    assert c.G.shape == (17, 7)
    assert c.gain.shape == (17,)
    assert c.settings.n_y_past == 6 and c.settings.n_du_past == 6
    # G[j − n1, i] = g_(j−i): first row is g_4 … g_(4−6) = g_4, g_3, 0 …
    g = m.step_response(21)
    assert c.G[0, 0] == pytest.approx(g[4], abs=1e-14)
    assert c.G[0, 1] == 0.0  # g_3 = 0 since d = 3


# ----------------------------------------------------------------------------- Diophantine
@pytest.mark.parametrize("t_filter", [None, [1.0, -0.8], [1.0, -1.2, 0.36]])
def test_diophantine_identity(rng: np.random.Generator, t_filter: list[float] | None) -> None:
    for _ in range(20):
        model, _, n2, _ = random_case(rng)
        c = Gpc(model, n1=1, n2=n2, nu=1, move_weight=0.1, t_filter=t_filter)
        at = np.convolve(model.a, [1.0, -1.0])
        T = np.asarray(t_filter if t_filter is not None else [1.0])
        for j in range(1, n2 + 1):
            lhs = np.convolve(c.E[j - 1], at)
            rhs_f = np.concatenate([np.zeros(j), c.F[j - 1]])
            n = max(lhs.size, rhs_f.size, T.size)
            total = np.pad(lhs, (0, n - lhs.size)) + np.pad(rhs_f, (0, n - rhs_f.size))
            np.testing.assert_allclose(total, np.pad(T, (0, n - T.size)), atol=1e-10 * max(
                1.0, float(np.max(np.abs(c.F[j - 1])))))
            assert c.E[j - 1].size == j


# ----------------------------------------------------------------------------- G and f
def test_G_equals_step_response_toeplitz(rng: np.random.Generator) -> None:
    seen_d0 = seen_nu1 = False
    for _ in range(40):
        model, n1, n2, nu = random_case(rng)
        seen_d0 |= model.delay == 0
        seen_nu1 |= nu == 1
        c = Gpc(model, n1=n1, n2=n2, nu=nu, move_weight=0.3)
        g = model.step_response(n2 + 1)
        ref = np.array([[g[j - i] if j - i >= 0 else 0.0 for i in range(nu)]
                        for j in range(n1, n2 + 1)])
        np.testing.assert_allclose(c.G, ref, rtol=0, atol=1e-10 * max(1.0, np.max(np.abs(ref))))
    assert seen_d0 and seen_nu1


def test_free_response_equals_direct_simulation(rng: np.random.Generator) -> None:
    for _ in range(40):
        model, n1, n2, nu = random_case(rng)
        c = Gpc(model, n1=n1, n2=n2, nu=nu, move_weight=0.3)
        y_past = rng.normal(size=c.settings.n_y_past + 3)  # extra history is ignored
        du_past = rng.normal(size=c.settings.n_du_past + 2)
        ref = simulate_free(model, y_past, du_past, n2)[n1 - 1:]
        f = c.free_response(y_past, du_past)
        np.testing.assert_allclose(f, ref, rtol=0, atol=1e-10 * max(1.0, np.max(np.abs(ref))))
        f_sym = np.array(c.law(c.theta, y_past[: c.settings.n_y_past],
                               du_past[: c.settings.n_du_past], np.zeros(n2 - n1 + 1))[2]).ravel()
        np.testing.assert_allclose(f_sym, f, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(f))))


def test_predictor_superposition_matches_simulation_with_future_moves(
    rng: np.random.Generator,
) -> None:
    """ŷ = G Δũ + f equals simulating the model with the planned future increments."""
    for _ in range(20):
        model, n1, n2, nu = random_case(rng)
        c = Gpc(model, n1=n1, n2=n2, nu=nu, move_weight=0.3)
        y_past = rng.normal(size=c.settings.n_y_past)
        du_past = rng.normal(size=c.settings.n_du_past)
        plan = rng.normal(size=nu)
        # Extend the Δu history with the future moves and simulate.
        na, nb, d = model.na, model.nb, model.delay
        y = {-i: y_past[i] for i in range(na + 1)}
        du = {-(i + 1): du_past[i] for i in range(len(du_past))}
        du.update({i: plan[i] for i in range(nu)})
        for p in range(1, n2 + 1):
            dy = -sum(model.a[i] * (y[p - i] - y[p - i - 1]) for i in range(1, na + 1))
            dy += sum(model.b[i] * du.get(p - 1 - d - i, 0.0) for i in range(nb))
            y[p] = y[p - 1] + dy
        ref = np.array([y[p] for p in range(n1, n2 + 1)])
        pred = c.G @ plan + c.free_response(y_past, du_past)
        np.testing.assert_allclose(pred, ref, atol=1e-10 * max(1.0, np.max(np.abs(ref))))


# ----------------------------------------------------------------------------- the law
def test_law_matches_numpy_closed_form(rng: np.random.Generator) -> None:
    for _ in range(20):
        model, n1, n2, nu = random_case(rng)
        lam = float(rng.uniform(0.01, 2.0))
        c = Gpc(model, n1=n1, n2=n2, nu=nu, move_weight=lam)
        y_past = rng.normal(size=c.settings.n_y_past)
        du_past = rng.normal(size=c.settings.n_du_past)
        w = rng.normal(size=n2 - n1 + 1)
        f = c.free_response(y_past, du_past)
        ref_plan = np.linalg.solve(c.G.T @ c.G + lam * np.eye(nu), c.G.T @ (w - f))
        du, plan, f_sym, gain = (np.array(x).ravel() for x in c.law(c.theta, y_past, du_past, w))
        scale = max(1.0, float(np.max(np.abs(ref_plan))))
        np.testing.assert_allclose(plan, ref_plan, atol=1e-10 * scale)
        np.testing.assert_allclose(c.plan(y_past, du_past, w), ref_plan, atol=1e-10 * scale)
        assert c.increment(y_past, du_past, w) == pytest.approx(ref_plan[0], abs=1e-10 * scale)
        assert du[0] == pytest.approx(ref_plan[0], abs=1e-10 * scale)
        np.testing.assert_allclose(gain, c.gain, atol=1e-13)
        np.testing.assert_allclose(f_sym, f, atol=1e-12 * max(1.0, float(np.max(np.abs(f)))))


def test_scalar_reference_is_constant_reference(rng: np.random.Generator) -> None:
    model = random_model(rng, 2, 2, 1)
    c = Gpc(model, n1=2, n2=10, nu=3, move_weight=0.5)
    y, du = rng.normal(size=3), rng.normal(size=2)
    assert c.increment(y, du, 1.5) == pytest.approx(c.increment(y, du, np.full(9, 1.5)), abs=0)


@pytest.mark.parametrize("lam", [1e-6, 1e-9])
def test_householder_solve_accurate_at_bad_conditioning(lam: float) -> None:
    """Triple slow pole, tiny gain, long horizon: cond(GᵀG + λI) ≈ 1.4e9 (λ = 1e-6) and
    ≈ 2.9e11 (λ = 1e-9), G nearly rank-deficient; exact rational arithmetic as reference."""
    model = Carima([1.0, -2.85, 2.7075, -0.857375], [1e-3, 1e-3], delay=0, dt=0.1)
    gr = gpc_graph(3, 2, 0, 1, 40, 7, lam)
    G = np.array(gr.G(model.theta))
    cond = np.linalg.cond(G.T @ G + lam * np.eye(7))
    assert cond > 1e9
    rng = np.random.default_rng(7)
    y_past, du_past, w = rng.normal(size=4), rng.normal(size=1), rng.normal(size=40)
    out = gr.law(theta=model.theta, y_past=y_past, du_past=du_past, w=w)
    f = np.array(out["f"]).ravel()
    plan = np.array(out["plan"]).ravel()
    ref = exact_plan(G, lam, w - f)
    err = np.max(np.abs(plan - ref)) / np.max(np.abs(ref))
    # QR of the stacked matrix: error ~ cond([G; √λI])·eps (measured 9e-13 and 4e-11), far
    # below the normal equations' (3e-8 and 1e-5) and casadi's symbolic solve (wrong: 6, 7e4)
    assert err < 1e-9
    np_normal = np.linalg.solve(G.T @ G + lam * np.eye(7), G.T @ (w - f))
    err_normal = np.max(np.abs(np_normal - ref)) / np.max(np.abs(ref))
    assert err <= max(err_normal, 1e-12)


def test_move_weight_zero_full_rank() -> None:
    m = Carima([1.0, -0.8], [0.4, 0.6], dt=1.0)
    c = Gpc(m, n1=1, n2=5, nu=3, move_weight=0.0)
    ref = np.linalg.lstsq(c.G, np.eye(5), rcond=None)[0][0]
    np.testing.assert_allclose(c.gain, ref, atol=1e-12)


# ----------------------------------------------------------------------------- closed loop
def test_zero_steady_state_error_with_constant_disturbance() -> None:
    """Integral action of Δ: a constant output disturbance and a 20 % gain error are rejected."""
    model = Carima(np.poly([0.8, 0.5, 0.3]), [0.2, 0.1], delay=2, dt=0.1)
    c = Gpc(model, n1=3, n2=15, nu=3, move_weight=0.5)
    plant_a, plant_b = model.a * 1.0, model.b * 1.2  # gain mismatch too
    n, r, dist = 500, 2.0, 0.7
    u = np.zeros(n)
    x = np.zeros(n)  # undisturbed plant output
    y = np.zeros(n)
    du_hist = np.zeros(c.settings.n_du_past)
    u_prev = 0.0
    for t in range(n):
        x[t] = -sum(plant_a[i] * x[t - i] for i in range(1, model.na + 1) if t - i >= 0)
        x[t] += sum(plant_b[i] * u[t - 1 - model.delay - i] for i in range(model.nb)
                    if t - 1 - model.delay - i >= 0)
        y[t] = x[t] + (dist if t >= 150 else 0.0)
        y_hist = np.array([y[max(t - i, 0)] for i in range(c.settings.n_y_past)])
        du = c.increment(y_hist, du_hist, r)
        u[t] = u_prev + du
        u_prev = u[t]
        du_hist = np.concatenate([[du], du_hist[:-1]])
    assert np.max(np.abs(y[-30:] - r)) < 1e-8


# ----------------------------------------------------------------------------- T filter
def test_t_filter_unity_equals_no_filter(rng: np.random.Generator) -> None:
    model = random_model(rng, 3, 3, 1)
    a = Gpc(model, n1=2, n2=12, nu=4, move_weight=0.3)
    b = Gpc(model, n1=2, n2=12, nu=4, move_weight=0.3, t_filter=[1.0])
    np.testing.assert_array_equal(a.Fy, b.Fy)
    np.testing.assert_array_equal(a.Fu, b.Fu)


@pytest.mark.parametrize("t_filter", [[1.0, -0.8], [1.0, -1.2, 0.36], [1.0, -0.5, 0.0, 0.0, 0.1]])
def test_t_filter_predictor_matches_polynomial_formula(
    rng: np.random.Generator, t_filter: list[float]
) -> None:
    """ŷ(t+j) = F_j y_f(t) + E_j B Δu_f(t+j−1−d) with T = E_j Ã + q⁻ʲ F_j, evaluated on long
    filtered records (numpy long division, lfilter continuation with future Δu = 0)."""
    model = random_model(rng, 2, 3, 1)
    n1, n2 = 2, 12
    c = Gpc(model, n1=n1, n2=n2, nu=3, move_weight=0.3, t_filter=t_filter)
    T = np.asarray(t_filter)
    n = 200
    u = rng.normal(size=n)
    y = model.simulate(u, noise=0.05 * rng.normal(size=n))
    du = np.diff(np.concatenate([[0.0], u]))  # Δu(0) … Δu(n−1); Δu(k) = u(k) − u(k−1)
    t = n - 1
    y_hist, du_hist = t_filter_history(T, y[: t + 1], du[:t], n_y=c.settings.n_y_past,
                                       n_du=c.settings.n_du_past)
    # reference: filtered signals and their free continuation
    from scipy import signal as sg
    zi = sg.lfilter_zi([1.0], T) * y[0] / T.sum()
    yf = sg.lfilter([1.0], T, y[: t + 1], zi=zi)[0]
    duf_ext = sg.lfilter([1.0], T, np.concatenate([du[:t], np.zeros(n2 + 1)]))
    at = np.convolve(model.a, [1.0, -1.0])
    ref = []
    for j in range(n1, n2 + 1):
        # long division: E_j = first j terms of T/Ã, F_j = (T − E_j Ã) q^j
        E = sg.lfilter(T, at, np.eye(1, j, 0).ravel())
        rem = np.pad(T, (0, j + at.size)) - np.pad(np.convolve(E, at), (0, T.size + 1))
        Fj = rem[j: j + max(model.na + 1, T.size - 1)]
        H = np.convolve(E, model.b)
        pred = sum(Fj[i] * yf[t - i] for i in range(Fj.size))
        # future filtered increments are the free motion of 1/T (future Δu = 0)
        pred += sum(H[k] * duf_ext[t + j - 1 - model.delay - k] for k in range(H.size))
        ref.append(pred)
    np.testing.assert_allclose(c.free_response(y_hist, du_hist), ref, atol=1e-9)


def test_t_filter_exact_on_noise_free_data(rng: np.random.Generator) -> None:
    model = random_model(rng, 2, 2, 2)
    T = [1.0, -0.7]
    c = Gpc(model, n1=3, n2=14, nu=2, move_weight=0.3, t_filter=T)
    n = 120
    u = np.concatenate([rng.normal(size=n), np.full(14, 0.0)])
    t = n - 1
    u[t:] = u[t - 1]  # Δu(t) = Δu(t+1) = … = 0
    y = model.simulate(u)
    du = np.diff(np.concatenate([[0.0], u]))
    t = n - 1
    yh, duh = t_filter_history(T, y[: t + 1], du[:t], n_y=c.settings.n_y_past,
                               n_du=c.settings.n_du_past)
    np.testing.assert_allclose(c.free_response(yh, duh), y[t + 3: t + 15], atol=1e-9)


# ----------------------------------------------------------------------------- validation
def test_invalid_settings_raise() -> None:
    m = Carima([1.0, -0.8], [0.4, 0.6], delay=1, dt=1.0)
    good = dict(n1=1, n2=5, nu=2, move_weight=0.1)
    cases = [
        (dict(n1=0), "n1=0"),
        (dict(n2=0), "n2=0"),
        (dict(nu=0), "nu=0"),
        (dict(nu=6), "nu=6"),
        (dict(move_weight=-1.0), "move_weight=-1"),
        (dict(move_weight=float("nan")), "move_weight"),
        (dict(move_weight=0.0, nu=5), "move_weight=0"),
        (dict(t_filter=[2.0, 1.0]), "t_filter"),
        (dict(t_filter=[1.0, -1.5]), "t_filter"),
        (dict(t_filter=[1.0, float("inf")]), "t_filter"),
    ]
    for bad, text in cases:
        with pytest.raises(ValueError, match=text.replace("(", r"\(")):
            Gpc(m, **{**good, **bad})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="n1"):
        Gpc(m, **{**good, "n1": 1.5})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="Carima"):
        Gpc("model", **good)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="na"):
        GpcSettings(-1, 1, 0, 1, 2, 1, 0.1)


def test_history_and_reference_errors() -> None:
    m = Carima([1.0, -0.8, 0.1], [0.4, 0.6], delay=2, dt=1.0)
    c = Gpc(m, n1=3, n2=8, nu=2, move_weight=0.1)
    with pytest.raises(ValueError, match=r"y_past has 2 values; at least 3"):
        c.increment([0, 0], [0, 0, 0], 0.0)
    with pytest.raises(ValueError, match=r"du_past has 1 values; at least 3"):
        c.increment([0, 0, 0], [0], 0.0)
    with pytest.raises(ValueError, match=r"exactly n2 - n1 \+ 1 = 6"):
        c.increment([0, 0, 0], [0, 0, 0], [1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        c.increment([0, np.nan, 0], [0, 0, 0], 0.0)


def test_graph_is_built_once_per_settings() -> None:
    assert gpc_graph(2, 2, 1, 2, 10, 3, 0.25) is gpc_graph(2, 2, 1, 2, 10, 3, 0.25)
    assert gpc_graph(2, 2, 1, 2, 10, 3, 0.25) is not gpc_graph(2, 2, 1, 2, 10, 3, 0.5)
    law = gpc_graph(2, 2, 1, 2, 10, 3, 0.25).law
    assert law.name_in() == ["theta", "y_past", "du_past", "w"]
    assert law.name_out() == ["du", "plan", "f", "gain"]


def test_t_filter_history_shapes() -> None:
    yh, duh = t_filter_history([1.0, -0.5], [1.0, 2.0], [0.5], n_y=4, n_du=3)
    assert yh.shape == (4,) and duh.shape == (3,)
    # steady state before the record: y_f = y(0)/T(1) = 2
    assert yh[-1] == pytest.approx(2.0)
    np.testing.assert_allclose(signal.lfilter([1.0], [1.0, -0.5], [0.5]), duh[:1])
