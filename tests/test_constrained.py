"""Tests of smampc.gpc.constrained: QP ≡ closed form when inactive, constraints, failure policy."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from smampc.gpc import Gpc
from smampc.gpc.constrained import (
    ConstrainedGpc,
    Fallback,
    OsqpSettings,
    SoftOutputBand,
)
from smampc.model import Carima

I_MAX = 0.85
PAPER = dict(n1=4, n2=20, nu=7, move_weight=0.25)


def paper_model() -> Carima:
    return Carima(np.poly([0.9, 0.7, 0.3, -0.2, 0.1]), [0.1, 0.05, 0.02, 0.01], delay=3, dt=0.1)


def random_model(rng: np.random.Generator) -> Carima:
    na, nb, d = int(rng.integers(1, 5)), int(rng.integers(1, 4)), int(rng.integers(0, 4))
    a = np.real(np.poly(rng.uniform(-0.9, 0.95, size=na)))
    b = rng.uniform(0.05, 0.5, size=nb)
    return Carima(a, b, delay=d, dt=0.1)


def cost(c: Gpc, plan: np.ndarray, y: np.ndarray, du: np.ndarray, w: np.ndarray) -> float:
    e = c.G @ plan + c.free_response(y, du) - w
    return float(e @ e + c.settings.move_weight * plan @ plan)


def histories(rng: np.random.Generator, c: Gpc | ConstrainedGpc) -> tuple[np.ndarray, np.ndarray]:
    s = c.settings
    return rng.normal(scale=0.3, size=s.n_y_past), rng.normal(scale=0.02, size=s.n_du_past)


# ----------------------------------------------------------------------------- equivalence
def test_qp_equals_closed_form_when_no_constraint_active(rng: np.random.Generator) -> None:
    worst, checked = 0.0, 0
    for k in range(60):
        model = random_model(rng)
        n1 = model.delay + 1
        kw: dict[str, Any] = dict(n1=n1, n2=n1 + int(rng.integers(3, 15)), move_weight=0.3)
        kw["nu"] = int(rng.integers(1, kw["n2"] - n1 + 2))
        g = Gpc(model, **kw)
        extra: dict[str, Any] = {}
        if k % 3 == 1:
            extra["du_max"] = 1e3
        if k % 3 == 2:
            extra["y_soft"] = SoftOutputBand(lower=-1e3, upper=1e3)
        c = ConstrainedGpc(model, **kw, u_min=-5.0, u_max=5.0, **extra)
        y, du = histories(rng, c)
        w = rng.normal(size=c.settings.rows)
        # the premise: no bound active — draws whose unconstrained plan leaves the drive's
        # ±5 A box (the widest the settings accept) are not this test's case
        if np.max(np.abs(0.2 + np.cumsum(g.plan(y, du, w)))) > 4.9:
            continue
        checked += 1
        du_qp = c.increment(y, du, w, u_prev=0.2)
        assert c.last_info is not None and c.last_info.fallback == Fallback.NONE
        worst = max(worst, abs(du_qp - g.increment(y, du, w)))
        assert c.last_plan is not None
        np.testing.assert_allclose(c.last_plan, g.plan(y, du, w), atol=1e-4 * I_MAX)
    assert checked >= 15
    assert worst <= 1e-4 * I_MAX


def test_update_model_updates_P(rng: np.random.Generator) -> None:
    m1 = paper_model()
    m2 = Carima(m1.a, 2.5 * m1.b, delay=3, dt=0.1)
    c = ConstrainedGpc(m1, **PAPER, u_min=-5.0, u_max=5.0)  # type: ignore[arg-type]
    y, du = histories(rng, c)
    c.increment(y, du, 0.4, u_prev=0.0)
    c.update_model(m2)
    du2 = c.increment(y, du, 0.4, u_prev=0.0)
    assert du2 == pytest.approx(Gpc(m2, **PAPER).increment(y, du, 0.4), abs=1e-4 * I_MAX)  # type: ignore[arg-type]
    c.update_model(m1.theta)
    assert c.increment(y, du, 0.4, u_prev=0.0) == pytest.approx(
        Gpc(m1, **PAPER).increment(y, du, 0.4), abs=1e-4 * I_MAX)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- active limits
def test_limits_hold_and_qp_beats_clipping(rng: np.random.Generator) -> None:
    model = paper_model()
    g = Gpc(model, **PAPER)  # type: ignore[arg-type]
    c = ConstrainedGpc(model, **PAPER, du_max=0.08)  # type: ignore[arg-type]
    active = 0
    for _ in range(30):
        y, du = histories(rng, c)
        w = rng.uniform(-1.0, 3.0) * np.ones(c.settings.rows)
        u_prev = float(rng.uniform(0.0, I_MAX))
        d = c.increment(y, du, w, u_prev=u_prev)
        info = c.last_info
        assert info is not None and info.fallback == Fallback.NONE, info
        assert -1e-12 <= u_prev + d <= I_MAX + 1e-12 and abs(d) <= 0.08 + 1e-12
        plan = c.last_plan
        assert plan is not None
        u_traj = u_prev + np.cumsum(plan)
        tol = 1e-5
        assert np.all(u_traj >= -tol) and np.all(u_traj <= I_MAX + tol)
        assert np.all(np.abs(plan) <= 0.08 + tol)
        # clipped closed form: clip each move and the running current
        cf = g.plan(y, du, w)
        if np.all(np.abs(cf) <= 0.08) and np.all((u_prev + np.cumsum(cf) >= 0)
                                                  & (u_prev + np.cumsum(cf) <= I_MAX)):
            continue
        active += 1
        clipped, u = [], u_prev
        for m in cf:
            m = min(max(m, -0.08), 0.08)
            u_new = min(max(u + m, 0.0), I_MAX)
            clipped.append(u_new - u)
            u = u_new
        assert cost(g, plan, y, du, w) <= cost(g, np.array(clipped), y, du, w) + 1e-7
    assert active >= 10


def test_soft_output_band_reduces_overshoot_and_stays_feasible(rng: np.random.Generator) -> None:
    model = paper_model()
    hard = ConstrainedGpc(model, **PAPER, u_min=-5, u_max=5)  # type: ignore[arg-type]
    soft = ConstrainedGpc(model, **PAPER, u_min=-5, u_max=5,  # type: ignore[arg-type]
                          y_soft=SoftOutputBand(upper=0.5, weight=1e4))
    y, du = np.zeros(6), np.zeros(6)
    w = np.full(17, 1.0)  # asks for more than the band allows: slacks must absorb it
    hard.increment(y, du, w, u_prev=0.0)
    soft.increment(y, du, w, u_prev=0.0)
    assert soft.last_info is not None and soft.last_info.fallback == Fallback.NONE
    assert hard.last_plan is not None and soft.last_plan is not None
    g = Gpc(model, **PAPER)  # type: ignore[arg-type]
    y_hard = g.G @ hard.last_plan
    y_soft = g.G @ soft.last_plan
    assert np.max(y_hard) > 0.8
    assert np.max(y_soft) < 0.6 and np.max(y_soft) < np.max(y_hard)


def test_closed_loop_current_limits_and_tracking() -> None:
    """A down-step the unconstrained law answers with negative current: the QP never does."""
    model = paper_model()
    c = ConstrainedGpc(model, **PAPER, du_max=0.1)  # type: ignore[arg-type]
    g = Gpc(model, **PAPER)  # type: ignore[arg-type]
    dc = model.dc_gain
    n = 200
    ref = np.where(np.arange(n + 20) < 100, 0.6 * dc, 0.05 * dc)
    y = np.zeros(n)
    u = np.zeros(n)
    du_hist = np.zeros(6)
    u_prev = 0.0
    neg_requested = False
    for t in range(n):
        y[t] = model.simulate(np.concatenate([u[:t], [0.0]]))[t] if t else 0.0
        y_hist = np.array([y[max(t - i, 0)] for i in range(6)])
        w = ref[t + 4: t + 21]
        neg_requested |= u_prev + g.increment(y_hist, du_hist, w) < -1e-3
        d = c.increment(y_hist, du_hist, w, u_prev=u_prev)
        assert c.last_info is not None and c.last_info.fallback == Fallback.NONE
        u[t] = u_prev + d
        assert -1e-12 <= u[t] <= I_MAX + 1e-12 and abs(d) <= 0.1 + 1e-12
        du_hist = np.concatenate([[d], du_hist[:-1]])
        u_prev = u[t]
    assert neg_requested
    # the preview (w up to t + 20) starts the descent at t = 80
    assert abs(y[75] - 0.6 * dc) < 0.02 * dc and abs(y[-1] - 0.05 * dc) < 0.02 * dc


# ----------------------------------------------------------------------------- failure policy
def fresh(**kw: Any) -> ConstrainedGpc:
    return ConstrainedGpc(paper_model(), **PAPER, du_max=0.1, **kw)  # type: ignore[arg-type]


def test_nan_and_inf_inputs_fall_back_then_cold_start(rng: np.random.Generator) -> None:
    c = fresh()
    y, du = histories(rng, c)
    # no previous plan: NaN history → closed form NaN too → zero current
    d = c.increment(np.full(6, np.nan), du, 0.5, u_prev=0.3)
    assert c.last_info is not None
    assert c.last_info.fallback == Fallback.ZERO_CURRENT and d == -0.3
    assert "q not finite" in c.last_info.reason and c.last_info.status_val == 0
    # a good step (cold), then a bad one with a plan stored → shifted plan
    d_good = c.increment(y, du, 0.5, u_prev=0.3)
    assert c.last_info.fallback == Fallback.NONE and c.last_info.cold_start
    plan = c.last_plan
    assert plan is not None
    for bad_w in (np.inf, -np.inf, np.nan):
        d = c.increment(y, du, bad_w, u_prev=0.3 + d_good)
        assert c.last_info.fallback == Fallback.SHIFTED_PLAN
        assert np.isfinite(d) and -1e-12 <= 0.3 + d_good + d <= I_MAX + 1e-12
        assert abs(d) <= 0.1 + 1e-12
    assert d == pytest.approx(np.clip(plan[3], -0.1, 0.1))
    # the plan runs out after nu − 1 shifts → zero current
    for _ in range(4):
        d = c.increment(y, du, np.nan, u_prev=0.2)
    assert c.last_info.fallback == Fallback.ZERO_CURRENT and d == -0.2
    # recovery: cold start, same answer as a brand-new controller
    d_after = c.increment(y, du, 0.5, u_prev=0.3)
    assert c.last_info.cold_start and c.last_info.fallback == Fallback.NONE
    ref = fresh()
    assert d_after == pytest.approx(ref.increment(y, du, 0.5, u_prev=0.3), abs=1e-9)


def test_max_iter_falls_back_to_clipped_closed_form(rng: np.random.Generator) -> None:
    c = fresh(solver=OsqpSettings(max_iter=1, check_termination=1, polishing=False))
    g = Gpc(paper_model(), **PAPER)  # type: ignore[arg-type]
    y, du = histories(rng, c)
    for u_prev in (0.0, 0.4, 0.85):
        d = c.increment(y, du, 2.0, u_prev=u_prev)
        info = c.last_info
        assert info is not None and info.fallback == Fallback.CLIPPED_CLOSED_FORM
        assert "maximum iterations" in info.status and info.iterations == 1
        cf = g.increment(y, du, 2.0)
        expect = min(max(u_prev + np.clip(cf, -0.1, 0.1), 0.0), I_MAX) - u_prev
        assert d == pytest.approx(expect, abs=1e-15)
    assert c.last_info is not None and c.last_info.cold_start


def test_infeasible_qp_current_limit_wins() -> None:
    """u_prev above u_max with a slew limit: the QP is infeasible; the clip keeps the current."""
    c = fresh()
    d = c.increment(np.zeros(6), np.zeros(6), 0.0, u_prev=1.5)
    info = c.last_info
    assert info is not None and info.fallback == Fallback.CLIPPED_CLOSED_FORM
    assert "infeasible" in info.status
    assert 1.5 + d == pytest.approx(I_MAX)


def test_l_greater_than_u_is_caught_before_solving(rng: np.random.Generator) -> None:
    c = fresh()
    y, du = histories(rng, c)
    real = c.qp_vectors

    def swapped(*args: Any) -> Any:  # fault injection: bounds swapped in the QP data
        q, lo, hi = real(*args)
        return q, hi, lo

    c.qp_vectors = swapped
    d = c.increment(y, du, 0.5, u_prev=0.3)
    assert c.last_info is not None and c.last_info.reason == "l > u"
    assert c.last_info.fallback == Fallback.CLIPPED_CLOSED_FORM and 0 <= 0.3 + d <= I_MAX
    c.qp_vectors = real
    c.increment(y, du, 0.5, u_prev=0.3)
    assert c.last_info.cold_start and c.last_info.fallback == Fallback.NONE


def test_non_finite_model_falls_back_until_a_finite_one(rng: np.random.Generator) -> None:
    c = fresh()
    y, du = histories(rng, c)
    theta = paper_model().theta
    bad = theta.copy()
    bad[2] = np.nan
    c.update_model(bad)
    d = c.increment(y, du, 0.5, u_prev=0.3)
    assert c.last_info is not None and c.last_info.fallback == Fallback.ZERO_CURRENT
    assert d == -0.3
    c.update_model(theta)
    c.increment(y, du, 0.5, u_prev=0.3)
    assert c.last_info.fallback == Fallback.NONE and c.last_info.cold_start


@pytest.mark.parametrize("b", [[0.0, 0.0, 0.0, 0.0], [1e-12, 0.0, 0.0, 0.0], [-0.1, -0.05, 0, 0],
                               [1e6, 1e6, 0, 0]])
def test_degenerate_models_give_safe_commands(rng: np.random.Generator, b: list[float]) -> None:
    c = fresh()
    c.update_model(Carima(paper_model().a, b, delay=3, dt=0.1))
    for _ in range(5):
        y, du = histories(rng, c)
        u_prev = float(rng.uniform(0, I_MAX))
        d = c.increment(y, du, float(rng.uniform(0, 2)), u_prev=u_prev)
        assert np.isfinite(d) and -1e-12 <= u_prev + d <= I_MAX + 1e-12 and abs(d) <= 0.1 + 1e-12


def test_random_bad_input_sequences(rng: np.random.Generator) -> None:
    c = fresh()
    u_prev = 0.0
    bad = [np.nan, np.inf, -np.inf, 1e300, -1e300]
    for _ in range(150):
        y, du = histories(rng, c)
        w = rng.uniform(0, 2, size=17)
        k = rng.integers(0, 4)
        if k == 1:
            y[rng.integers(0, 6)] = bad[rng.integers(0, len(bad))]
        elif k == 2:
            w[rng.integers(0, 17)] = bad[rng.integers(0, len(bad))]
        elif k == 3:
            du[rng.integers(0, 6)] = bad[rng.integers(0, len(bad))]
        d = c.increment(y, du, w, u_prev=u_prev)
        u = u_prev + d
        assert np.isfinite(d)
        assert -1e-12 <= u <= I_MAX + 1e-12
        if c.last_info is not None and c.last_info.fallback != Fallback.ZERO_CURRENT:
            assert abs(d) <= 0.1 + 1e-12
        u_prev = u


# ----------------------------------------------------------------------------- validation
def test_invalid_settings_raise() -> None:
    m = paper_model()
    with pytest.raises(ValueError, match="u_max=0"):
        ConstrainedGpc(m, **PAPER, u_min=0.0, u_max=0.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"du_max=-0\.1"):
        ConstrainedGpc(m, **PAPER, du_max=-0.1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="u_min"):
        ConstrainedGpc(m, **PAPER, u_min=float("nan"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="nu=18"):
        ConstrainedGpc(m, n1=4, n2=20, nu=18, move_weight=0.25)
    with pytest.raises(TypeError, match="SoftOutputBand"):
        ConstrainedGpc(m, **PAPER, y_soft=(0, 1))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="OsqpSettings"):
        ConstrainedGpc(m, **PAPER, solver={"max_iter": 3})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="lower=2 > upper=1"):
        SoftOutputBand(lower=2.0, upper=1.0)
    with pytest.raises(ValueError, match="weight=0"):
        SoftOutputBand(upper=1.0, weight=0.0)
    with pytest.raises(ValueError, match="both infinite"):
        SoftOutputBand()
    with pytest.raises(ValueError, match="linear_weight=-1"):
        SoftOutputBand(upper=1.0, linear_weight=-1.0)
    with pytest.raises(ValueError, match="max_iter=0"):
        OsqpSettings(max_iter=0)
    with pytest.raises(ValueError, match="eps_abs=0"):
        OsqpSettings(eps_abs=0.0)
    with pytest.raises(ValueError, match="feasibility_tol=-1"):
        OsqpSettings(feasibility_tol=-1.0)
    with pytest.raises(TypeError, match="polishing"):
        OsqpSettings(polishing=1)  # type: ignore[arg-type]
    c = ConstrainedGpc(m, **PAPER)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="u_prev"):
        c.increment(np.zeros(6), np.zeros(6), 0.0, u_prev=float("nan"))
    with pytest.raises(ValueError, match="y_past has 5 values; at least 6"):
        c.increment(np.zeros(5), np.zeros(6), 0.0, u_prev=0.0)
    with pytest.raises(ValueError, match="w has 3 values"):
        c.increment(np.zeros(6), np.zeros(6), [1, 2, 3], u_prev=0.0)
    with pytest.raises(ValueError, match=r"\(na, nb, delay\)"):
        c.update_model(Carima([1.0, -0.5], [1.0], dt=0.1))
    with pytest.raises(ValueError, match="theta has 3 values"):
        c.update_model([1.0, 2.0, 3.0])


def test_qp_data_function_is_the_same_qp(rng: np.random.Generator) -> None:
    """The one-Function QP (for codegen) solved by a fresh OSQP gives the controller's plan."""
    import osqp

    c = ConstrainedGpc(paper_model(), **PAPER, du_max=0.05,  # type: ignore[arg-type]
                       y_soft=SoftOutputBand(upper=2.0, linear_weight=10.0))
    y, du = histories(rng, c)
    w = np.full(17, 1.5)
    c.increment(y, du, w, u_prev=0.2)
    Px, q, Ax, lo, hi = (np.array(v).ravel() for v in c.qp_data(c.theta, y, du, w, 0.2))
    Pm, Am = c.qp_matrices(c.theta)
    np.testing.assert_array_equal(Px, np.array(Pm).ravel())
    np.testing.assert_array_equal(Ax, np.array(Am).ravel())
    q2, lo2, hi2 = (np.array(v).ravel() for v in c.qp_vectors(c.theta, y, du, w, 0.2))
    np.testing.assert_array_equal(q, q2)
    np.testing.assert_array_equal(lo, lo2)
    np.testing.assert_array_equal(hi, hi2)
    P, A = c.qp_pattern()
    P.data, A.data = Px, Ax
    # P is 2(GᵀG + λI) in the Δu block
    g = Gpc(paper_model(), **PAPER)  # type: ignore[arg-type]
    np.testing.assert_allclose(P.toarray()[:7, :7], np.triu(2 * (g.G.T @ g.G + 0.25 * np.eye(7))),
                               atol=1e-12)
    solver = osqp.OSQP()
    solver.setup(P, q, A, lo, hi, verbose=False, eps_abs=1e-9, eps_rel=1e-9, max_iter=20000)
    res = solver.solve(raise_error=False)
    assert c.last_plan is not None
    np.testing.assert_allclose(res.x[:7], c.last_plan, atol=1e-4 * I_MAX)
