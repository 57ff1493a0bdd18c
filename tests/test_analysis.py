"""Tests of smampc.analysis: the RST form reproduces the GPC loop; margins are consistent."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy import signal

from smampc.analysis import analyze, frozen_time_margins, rst_from_gpc
from smampc.gpc import Gpc, t_filter_history
from smampc.model import Carima

PAPER = dict(n1=4, n2=20, nu=7, move_weight=0.25)


def paper_model() -> Carima:
    return Carima(np.poly([0.9, 0.7, 0.3, -0.2, 0.1]), [0.1, 0.05, 0.02, 0.01], delay=3, dt=0.1)


def simulate_gpc_loop(gpc: Gpc, plant: Carima, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop from rest: plant difference equation, Gpc.increment with w = r(t)·1."""
    s = gpc.settings
    n = r.size
    y, u = np.zeros(n), np.zeros(n)
    du = np.zeros(n)
    for t in range(n):
        y[t] = -sum(plant.a[i] * y[t - i] for i in range(1, plant.na + 1) if t >= i)
        y[t] += sum(plant.b[i] * u[t - plant.nk - i] for i in range(plant.nb)
                    if t - plant.nk - i >= 0)
        if s.nt:
            yh, duh = t_filter_history(s.t_filter, y[: t + 1], du[:t], n_y=s.n_y_past,
                                       n_du=s.n_du_past)
        else:
            yh = np.array([y[t - i] if t >= i else 0.0 for i in range(s.n_y_past)])
            duh = np.array([du[t - 1 - k] if t - 1 - k >= 0 else 0.0
                            for k in range(s.n_du_past)])
        du[t] = gpc.increment(yh, duh, r[t])
        u[t] = (u[t - 1] if t else 0.0) + du[t]
    return y, u


@pytest.mark.parametrize(
    "case", ["nominal", "mismatch", "t_filter", "worked_example"]
)
def test_rst_reproduces_simulated_closed_loop(case: str) -> None:
    model = paper_model()
    kw: dict = dict(PAPER)
    plant = model
    if case == "mismatch":
        plant = Carima(np.poly([0.85, 0.7, 0.35, -0.2, 0.1]), 1.2 * model.b, delay=3, dt=0.1)
        kw["move_weight"] = 2.0
    elif case == "t_filter":
        kw["t_filter"] = [1.0, -0.8]
    elif case == "worked_example":
        model = plant = Carima([1.0, -0.8], [0.4, 0.6], dt=0.1)
        kw = dict(n1=1, n2=3, nu=3, move_weight=0.8)
    g = Gpc(model, **kw)
    n = 150
    r = np.where(np.arange(n) < 60, 1.0, -0.5)
    y_sim, u_sim = simulate_gpc_loop(g, plant, r)
    res = analyze(g, plant=plant)
    assert res.stable
    # y = q^-(d+1) B T r / Pc and u = A T r / Pc, both from rest
    num_y = np.convolve(np.concatenate([np.zeros(plant.nk), plant.b]), res.rst.T)
    y_rst = signal.lfilter(num_y, res.char_poly, r)
    u_rst = signal.lfilter(np.convolve(plant.a, res.rst.T), res.char_poly, r)
    scale = max(1.0, np.max(np.abs(y_sim)))
    np.testing.assert_allclose(y_rst, y_sim, atol=1e-9 * scale)
    np.testing.assert_allclose(u_rst, u_sim, atol=1e-9 * max(1.0, np.max(np.abs(u_sim))))
    # the difference-equation form of the same controller, driven by the recorded y (open loop:
    # R can have roots outside the unit circle — the paper's tuning does, |z| ≈ 1.2 — so rounding
    # grows like |z|^t; compare over the first 50 samples)
    rst = res.rst
    du_hist: list[float] = []
    for t in range(n):
        yh = [y_sim[t - i] if t >= i else 0.0 for i in range(rst.S.size)]
        rh = [r[t - 1 - i] if t - 1 - i >= 0 else 0.0 for i in range(rst.T.size)]
        d = rst.step(r[t], yh, du_hist[::-1], rh)
        du_hist.append(d)
    u_scale = max(1.0, np.max(np.abs(u_sim)))
    np.testing.assert_allclose(np.cumsum(du_hist)[:50], u_sim[:50], atol=1e-9 * u_scale)
    # python-control route: y/r = feedback(P, C_fb) · C_ref. The product is not minimal (the
    # controller's unstable poles cancel only numerically), hence the looser tolerance.
    P = plant.to_tf()
    cl = control.feedback(P, rst.feedback_tf()) * rst.reference_tf()
    resp = control.forced_response(cl, T=np.arange(n) * plant.dt, U=r)
    np.testing.assert_allclose(np.ravel(resp.outputs), y_sim, atol=1e-5 * scale)


def test_integral_action_S1_equals_T1() -> None:
    for t_filter in (None, [1.0, -0.6]):
        g = Gpc(paper_model(), **PAPER, t_filter=t_filter)  # type: ignore[arg-type]
        rst = rst_from_gpc(g)
        assert np.sum(rst.S) == pytest.approx(np.sum(rst.T), rel=1e-10)
        assert rst.R[0] == 1.0


def test_margins_consistent_with_frequency_response_and_poles() -> None:
    model = paper_model()
    g = Gpc(model, n1=4, n2=20, nu=2, move_weight=5.0)
    res = analyze(g, omega=np.linspace(1e-5, np.pi / model.dt, 20001))
    assert res.stable
    # modulus margin = 1 / max|S| (dense grid)
    assert res.modulus_margin == pytest.approx(1.0 / res.max_sensitivity, rel=1e-3)
    # S + T = 1 and KS = C S on the grid
    np.testing.assert_allclose(res.sensitivity + res.complementary, 1.0, atol=1e-10)
    # closed-loop poles agree with python-control's feedback(L, 1)
    cl_poles = np.sort_complex(np.asarray(control.feedback(res.loop, 1).poles()))
    ours = np.sort_complex(res.poles)
    big = np.abs(cl_poles) > 1e-6
    np.testing.assert_allclose(
        np.sort(np.abs(cl_poles[big])), np.sort(np.abs(ours[np.abs(ours) > 1e-6])), atol=1e-6
    )
    # gain margin: scaling the plant gain just below/above gm keeps/loses stability
    gm = res.gain_margin
    assert 1.0 < gm < np.inf
    for k, expect in ((0.98 * gm, True), (1.02 * gm, False)):
        scaled = Carima(model.a, k * model.b, delay=model.delay, dt=model.dt)
        assert analyze(g, plant=scaled).stable is expect
    assert 0.0 < res.phase_margin < 180.0


def test_frozen_time_margins_matches_analyze_and_flags_bad_rows() -> None:
    m1 = paper_model()
    m2 = Carima(m1.a, 0.5 * m1.b, delay=3, dt=0.1)
    thetas = np.vstack([m1.theta, m2.theta, np.full(9, np.nan), m1.theta])
    fr = frozen_time_margins(
        thetas, na=5, nb=4, delay=3, dt=0.1, **PAPER  # type: ignore[arg-type]
    )
    for k, m in ((0, m1), (1, m2), (3, m1)):
        ref = analyze(Gpc(m, **PAPER))  # type: ignore[arg-type]
        assert fr.gain_margin[k] == pytest.approx(ref.gain_margin, rel=1e-9)
        assert fr.phase_margin[k] == pytest.approx(ref.phase_margin, rel=1e-9)
        assert fr.modulus_margin[k] == pytest.approx(ref.modulus_margin, rel=1e-9)
        assert fr.stable[k] == ref.stable
        assert fr.pole_radius[k] == pytest.approx(np.max(np.abs(ref.poles)), rel=1e-9)
    assert np.isnan(fr.gain_margin[2]) and not fr.stable[2]
    np.testing.assert_allclose(fr.time, [0.0, 0.1, 0.2, 0.3])


def test_invalid_inputs_raise() -> None:
    g = Gpc(paper_model(), **PAPER)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="Gpc"):
        analyze("gpc")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"plant\.dt=1"):
        analyze(g, plant=Carima([1.0, -0.5], [1.0], dt=1.0))
    with pytest.raises(ValueError, match="thetas has 3 columns"):
        frozen_time_margins(
            np.zeros((2, 3)), na=5, nb=4, delay=3, dt=0.1, **PAPER  # type: ignore[arg-type]
        )
    with pytest.raises(ValueError, match="dt=0"):
        frozen_time_margins(
            np.zeros((2, 9)), na=5, nb=4, delay=3, dt=0.0, **PAPER  # type: ignore[arg-type]
        )


def test_several_gain_crossovers_all_margins_reported() -> None:
    """A stable loop that crosses |L| = 1 three times: ``phase_margin`` follows
    python-control's convention (smallest magnitude, signed: −44°), and ``phase_margins``
    lists every crossover's margin, each checked against a brute-force frequency grid."""
    model = Carima([1.0, -2.0, 1.6, -0.7, 0.2, -0.03], [0.02, 0.03, 0.01, -0.005], delay=3,
                   dt=0.1)
    res = analyze(Gpc(model, n1=4, n2=20, nu=7, move_weight=0.25))
    assert res.stable
    assert len(res.phase_margins) == 3
    assert res.phase_margin == min(res.phase_margins, key=abs) < 0.0
    assert any(pm > 0.0 for pm in res.phase_margins)
    # brute force: the crossovers of |L| = 1 on a fine grid, their phases + 180°
    w = np.linspace(1e-4, np.pi / model.dt, 400001)
    L = res.loop(np.exp(1j * w * model.dt))
    mag = np.abs(L)
    idx = np.nonzero(np.diff(np.sign(mag - 1.0)))[0]
    pm_grid = sorted((np.degrees(np.angle(L[i])) + 180.0 + 180.0) % 360.0 - 180.0 for i in idx)
    np.testing.assert_allclose(sorted(res.phase_margins), pm_grid, atol=0.05)
    assert res.gain_margin in res.gain_margins or np.isinf(res.gain_margin)
