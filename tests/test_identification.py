"""smampc.identification: RLS (classic ≡ UD ≡ batch), convergence, safety nets, identifier."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize, stats

from smampc.identification import (
    ArxIdentifier,
    BiermanRLS,
    Efra,
    GainProjection,
    RecursiveLeastSquares,
    RlsFlag,
    SafetyNets,
    arx_regression,
    batch_arx,
    efra_fixed_point,
    multisine,
    nrmse_fit,
    prbs,
    project_gain,
    simulate_arx,
    udu_compose,
    udu_factor,
)
from smampc.model import Carima

ESTIMATORS = [RecursiveLeastSquares, BiermanRLS]


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240601)


# --------------------------------------------------------------------------- UD building blocks
def test_udu_factor_roundtrip(rng: np.random.Generator) -> None:
    for n in (1, 2, 5, 9):
        A = rng.normal(size=(n, n))
        P = A @ A.T + n * np.eye(n)
        U, D = udu_factor(P)
        assert np.array_equal(np.tril(U, -1), np.zeros((n, n)))
        assert np.array_equal(np.diag(U), np.ones(n))
        assert np.all(D > 0)
        assert rel(udu_compose(U, D), P) < 1e-14


# --------------------------------------------------------------------------- agreement
def test_ud_classic_batch_agree_at_every_step(rng: np.random.Generator) -> None:
    """UD ≡ classic ≡ batch exponentially weighted LS (with the prior), every step."""
    n, lam, p0, steps = 4, 0.97, 50.0, 300
    theta_true = rng.normal(size=n)
    theta0 = rng.normal(size=n) * 0.1
    classic = RecursiveLeastSquares(n, forgetting=lam, p0=p0, theta0=theta0)
    ud = BiermanRLS(n, forgetting=lam, p0=p0, theta0=theta0)
    Phi = rng.normal(size=(steps, n))
    y = Phi @ theta_true + 0.1 * rng.normal(size=steps)
    worst = 0.0
    for t in range(steps):
        e_c = classic.update(Phi[t], y[t])
        e_u = ud.update(Phi[t], y[t])
        # batch: P_t⁻¹ = λ^(t+1) P0⁻¹ + Σ_k λ^(t−k) φ_k φ_kᵀ;  θ_t = P_t (λ^(t+1) P0⁻¹ θ0 + Σ …)
        w = lam ** np.arange(t, -1, -1, dtype=float)
        info = lam ** (t + 1) / p0 * np.eye(n) + (Phi[: t + 1] * w[:, None]).T @ Phi[: t + 1]
        rhs = lam ** (t + 1) / p0 * theta0 + (Phi[: t + 1] * w[:, None]).T @ y[: t + 1]
        P_b = np.linalg.inv(info)
        th_b = np.linalg.solve(info, rhs)
        for est in (classic, ud):
            worst = max(worst, rel(est.theta, th_b), rel(est.P, P_b))
        assert e_c == pytest.approx(e_u, rel=1e-9, abs=1e-12)
    assert worst < 1e-10


def test_batch_arx_matches_weighted_normal_equations(rng: np.random.Generator) -> None:
    true = Carima([1.0, -1.2, 0.5], [0.3, 0.2, -0.1], delay=1, dt=0.1)
    u = rng.normal(size=600)
    y = true.simulate(u, noise=0.02 * rng.normal(size=600)) + 3.0
    lam = 0.99
    fit = batch_arx(u, y, 2, 3, delay=1, dt=0.1, forgetting=lam)
    Phi, target, _ = arx_regression(u, y, 2, 3, delay=1)
    w = lam ** np.arange(Phi.shape[0] - 1, -1, -1, dtype=float)
    th = np.linalg.solve((Phi * w[:, None]).T @ Phi, (Phi * w[:, None]).T @ target)
    assert rel(fit.theta, th) < 1e-10
    assert fit.model.delay == 1 and fit.model.na == 2 and fit.model.nb == 3
    # explicit weights equal to the forgetting weights give the same fit
    fit_w = batch_arx(u, y, 2, 3, delay=1, dt=0.1, weights=w)
    assert rel(fit_w.theta, fit.theta) < 1e-12


def test_identifier_regressor_equals_batch_rows(rng: np.random.Generator) -> None:
    """ArxIdentifier (nets off) feeds exactly the rows of eq. 15 that batch_arx uses."""
    na, nb, d = 3, 2, 2
    u = rng.uniform(0.3, 0.6, size=200)
    y = rng.normal(size=200).cumsum()
    Phi, target, t_rows = arx_regression(u, y, na, nb, delay=d)
    ident = ArxIdentifier(na, nb, delay=d, dt=0.1, safety=None, forgetting=1.0, p0=1e3)
    ref = RecursiveLeastSquares(na + nb, forgetting=1.0, p0=1e3)
    row = 0
    for t in range(200):
        phi = ident.regressor()
        ident.update(u[t], y[t])
        if t >= t_rows[0]:
            assert np.array_equal(phi, Phi[row])
            ref.update(Phi[row], target[row])
            row += 1
        else:
            assert ident.last_flags == RlsFlag.REJECTED  # no complete regressor yet
    assert ident.counters.skipped == t_rows[0]
    assert rel(ident.theta, ref.theta) < 1e-10


# --------------------------------------------------------------------------- convergence
@pytest.mark.parametrize("cls", ESTIMATORS)
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_convergence_within_noise_bound(cls: type, seed: int) -> None:
    """On ARX data with equation noise σ the error lies in the χ² ellipsoid of σ²(ΦᵀΦ)⁻¹.

    With λ = 1 and a vague prior, RLS is least squares, θ̂ − θ ~ N(0, σ² (ΦᵀΦ)⁻¹), so
    ``(θ̂−θ)ᵀ ΦᵀΦ (θ̂−θ)/σ² ≤ χ²_n(1 − 1e-6)`` fails with probability 1e-6; the per-coefficient
    error must also shrink like σ/√N.
    """
    rng = np.random.default_rng(seed)
    true = Carima([1.0, -1.5, 0.7], [0.5, 0.3], delay=1, dt=0.1)
    n_samples, sigma = 3000, 0.05
    u = np.repeat(rng.choice([-1.0, 1.0], size=n_samples // 3), 3)
    y = true.simulate(u, noise=sigma * rng.normal(size=n_samples))
    ident = ArxIdentifier(
        2,
        2,
        delay=1,
        dt=0.1,
        forgetting=1.0,
        p0=1e6,
        safety=None,
        method="ud" if cls is BiermanRLS else "classic",
    )
    for ut, yt in zip(u, y, strict=True):
        ident.update(ut, yt)
    Phi, _, _ = arx_regression(u, y, 2, 2, delay=1)
    err = ident.theta - true.theta
    chi2 = err @ (Phi.T @ Phi) @ err / sigma**2
    assert chi2 < stats.chi2.ppf(1 - 1e-6, df=4)
    sd = sigma * np.sqrt(np.diag(np.linalg.inv(Phi.T @ Phi)))
    assert np.all(np.abs(err) < 5.3 * sd)  # 5.3 sd: two-sided 1e-7 per coefficient
    # and the bound itself is σ/√N-small: ‖err‖∞ ≤ 5.3 σ √max diag((ΦᵀΦ/N)⁻¹) / √N
    assert np.max(np.abs(err)) < 5.3 * sigma * np.sqrt(
        np.max(np.diag(np.linalg.inv(Phi.T @ Phi / n_samples)))
    ) / np.sqrt(n_samples)
    fit = batch_arx(u, y, 2, 2, delay=1, dt=0.1)
    err_b = fit.theta - true.theta
    assert err_b @ (Phi.T @ Phi) @ err_b / sigma**2 < stats.chi2.ppf(1 - 1e-6, df=4)
    assert fit.residual_variance == pytest.approx(sigma**2, rel=0.1)  # 3000 samples: sd 2.6 %
    # the reported covariance is the textbook σ̂²(ΦᵀΦ)⁻¹
    assert rel(fit.covariance, fit.residual_variance * np.linalg.inv(Phi.T @ Phi)) < 1e-8


def test_batch_fit_statistics(rng: np.random.Generator) -> None:
    true = Carima([1.0, -0.9], [0.2], delay=0, dt=0.1)
    u = rng.normal(size=2000)
    y = true.simulate(u)  # noise-free: exact fit
    fit = batch_arx(u, y, 1, 1, dt=0.1)
    assert rel(fit.theta, true.theta) < 1e-10
    assert fit.fit == pytest.approx(100.0, abs=1e-6)
    assert fit.fit_simulation == pytest.approx(100.0, abs=1e-6)
    assert fit.n_samples == 2000 - 2
    assert np.allclose(simulate_arx(true, u, y), y, atol=1e-12)
    assert nrmse_fit(y, np.full_like(y, y.mean())) == pytest.approx(0.0, abs=1e-12)


# --------------------------------------------------------------------------- EFRA
def test_efra_fixed_point_value() -> None:
    assert efra_fixed_point(0.95, 0.005, 0.005) == pytest.approx(10.6205, abs=5e-5)
    lam, b, d = 0.98, 0.01, 0.002
    p = efra_fixed_point(lam, b, d)
    assert p / lam + b - d * p * p == pytest.approx(p, rel=1e-14)


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_efra_rest_converges_to_p_star(cls: type) -> None:
    nets = SafetyNets(efra=Efra(alpha=0.5, beta=0.005, delta=0.005))
    est = cls(3, forgetting=0.95, p0=1.0, safety=nets)
    for _ in range(3000):
        est.update(np.zeros(3), 0.0)
    assert rel(est.P, efra_fixed_point(0.95, 0.005, 0.005) * np.eye(3)) < 1e-12


def test_efra_classic_and_ud_agree(rng: np.random.Generator) -> None:
    nets = SafetyNets(efra=Efra(alpha=0.4, beta=0.002, delta=0.004))
    c = RecursiveLeastSquares(5, forgetting=0.96, p0=5.0, safety=nets)
    u = BiermanRLS(5, forgetting=0.96, p0=5.0, safety=nets)
    th = rng.normal(size=5)
    worst = 0.0
    for _ in range(1000):
        phi = rng.normal(size=5)
        y = phi @ th + 0.05 * rng.normal()
        c.update(phi, y)
        u.update(phi, y)
        worst = max(worst, rel(u.P, c.P), rel(u.theta, c.theta))
    assert worst < 1e-10
    # and it has converged, with P inside the SGM eigenvalue bounds
    assert rel(c.theta, th) < 0.05
    ev = np.linalg.eigvalsh(c.P)
    _, s_max = nets.efra.bounds(0.96)  # type: ignore[union-attr]
    assert ev.max() <= s_max and ev.min() > 0


# --------------------------------------------------------------------------- safety nets
def _warm(cls: type, nets: SafetyNets, rng: np.random.Generator):  # type: ignore[no-untyped-def]
    est = cls(5, forgetting=0.98, p0=10.0, safety=nets, theta0=[-0.5, 0.1, 0.5, 0.2, 0.1])
    for _ in range(50):
        phi = rng.normal(size=5) * 0.3
        est.update(phi, phi @ np.array([-0.8, 0.1, 0.3, 0.2, 0.1]) + 0.05 * rng.normal())
    return est


def _state_bytes(est) -> list[bytes]:  # type: ignore[no-untyped-def]
    return [a.tobytes() for a in est.state()] + [est.K.tobytes()]


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_rejected_samples_leave_state_bit_identical(cls: type, rng: np.random.Generator) -> None:
    nets = SafetyNets(reject_nonfinite=True, max_abs_regressor=5.0, max_abs_target=5.0)
    est = _warm(cls, nets, rng)
    bad = [
        (np.array([np.nan, 0, 0, 0, 0.0]), 0.1),
        (np.array([0.1, np.inf, 0, 0, 0.0]), 0.1),
        (np.array([0.1, 0.2, 0, 0, 0.0]), np.nan),
        (np.array([0.1, 0.2, 0, 0, 0.0]), -np.inf),
        (np.array([0.1, 6.0, 0, 0, 0.0]), 0.1),  # beyond max_abs_regressor
        (np.array([0.1, 0.2, 0, 0, 0.0]), 5.5),  # beyond max_abs_target
    ]
    before = _state_bytes(est)
    for k, (phi, y) in enumerate(bad, start=1):
        e = est.update(phi, y)
        assert math.isnan(e)
        assert est.last_flags == RlsFlag.REJECTED
        assert _state_bytes(est) == before
        assert est.counters.rejected == k
    # a result that overflows is discarded too (UNSTABLE), state bit-identical
    # (RLS shrugs off most huge finite samples: K → 0; an overflowing e does it)
    est2 = cls(2, theta0=[1e300, 1e300], safety=SafetyNets(reject_nonfinite=True))
    before2 = _state_bytes(est2)
    with np.errstate(all="ignore"):
        est2.update(np.array([-1e8, -1e8]), 0.0)
    assert est2.last_flags & RlsFlag.UNSTABLE
    assert _state_bytes(est2) == before2
    assert est2.counters.unstable == 1
    # a good sample afterwards updates normally
    est.update(np.array([0.1, 0.2, 0.3, 0.0, 0.1]), 0.2)
    assert est.last_flags == RlsFlag.NONE and _state_bytes(est) != before


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_dead_zone_and_freeze_hold_state(cls: type, rng: np.random.Generator) -> None:
    nets = SafetyNets(dead_zone=0.05, min_regressor_norm=1e-3)
    est = _warm(cls, nets, rng)
    before = _state_bytes(est)
    n_dz, n_fr = est.counters.dead_zone, est.counters.frozen
    phi = np.array([0.2, 0.1, 0.3, 0.1, 0.0])
    e = est.update(phi, phi @ est.theta + 0.01)  # |e| = 0.01 < 0.05
    assert e == pytest.approx(0.01, abs=1e-12)
    assert est.last_flags == RlsFlag.DEAD_ZONE and _state_bytes(est) == before
    est.update(np.full(5, 1e-4), 1.0)  # ‖φ‖ = 2.2e-4 < 1e-3
    assert est.last_flags & RlsFlag.FROZEN and _state_bytes(est) == before
    assert est.counters.dead_zone == n_dz + 1 and est.counters.frozen == n_fr + 1
    est.update(phi, phi @ est.theta + 0.2)
    assert est.last_flags == RlsFlag.NONE and _state_bytes(est) != before


def _dc_ok(theta: np.ndarray, proj: GainProjection, tol: float = 1e-9) -> bool:
    x = 1.0 + theta[: proj.na].sum()
    z = proj.sign * theta[proj.na :].sum()
    return bool(
        x >= proj.a_sum_min - tol and proj.dc_gain_min * x - tol <= z <= proj.dc_gain_max * x + tol
    )


def test_projection_is_the_euclidean_projection(rng: np.random.Generator) -> None:
    """Against SLSQP on the same constraints: feasible, never farther, idempotent."""
    proj = GainProjection(na=3, sign=-1, dc_gain_min=0.5, dc_gain_max=4.0, a_sum_min=0.05)
    cons = [
        {
            "type": "ineq",
            "fun": lambda t, nx=nx, nz=nz, h=h: (
                nx * (1 + t[:3].sum()) + nz * proj.sign * t[3:].sum() - h
            ),
        }
        for nx, nz, h in proj.edges()
    ]
    n_projected = 0
    for _ in range(60):
        th = rng.normal(size=5) * 1.5
        tp, projected = project_gain(th, proj)
        assert _dc_ok(tp, proj)
        if not projected:
            assert np.array_equal(tp, th)
            continue
        n_projected += 1
        ref = optimize.minimize(
            lambda t, th=th: 0.5 * np.sum((t - th) ** 2),
            th,
            constraints=cons,
            method="SLSQP",
            options={"ftol": 1e-14},
        )
        assert ref.success
        assert np.linalg.norm(tp - th) <= np.linalg.norm(ref.x - th) + 1e-6
        assert np.allclose(tp, ref.x, atol=1e-4)
        tp2, _ = project_gain(tp, proj)
        assert np.allclose(tp2, tp, atol=1e-12)
    assert n_projected > 20


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_projection_keeps_gain_sign_under_wrong_data(cls: type, rng: np.random.Generator) -> None:
    """Data from a negative-gain plant cannot drive the estimate's DC gain negative."""
    proj = GainProjection(na=1, sign=1, dc_gain_min=0.5, dc_gain_max=20.0)
    est = cls(2, forgetting=0.95, p0=10.0, theta0=[-0.5, 1.0], safety=SafetyNets(projection=proj))
    for _ in range(300):
        phi = rng.normal(size=2)
        est.update(phi, phi @ np.array([-0.5, -1.0]))
        assert _dc_ok(est.theta, proj)
    assert est.counters.projected > 100


# --------------------------------------------------------------------------- settings
@pytest.mark.parametrize(
    ("make", "word"),
    [
        (lambda: BiermanRLS(3, forgetting=1.5), "forgetting"),
        (lambda: BiermanRLS(3, forgetting=0.0), "forgetting"),
        (lambda: RecursiveLeastSquares(3, forgetting=math.nan), "forgetting"),
        (lambda: BiermanRLS(0), "n_params"),
        (lambda: BiermanRLS(2, p0=-1.0), "p0"),
        (lambda: BiermanRLS(2, p0=[[1.0, 2.0], [0.0, 1.0]]), "symmetric"),
        (lambda: BiermanRLS(2, p0=[[1.0, 2.0], [2.0, 1.0]]), "positive definite"),
        (lambda: BiermanRLS(2, theta0=[1.0]), "theta0"),
        (lambda: BiermanRLS(2, dtype=np.int32), "dtype"),
        (lambda: Efra(alpha=0.0), "alpha"),
        (lambda: Efra(delta=0.0), "delta"),
        (lambda: Efra(beta=-1.0), "beta"),
        (lambda: SafetyNets(dead_zone=-0.1), "dead_zone"),
        (lambda: SafetyNets(min_regressor_norm=math.inf), "min_regressor_norm"),
        (lambda: SafetyNets(max_abs_target=0.0), "max_abs_target"),
        (lambda: GainProjection(na=2, sign=0), "sign"),
        (lambda: GainProjection(na=2, dc_gain_min=2.0, dc_gain_max=1.0), "dc_gain_max"),
        (lambda: GainProjection(na=0), "na"),
        (lambda: BiermanRLS(3, safety=SafetyNets(projection=GainProjection(na=3))), "na"),
        (lambda: ArxIdentifier(2, 2, dt=0.1, method="qr"), "method"),  # type: ignore[arg-type]
        (lambda: ArxIdentifier(2, 2, dt=0.0), "dt"),
        (lambda: ArxIdentifier(2, 2, dt=0.1, y_range=(1.0, 0.0)), "y_range"),
        (lambda: ArxIdentifier(2, 2, dt=0.1, initial=Carima([1, 0.5], [1.0], dt=0.1)), "na"),
        (lambda: prbs(10, bias=0.45, amplitude=0.5), "amplitude"),
        (lambda: prbs(10, bias=0.45, amplitude=0.1, i_max=0.4), "bias"),
        (lambda: prbs(10, bias=0.45, amplitude=0.1, order=17), "order"),
        (lambda: multisine(10, dt=0.1, bias=0.45, amplitude=0.1, frequencies=[6.0]), "frequ"),
        (lambda: batch_arx(np.ones(5), np.ones(5), 2, 2, dt=0.1), "samples|rows"),
        (lambda: batch_arx(np.ones(50), np.ones(50), 1, 1, dt=0.1, forgetting=1.2), "forgetting"),
    ],
)
def test_invalid_settings_raise(make, word: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=word):
        make()


def test_update_shape_checked() -> None:
    with pytest.raises(ValueError, match="phi"):
        BiermanRLS(3).update(np.zeros(2), 0.0)


# --------------------------------------------------------------------------- identifier
def test_identifier_rejected_measurement_skips_its_windows(rng: np.random.Generator) -> None:
    true = Carima([1.0, -0.7], [0.4, 0.2], delay=1, dt=0.1)
    u = rng.uniform(0.3, 0.6, size=400)
    y = true.simulate(u)
    ident = ArxIdentifier(
        1,
        2,
        delay=1,
        dt=0.1,
        safety=SafetyNets(reject_nonfinite=True),
        forgetting=1.0,
        p0=1e4,
        y_range=(-50.0, 50.0),
    )
    for t in range(400):
        yt = np.nan if t == 200 else (1e3 if t == 300 else y[t])
        before = [a.tobytes() for a in ident.estimator.state()]
        ident.update(u[t], yt)
        if t in (200, 201, 202, 300, 301, 302):  # y(t), Δy(t), Δy(t−1) involve the bad value
            assert [a.tobytes() for a in ident.estimator.state()] == before
    assert ident.counters.rejected == 2
    t0 = arx_regression(u, y, 1, 2, delay=1)[2][0]  # warm-up: max(na, d + nb) + 1 = 4
    assert ident.counters.skipped == t0 + 2 * 2  # warm-up + two windows after each
    assert rel(ident.model.dc_gain * np.ones(1), np.array([true.dc_gain])) < 1e-3


def test_identifier_from_initial_model_and_model_property() -> None:
    m0 = Carima([1.0, -0.5, 0.1], [0.2, 0.1], delay=3, dt=0.1)
    ident = ArxIdentifier(2, 2, delay=3, dt=0.1, initial=m0, method="classic")
    assert ident.model == m0
    assert ident.estimator.__class__ is RecursiveLeastSquares
    ident.update(0.4, 1.0)
    ident.reset()
    assert ident.model == m0 and ident.counters.samples == 0


# --------------------------------------------------------------------------- excitation
def test_prbs_is_a_maximum_length_sequence() -> None:
    for order in (3, 7, 10):
        period = 2**order - 1
        u = prbs(2 * period, bias=0.45, amplitude=0.1, order=order, seed=5)
        x = np.where(u > 0.45, 1.0, -1.0)
        assert np.array_equal(x[:period], x[period:])
        assert x[:period].sum() == 1.0  # one more +1 than −1
        ac = [x[:period] @ np.roll(x[:period], k) for k in range(1, period)]
        assert np.all(np.array(ac) == -1.0)  # two-valued autocorrelation
        assert np.all((u >= 0.0) & (u <= 0.85))
    u = prbs(30, bias=0.4, amplitude=0.2, order=4, clock=3)
    assert np.all(u[0::3] == u[1::3]) and np.all(u[0::3] == u[2::3])


def test_multisine_spectrum_and_range() -> None:
    n, dt = 2000, 0.1
    u = multisine(n, dt=dt, bias=0.45, amplitude=0.3, f_min=0.05, f_max=2.0, n_tones=8)
    assert np.max(np.abs(u - 0.45)) == pytest.approx(0.3, rel=1e-12)
    assert np.all((u >= 0.0) & (u <= 0.85))
    spec = np.abs(np.fft.rfft(u - u.mean()))
    lines = np.sort(np.argsort(spec)[-8:])
    assert np.all(spec[lines] > 1e3 * np.median(spec))  # whole periods: no leakage
    df = 1.0 / (n * dt)
    assert lines[0] * df == pytest.approx(0.05, abs=df) and lines[-1] * df <= 2.0 + df


# ----------------------------------------------------------------------------- trace bound
@pytest.mark.parametrize("alpha", [None, 0.5])
def test_trace_bound_classic_ud_and_symbolic_agree(alpha: float | None,
                                                   rng: np.random.Generator) -> None:
    """Classic ≡ UD ≡ symbolic UD with the trace bound active (both the floor and the ceiling
    bind in this run), at every step."""
    from smampc.identification import TraceBound, pack_u, ud_update_function

    n = 6
    nets = SafetyNets(trace_bound=TraceBound(t_min=2.0, t_max=8.0, alpha=alpha))
    c = RecursiveLeastSquares(n, forgetting=0.95, p0=5.0, safety=nets)
    u = BiermanRLS(n, forgetting=0.95, p0=5.0, safety=nets)
    fn = ud_update_function(n, forgetting=0.95, safety=nets)
    th, U, D = u.theta.copy(), pack_u(u.U), u.D.copy()
    traces = []
    for k in range(600):
        # bursts of excitation, then a near-constant regressor (P grows toward the ceiling)
        burst = (k // 100) % 2 == 0
        phi = rng.normal(size=n) if burst else np.r_[1.0, 0.01 * rng.normal(size=n - 1)]
        y = float(phi @ np.arange(1.0, n + 1.0) + 0.01 * rng.normal())
        c.update(phi, y)
        u.update(phi, y)
        th, U, D = (np.asarray(v, dtype=float).ravel() for v in fn(th, U, D, phi, y)[:3])
        assert rel(u.theta, c.theta) < 1e-10 and rel(u.P, c.P) < 1e-10
        assert rel(th, u.theta) < 1e-12 and rel(D, u.D) < 1e-12
        traces.append(np.trace(c.P))
    assert max(traces) <= 8.0 * (1 + 1e-12) and min(traces) >= 2.0 * (1 - 1e-12)
    assert max(traces) > 7.99 and min(traces) < 2.01  # both bounds were active


def test_trace_bound_validation() -> None:
    from smampc.identification import Efra, TraceBound

    with pytest.raises(ValueError, match="t_max"):
        TraceBound(t_min=5.0, t_max=5.0)
    with pytest.raises(ValueError, match="t_min"):
        TraceBound(t_min=-1.0)
    with pytest.raises(ValueError, match="alpha"):
        TraceBound(alpha=1.5)
    with pytest.raises(ValueError, match="efra and trace_bound"):
        SafetyNets(efra=Efra(), trace_bound=TraceBound())
    with pytest.raises(ValueError, match="covariance"):
        SafetyNets.sma_default(5, covariance="constant")
    assert SafetyNets.sma_default(5, covariance="trace").trace_bound == TraceBound(
        t_min=0.05, t_max=30.0, alpha=0.5
    )


def test_p0_beyond_the_allowed_range_is_refused() -> None:
    """p0 = 1e39 would be inf in float32 (D = [nan, inf] before): refused, named, with range."""
    with pytest.raises(ValueError, match=r"p0=1e\+39 is outside the allowed range"):
        BiermanRLS(2, p0=1e39, dtype=np.float32)
    with pytest.raises(ValueError, match=r"p0 has an entry 1(e\+13|0000000000000\.0)"):
        BiermanRLS(2, p0=np.diag([1.0, 1e13]))
    BiermanRLS(2, p0=1e12, dtype=np.float32)  # the ceiling itself is fine


def test_efra_refuses_an_initial_covariance_it_cannot_keep_positive() -> None:
    """Above (1/λ − α)/δ (≈ 520 for the SMA defaults) the first EFRA step makes P indefinite:
    BiermanRLS would then reject every update (frozen at θ0) and the classic estimator keep a
    negative covariance — refused up front; just below, both agree and P stays positive."""
    nets = SafetyNets.sma_default(2)
    assert nets.efra is not None
    limit = nets.efra.p0_limit(0.98)
    assert limit == pytest.approx((1 / 0.98 - 0.5) / 1e-3)
    for cls in (BiermanRLS, RecursiveLeastSquares):
        with pytest.raises(ValueError, match=r"p0 \(largest eigenvalue 1000\.0\) must be <"):
            cls(4, forgetting=0.98, p0=1000.0, safety=nets)
    ud = BiermanRLS(4, forgetting=0.98, p0=0.9 * limit, safety=nets)
    cl = RecursiveLeastSquares(4, forgetting=0.98, p0=0.9 * limit, safety=nets)
    for _ in range(3):
        for est in (ud, cl):
            est.update(np.array([0.0, 0.0, 1.0, 0.0]), 1.0)
        assert ud.last_flags == cl.last_flags
    np.testing.assert_allclose(ud.theta, cl.theta, rtol=1e-9)
    assert np.linalg.eigvalsh(cl.P).min() > 0.0 and np.all(ud.D > 0.0)
    assert ud.theta[2] > 0.4  # it learned


def test_ud_trace_is_one_definition_for_floats_float32_arrays_and_symbols() -> None:
    """tr(U D Uᵀ) from the factors: the trace of P, and the same bits in every arithmetic."""
    import casadi as ca

    from smampc.identification import ud_trace, ud_trace_columns, ud_weighted_trace, udu_compose

    rng = np.random.default_rng(7)
    n = 6
    U = np.triu(rng.normal(size=(n, n)), 1) + np.eye(n)
    D = rng.uniform(0.1, 3.0, size=n)
    u = [float(U[i, j]) for j in range(n) for i in range(j)]
    d = [float(v) for v in D]
    t = ud_trace(u, d)
    assert t == pytest.approx(float(np.trace(udu_compose(U, D))), rel=1e-13)
    # the two halves compose to the whole, in the same order
    assert ud_weighted_trace(d, ud_trace_columns(u, n)) == t
    # symbols: the CasADi expression evaluates to the float's bits
    us, ds = ca.SX.sym("u", len(u)), ca.SX.sym("d", n)
    f = ca.Function("tr", [us, ds], [ud_trace([us[k] for k in range(len(u))],
                                              [ds[j] for j in range(n)])])
    assert float(f(u, d)) == t
    # float32 stays float32 when told its 1 and 0
    u32, d32 = [np.float32(v) for v in u], [np.float32(v) for v in d]
    t32 = ud_trace(u32, d32, one=np.float32(1.0), zero=np.float32(0.0))
    assert isinstance(t32, np.float32)
    assert t32 == pytest.approx(t, rel=1e-5)
    # arrays with one column per step give each column's scalar trace
    U_steps = np.stack([np.array(u), 2.0 * np.array(u)], axis=1)
    D_steps = np.stack([D, 0.5 * D], axis=1)
    tt = ud_trace(list(U_steps), list(D_steps))
    assert tt[0] == t
    assert tt[1] == ud_trace(list(U_steps[:, 1]), list(D_steps[:, 1]))
