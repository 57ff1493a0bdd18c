"""Symbolic UD ≡ BiermanRLS; 10⁶-step soaks; overflow negative control; float32 definiteness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smampc.identification import (
    BiermanRLS,
    Efra,
    GainProjection,
    RecursiveLeastSquares,
    RlsFlag,
    SafetyNets,
    efra_fixed_point,
    pack_u,
    ud_soak,
    ud_update_function,
    unpack_u,
)

N = 9  # the paper's na + nb


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


# --------------------------------------------------------------------------- symbolic ≡ numpy
NETS = {
    "plain": SafetyNets(),
    "efra": SafetyNets(efra=Efra(alpha=0.5, beta=0.005, delta=0.005)),
    "all": SafetyNets(
        efra=Efra(alpha=0.5, beta=0.002, delta=0.002),
        dead_zone=0.02,
        min_regressor_norm=0.3,
        projection=GainProjection(na=5, sign=1, dc_gain_min=0.5, dc_gain_max=3.0),
        reject_nonfinite=True,
        max_abs_regressor=2.0,
        max_abs_target=3.0,
    ),
}


@pytest.mark.parametrize("key", list(NETS))
def test_symbolic_update_equals_bierman(key: str) -> None:
    """Same θ, U, D, e, flags at every step of a long random run (≤ 1e-12 relative)."""
    nets = NETS[key]
    rng = np.random.default_rng(7)
    lam = 0.97
    est = BiermanRLS(N, forgetting=lam, p0=5.0, safety=nets)
    fn = ud_update_function(N, forgetting=lam, safety=nets)
    fn_full = ud_update_function(N, forgetting=lam, safety=nets, packed=False)
    theta, u, d = est.theta.copy(), pack_u(est.U), est.D.copy()
    th_true = np.array([-1.2, 0.3, 0.1, 0.05, 0.02, 0.3, 0.2, 0.1, 0.05])
    seen = 0
    worst = 0.0
    for k in range(3000):
        phi = rng.normal(size=N) * 0.5
        y = phi @ th_true + 0.03 * rng.normal()
        if key == "all" and k % 50 == 7:
            phi[k % N] = [np.nan, np.inf, 5.0][k % 3]
        if key == "all" and k % 50 == 19:
            phi *= 0.01  # below min_regressor_norm
        e = est.update(phi, y)
        out = [np.asarray(v, dtype=float).ravel() for v in fn(theta, u, d, phi, y)]
        if k % 500 == 0:
            full = fn_full(theta, unpack_u(u, N), d, phi, y)
            assert np.array_equal(np.asarray(full[1]), unpack_u(out[1], N))
        theta, u, d, e_s, flags = out
        assert int(flags[0]) == int(est.last_flags)
        seen |= int(flags[0])
        if math.isnan(e):
            assert math.isnan(e_s[0])
        else:
            assert e_s[0] == pytest.approx(e, rel=1e-12, abs=1e-14)
        worst = max(worst, rel(theta, est.theta), rel(unpack_u(u, N), est.U), rel(d, est.D))
    assert worst <= 1e-12
    if key == "all":  # every net was engaged during the run
        for flag in (RlsFlag.REJECTED, RlsFlag.FROZEN, RlsFlag.DEAD_ZONE, RlsFlag.PROJECTED):
            assert seen & flag
        assert est.counters.applied > 1000


# --------------------------------------------------------------------------- 10⁶-step soaks
@pytest.fixture(scope="module")
def jitdir(tmp_path_factory: pytest.TempPathFactory) -> str:
    return str(tmp_path_factory.mktemp("jit"))


def test_soak_efra_rest_converges_to_p_star(jitdir: str) -> None:
    """φ ≡ 0 for 10⁶ steps: P → p*·I exactly (λ = 0.95, β = δ = 0.005: p* = 10.6205)."""
    lam, beta, delta = 0.95, 0.005, 0.005
    fn = ud_update_function(N, forgetting=lam, safety=SafetyNets(efra=Efra(0.5, beta, delta)))
    th0 = np.linspace(-1, 1, N)
    r = ud_soak(
        fn, th0, np.eye(N), np.ones(N), np.zeros(N), 0.0, n_steps=1_000_000, directory=jitdir
    )
    p_star = efra_fixed_point(lam, beta, delta)
    assert p_star == pytest.approx(10.6205, abs=5e-5)
    assert rel(r.D, np.full(N, p_star)) < 1e-13
    assert np.array_equal(r.U, np.eye(N))
    assert r.theta_drift == 0.0 and r.nonfinite == 0
    assert r.trace_max <= N * p_star * (1 + 1e-12) and r.d_min >= 1.0
    print(f"\nEFRA rest soak 1e6 steps: D -> {r.D[0]:.10f}, p* = {p_star:.10f}")


@pytest.mark.parametrize("phi_kind", ["zero", "constant"])
def test_soak_sma_nets(phi_kind: str, jitdir: str) -> None:
    """SMA nets on, 10⁶ steps of zero or constant excitation: bounded, finite, θ still."""
    lam = 0.98
    nets = SafetyNets.sma_default(5)
    fn = ud_update_function(N, forgetting=lam, safety=nets)
    est = BiermanRLS(
        N,
        forgetting=lam,
        p0=10.0,
        safety=nets,
        theta0=[-1.5, 0.6, 0.0, 0.0, 0.0, 0.5, 0.3, 0.1, 0.1],
    )
    assert nets.efra is not None
    p_star = efra_fixed_point(lam, nets.efra.beta, nets.efra.delta)
    if phi_kind == "zero":
        phi, y = np.zeros(N), 0.0
    else:
        phi = np.array([-0.05, 0.02, 0.0, 0.01, 0.0, 0.1, 0.0, -0.1, 0.05])
        y = 0.3  # inconsistent with θ0: the estimator keeps being pushed
    r = ud_soak(fn, est.theta, est.U, est.D, phi, y, n_steps=1_000_000, directory=jitdir)
    assert r.nonfinite == 0
    assert r.flag_counts["UNSTABLE"] == 0 and r.flag_counts["REJECTED"] == 0
    assert r.d_min > 0.0
    P = r.U @ np.diag(r.D) @ r.U.T
    ev = np.linalg.eigvalsh(P)
    # P⁺ ≼ P/λ + βI − δP² and p ↦ p/λ + β − δp² is increasing below 1/(2δλ): from P0 ≼ p*I
    # no eigenvalue can exceed p*
    assert ev.max() <= max(10.0, p_star) * (1 + 1e-9)
    assert r.trace_max <= N * max(10.0, p_star) * (1 + 1e-9)
    assert ev.min() > 0.0
    if phi_kind == "zero":
        assert r.flag_counts["FROZEN"] == 1_000_000
        assert r.theta_drift == 0.0 and np.array_equal(r.theta, est.theta)
    else:
        # the excited direction is learned (up to the dead zone) and the gain box holds
        assert abs(y - phi @ r.theta) < nets.dead_zone * (1 + 1e-9)
        x = 1 + r.theta[:5].sum()
        assert 0.5 * x - 1e-9 <= r.theta[5:].sum() <= 500.0 * x + 1e-9
    print(
        f"\nSMA soak ({phi_kind}): trace(P) in [{r.trace_min:.4g}, {r.trace_max:.4g}], "
        f"eig(P) in [{ev.min():.4g}, {ev.max():.4g}], p* = {p_star:.4g}, {r.flag_counts}"
    )


def test_soak_efra_constant_excitation(jitdir: str) -> None:
    """EFRA alone, φ ≡ c, 10⁶ steps: the unexcited directions settle at p*, none beyond."""
    lam, beta, delta = 0.95, 0.005, 0.005
    fn = ud_update_function(N, forgetting=lam, safety=SafetyNets(efra=Efra(0.5, beta, delta)))
    c = np.linspace(0.5, -0.5, N) + 0.1
    th_true = np.linspace(0.2, -0.3, N)
    r = ud_soak(
        fn,
        np.zeros(N),
        np.eye(N),
        np.ones(N),
        c,
        float(c @ th_true),
        n_steps=1_000_000,
        directory=jitdir,
    )
    p_star = efra_fixed_point(lam, beta, delta)
    P = r.U @ np.diag(r.D) @ r.U.T
    ev = np.linalg.eigvalsh(P)
    assert r.nonfinite == 0 and r.d_min > 0.0
    assert ev.max() <= p_star * (1 + 1e-9) and ev.min() > 0.0
    assert r.trace_max <= N * p_star * (1 + 1e-9)
    # N − 1 directions ⟂ c are unexcited and sit at p* exactly
    assert np.sum(np.abs(ev - p_star) < 1e-9 * p_star) == N - 1
    assert abs(c @ r.theta - c @ th_true) < 1e-12


# --------------------------------------------------------------------------- negative control
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("cls", [RecursiveLeastSquares, BiermanRLS])
def test_plain_rls_overflows_where_predicted(dtype: type, cls: type) -> None:
    """No nets, φ ≡ 0: P(t) = P0 λ⁻ᵗ overflows at t* = ⌊ln(max/P0)/ln(1/λ)⌋ + 1."""
    lam, p0 = 0.98, 1e3
    fmax = float(np.finfo(dtype).max)
    t_pred = math.floor(math.log(fmax / p0) / math.log(1 / lam)) + 1
    est = cls(N if dtype is np.float64 else 3, forgetting=lam, p0=p0, dtype=dtype)
    zero = np.zeros(est.n_params)
    t_obs = None
    with np.errstate(all="ignore"):
        for t in range(1, t_pred + 10):
            est.update(zero, 0.0)
            if not np.all(np.isfinite(est.D if cls is BiermanRLS else est.P)):
                t_obs = t
                break
    expected = {np.float64: 34_792, np.float32: 4_050}[dtype]
    assert t_pred == expected
    assert t_obs == t_pred
    print(f"\n{cls.__name__} {np.dtype(dtype).name}: overflow at step {t_obs} (predicted {t_pred})")


# --------------------------------------------------------------------------- float32
def test_float32_ud_stays_definite_where_classic_does_not() -> None:
    """Ill-conditioned regressors (two nearly collinear columns), λ = 0.99, float32, 10⁵ steps.

    Classic RLS (eq. 13c) loses positive definiteness (an eigenvalue of sym(P) ≤ 0, or a
    non-finite entry); Bierman UD keeps ``D > 0`` and finite throughout and still tracks the
    float64 estimate's prediction in the well-excited direction.
    """
    rng = np.random.default_rng(11)
    lam, eps, steps = 0.99, 1e-3, 100_000
    th = np.array([1.0, -0.5, 0.25])
    classic = RecursiveLeastSquares(3, forgetting=lam, p0=1e3, dtype=np.float32)
    ud = BiermanRLS(3, forgetting=lam, p0=1e3, dtype=np.float32)
    lost = None
    d_min = math.inf
    err2 = 0.0
    with np.errstate(all="ignore"):
        for t in range(steps):
            base = math.sin(0.05 * t)
            phi = np.array([base, base + eps * rng.normal(), 1.0])
            y = phi @ th + 1e-3 * rng.normal()
            e = ud.update(phi, y)
            d_min = min(d_min, float(ud.D.min()))
            assert np.all(np.isfinite(ud.D)) and np.all(np.isfinite(ud.U))
            assert np.all(np.isfinite(ud.theta))
            if t > steps - 1000:
                err2 += e * e
            if lost is None:
                classic.update(phi, y)
                P = classic.P.astype(float)
                if not np.all(np.isfinite(P)) or np.linalg.eigvalsh(0.5 * (P + P.T))[0] <= 0:
                    lost = t + 1
    assert d_min > 0.0
    # U, D (float32 values, exactly) represent a positive definite P
    P_ud = ud.U.astype(float) @ np.diag(ud.D.astype(float)) @ ud.U.T.astype(float)
    assert np.linalg.eigvalsh(P_ud)[0] > 0.0
    assert lost is not None and lost < steps
    # prediction error of the float32 UD estimate at the noise level (1e-3) plus float32
    # rounding of y (≈ 1e-7): it is still identifying, not just finite
    assert math.sqrt(err2 / 999) < 3e-3
    print(f"\nfloat32: classic RLS lost definiteness at step {lost}; UD min(D) = {d_min:.3g}")


@pytest.mark.parametrize("phi_kind", ["zero", "constant"])
def test_soak_sma_trace_nets(phi_kind: str, jitdir: str) -> None:
    """The adaptive controller's default nets (trace bound, EFRA's normalised gain), 10⁶ steps
    of zero or constant excitation: finite, trace(P) never above its ceiling, θ still at rest."""
    lam = 0.98
    nets = SafetyNets.sma_default(5, covariance="trace")
    assert nets.trace_bound is not None
    fn = ud_update_function(N, forgetting=lam, safety=nets)
    est = BiermanRLS(N, forgetting=lam, p0=10.0, safety=nets,
                     theta0=[-1.5, 0.6, 0.0, 0.0, 0.0, 0.5, 0.3, 0.1, 0.1])
    if phi_kind == "zero":
        phi, y = np.zeros(N), 0.0
    else:
        phi = np.array([-0.05, 0.02, 0.0, 0.01, 0.0, 0.1, 0.0, -0.1, 0.05])
        y = 0.3
    r = ud_soak(fn, est.theta, est.U, est.D, phi, y, n_steps=1_000_000, directory=jitdir)
    assert r.nonfinite == 0 and r.d_min > 0.0
    assert r.flag_counts["UNSTABLE"] == 0 and r.flag_counts["REJECTED"] == 0
    # P0 = 10·I has trace 90 > 30: the first accepted update rescales, none exceeds 30 after
    assert r.trace_max <= max(90.0, nets.trace_bound.t_max) * (1 + 1e-9)
    P = r.U @ np.diag(r.D) @ r.U.T
    if phi_kind == "zero":
        assert r.flag_counts["FROZEN"] == 1_000_000 and np.array_equal(r.theta, est.theta)
    else:
        assert np.trace(P) <= nets.trace_bound.t_max * (1 + 1e-9)
        assert abs(y - phi @ r.theta) < nets.dead_zone * (1 + 1e-9)
    print(f"\nSMA trace-net soak ({phi_kind}): trace(P) in [{r.trace_min:.4g}, {r.trace_max:.4g}]")
