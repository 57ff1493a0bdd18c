"""Tests of smampc.adaptive: the adaptive GPC sample graph against a numpy re-composition."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpc, AdaptiveGpcSettings, build_step_function, model_check
from smampc.adaptive.graph import schur_cohn_reflections
from smampc.gpc import Gpc
from smampc.identification import BiermanRLS
from smampc.model import Carima

PLANT = Carima([1.0, -1.2, 0.35], [0.3, 0.15], delay=1, dt=0.1)  # DC gain 3 mm/A
SETTINGS = AdaptiveGpcSettings(
    na=2, nb=2, delay=1, n1=2, n2=12, nu=4, move_weight=0.5, forgetting=0.99, p0=5.0,
    dc_gain_min=0.2, dc_gain_max=50.0, u_max=2.0,
    cooling=None,  # the fixed thermal model the numpy recomposition below re-implements
)


def _run_linear(
    ctrl: AdaptiveGpc,
    plant: Carima,
    ref: np.ndarray,
    rng: np.random.Generator,
    *,
    noise: float = 0.002,
    gain_change_at: int | None = None,
    disturbance: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop of ``ctrl`` with the difference equation of ``plant`` (measured y)."""
    n = ref.size - ctrl.horizon - 1
    a, b, nk = plant.a, plant.b, plant.nk
    y = np.zeros(n + 1)
    u = np.zeros(n + 1)
    ym = np.zeros(n + 1)
    for t in range(n):
        gain = 2.0 if (gain_change_at is not None and t >= gain_change_at) else 1.0
        # y(t) = −Σ a_i y(t−i) + Σ b_j u(t−nk−j)
        acc = -sum(a[i] * y[t - i] for i in range(1, a.size) if t - i >= 0)
        acc += gain * sum(b[j] * u[t - nk - j] for j in range(b.size) if t - nk - j >= 0)
        y[t] = acc
        # measured output: plant output + an output step disturbance half-way + noise
        ym[t] = y[t] + disturbance * (t > n // 2) + noise * rng.normal()
        u[t] = ctrl.step(ym[t], ref[t : t + ctrl.horizon + 1])
    return ym[:n], u[:n]


def _reference(n: int) -> np.ndarray:
    t = np.arange(n)
    return 1.5 + 0.6 * np.sign(np.sin(2 * np.pi * t / 80.0)) + 0.2 * np.sin(2 * np.pi * t / 23.0)


def test_graph_equals_numpy_recomposition(rng: np.random.Generator) -> None:
    """The CasADi sample graph ≡ BiermanRLS (numpy) + gating + model check + Gpc + clamp."""
    s = SETTINGS
    ctrl = AdaptiveGpc(Carima([1.0, -0.9, 0.0], [0.2, 0.1], delay=1, dt=0.1), s)
    ref = _reference(400 + s.n2 + 1)
    ym, u_graph = _run_linear(ctrl, PLANT, ref, rng)
    log = ctrl.diagnostics()

    assert s.nets is not None
    rls = BiermanRLS(s.n_params, forgetting=s.forgetting, p0=s.p0,
                     theta0=ctrl.initial_model.theta, safety=s.nets)
    theta_law = ctrl.initial_model.theta.copy()
    y_hist = np.zeros(s.na + 1)
    du_hist = np.zeros(s.nb + s.delay)
    u_prev = 0.0
    clean = 0
    th = s.thermal
    assert th is not None
    t_est, tripped = th.t_trip, True  # the worst-case start (smampc.safety.start_temperature)
    worst_u = 0.0
    worst_theta = 0.0
    for t in range(ym.size):
        y = ym[t]
        if t == 0:
            y_hist[:] = y
        clean += 1
        if clean >= s.na + 2:
            phi = np.concatenate([-(y_hist[:-1] - y_hist[1:]), du_hist[s.delay : s.delay + s.nb]])
            rls.update(phi, y - y_hist[0])
        cand = Carima.from_theta(rls.theta, s.na, s.nb, delay=s.delay, dt=s.dt)
        if model_check(cand, s)[0]:
            theta_law = rls.theta.copy()
        law = Gpc(Carima.from_theta(theta_law, s.na, s.nb, delay=s.delay, dt=s.dt),
                  n1=s.n1, n2=s.n2, nu=s.nu, move_weight=s.move_weight)
        du = law.increment(np.concatenate([[y], y_hist[: s.na]]), du_hist,
                           ref[t + s.n1 : t + s.n2 + 1])
        u = min(max(u_prev + du, s.u_min), s.u_max)
        # thermal protection with smampc.safety.ThermalModel's own methods
        t_est = th.step(t_est, u_prev, s.dt)
        tripped = t_est >= th.t_trip or (tripped and t_est > th.t_reenable)
        cap = 0.0 if tripped else min(s.u_max * th.derate_factor(t_est),
                                      th.max_current(t_est, s.thermal_hold))
        u = min(u, cap)
        du_hist = np.concatenate([[u - u_prev], du_hist[:-1]])
        y_hist = np.concatenate([[y], y_hist[:-1]])
        u_prev = u
        worst_u = max(worst_u, abs(u - u_graph[t]))
        worst_theta = max(worst_theta, float(np.max(np.abs(rls.theta - log["theta"][t]))))
    assert worst_u <= 1e-9 * s.u_max
    assert worst_theta <= 1e-9
    # the 2 A drive of this test heats the (0.85 A-rated) wire model: the cap was active
    assert np.min(log["thermal_cap"]) < s.u_max
    # the loop really adapted and really hit the limits somewhere
    assert np.max(np.abs(log["theta"][-1] - ctrl.initial_model.theta)) > 0.05


def test_tracks_after_gain_change(rng: np.random.Generator) -> None:
    """The adaptive loop re-identifies a plant whose gain doubles mid-run and keeps tracking."""
    s = SETTINGS
    ctrl = AdaptiveGpc(Carima([1.0, -0.9, 0.0], [0.2, 0.1], delay=1, dt=0.1), s)
    n = 1600
    ref = _reference(n + s.n2 + 1)
    ym, u = _run_linear(ctrl, PLANT, ref, rng, gain_change_at=800)
    err_late = ym[1300:1580] - ref[1300:1580]
    err_early = ym[500:780] - ref[500:780]
    dc_final = ctrl.model.dc_gain
    assert dc_final == pytest.approx(2.0 * PLANT.dc_gain, rel=0.15)
    assert np.sqrt(np.mean(err_late**2)) < 1.5 * np.sqrt(np.mean(err_early**2)) + 0.01
    assert np.all(np.isfinite(u)) and u.min() >= 0.0 and u.max() <= s.u_max


def test_zero_steady_state_error_with_disturbance(rng: np.random.Generator) -> None:
    # the noise-free linear plant holds y exactly constant while the wire model's estimate
    # settles at ≈ 91 °C for the 0.4 A it needs: the energy rule (a position unchanged while
    # the estimate rose 25 K to above 90 °C) would take it for a stuck sensor
    from smampc.safety import PlausibilityLimits

    s = dataclasses.replace(SETTINGS, plausibility=PlausibilityLimits(energy_rise=math.inf))
    ctrl = AdaptiveGpc(PLANT, s)
    n = 600
    ref = np.full(n + s.n2 + 1, 1.2)
    ym, _ = _run_linear(ctrl, PLANT, ref, rng, noise=0.0, disturbance=0.4)
    assert abs(np.mean(ym[-50:]) - 1.2) < 1e-6


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e9, -50.0])
def test_bad_measurements_hold_then_latch(bad: float) -> None:
    s = SETTINGS
    ctrl = AdaptiveGpc(PLANT, s)
    # a small tracking error keeps u off the in-graph thermal cap (a held command is
    # min(u_prev, cap), and the cap moves with the temperature estimate every sample)
    w = np.full(s.horizon + 1, 0.55)
    for _ in range(30):
        u_good = ctrl.step(0.5, w)
    assert ctrl.info["thermal_cap"] > u_good
    theta_before = ctrl.theta
    u1 = ctrl.step(bad, w)
    assert u1 == u_good  # held
    assert np.array_equal(ctrl.theta, theta_before)
    assert ctrl.info["measurement_ok"] == 0.0
    u2 = ctrl.step(bad, w)
    assert u2 == u_good and not ctrl.fault
    u3 = ctrl.step(bad, w)  # third consecutive rejection latches, current 0 at once
    assert ctrl.fault and u3 == 0.0
    assert ctrl.step(0.5, w) == 0.0  # still latched with a good sample
    ctrl.rearm()
    assert not ctrl.fault
    assert 0.0 <= ctrl.step(0.5, w) <= s.u_max


def test_garbage_preview_gives_safe_command() -> None:
    ctrl = AdaptiveGpc(PLANT, SETTINGS)
    w = np.full(SETTINGS.horizon + 1, np.nan)
    for y in (0.1, 0.2, 0.3):
        u = ctrl.step(y, w)
        assert math.isfinite(u) and 0.0 <= u <= SETTINGS.u_max
    with pytest.raises(ValueError, match="w_future has 3 values"):
        ctrl.step(0.1, [1.0, 1.0, 1.0])


def test_schur_cohn_matches_roots(rng: np.random.Generator) -> None:
    for _ in range(300):
        n = int(rng.integers(1, 7))
        roots = rng.uniform(0.2, 1.3, n) * np.exp(1j * rng.uniform(0, np.pi, n))
        half = n // 2
        roots = np.concatenate([roots[:half], roots[:half].conj(), roots[2 * half :].real])
        a = np.real(np.poly(roots))
        radius = float(np.max(np.abs(np.roots(a))))
        if abs(radius - 1.0) < 1e-6:
            continue
        kmax = max(abs(k) for k in schur_cohn_reflections(list(a[1:])))
        assert (kmax < 1.0) == (radius < 1.0)


def test_qp_equals_closed_form_when_unconstrained(rng: np.random.Generator) -> None:
    s_closed = SETTINGS
    s_qp = AdaptiveGpcSettings(**{**SETTINGS.__dict__, "law": "qp"})
    c1 = AdaptiveGpc(PLANT, s_closed)
    c2 = AdaptiveGpc(PLANT, s_qp)
    w = 1.0 + 0.1 * np.sin(np.arange(400) / 15.0)
    y = 0.0
    worst = 0.0
    for t in range(300):
        u1 = c1.step(y, w[t : t + s_closed.horizon + 1])
        u2 = c2.step(y, w[t : t + s_closed.horizon + 1])
        worst = max(worst, abs(u1 - u2))
        y = 0.5 + 0.01 * math.sin(t / 7.0)  # the same (open-loop) data for both
    assert worst <= 1e-4 * s_closed.u_max
    assert c2.info["qp_fallback"] == 0.0


def test_step_function_and_manifest() -> None:
    step, manifest = build_step_function()
    nx = sum(sl["size"] for sl in manifest["x"])
    assert step.size1_in(0) == nx == len(manifest["x0"])
    assert manifest["NW"] == AdaptiveGpcSettings().n2 + 1
    with pytest.raises(ValueError, match="constrained"):
        build_step_function(constrained=True)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"forgetting": 1.5}, "forgetting=1.5"),
        ({"u_max": -1.0}, "u_max=-1"),
        ({"nu": 40}, "nu=40"),
        ({"latch_after": 0}, "latch_after=0"),
        ({"law": "magic"}, "law='magic'"),
        ({"gain_sign": 0}, "gain_sign=0"),
        ({"du_max": 0.0}, "du_max=0"),
        ({"max_reflection": 1.0}, "max_reflection=1"),
        ({"u_min": -0.85}, "u_min=-0.85"),  # the drive can only heat
        ({"p0": 1e308}, "p0=1e"),  # p0·n must stay representable
        ({"n2": 150}, r"n2=150 is outside the allowed range \[4, 100\]"),
    ],
)
def test_invalid_settings(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        AdaptiveGpcSettings(**kwargs)


def test_initial_model_must_pass_check() -> None:
    unstable = Carima([1.0, -1.5, 0.0], [0.1, 0.1], delay=1, dt=0.1)
    with pytest.raises(ValueError, match="model check"):
        AdaptiveGpc(unstable, SETTINGS)
    with pytest.raises(ValueError, match="na, nb, delay"):
        AdaptiveGpc(Carima([1.0, -0.9], [0.1], dt=0.1), SETTINGS)


def test_in_graph_thermal_protection_on_the_wire() -> None:
    """Maximum demand (a reference beyond the stroke) for 10 simulated minutes: the graph's
    thermal cap keeps the simulated wire below the trip, the drive's own guard never trips."""
    from smampc.plant import SmaActuator
    from smampc.sim import simulate_closed_loop, step_reference

    s = AdaptiveGpcSettings()
    model = Carima([1.0, -0.98, 0.0, 0.0, 0.0, 0.0], [0.2, 0.0, 0.0, 0.0], delay=3, dt=0.1)
    ctrl = AdaptiveGpc(model, s)
    wire = SmaActuator(seed=3)
    res = simulate_closed_loop(ctrl, wire, step_reference(8.0), duration=600.0)
    assert s.thermal is not None
    assert np.nanmax(res.temperature) < s.thermal.t_trip
    assert wire.guard_trips == 0
    assert np.max(res.command) <= s.u_max  # (the plant logs the mean current, rounded)
    # the cap really acted: the command sat below the drive's limit for most of the run
    cap = res.diagnostics["thermal_cap"]
    assert np.mean(cap[100:] < s.u_max) > 0.5


def test_carried_trace_follows_the_factors() -> None:
    """The state's tr P (rank-one update, O(n)) stays the trace of U D Uᵀ to 1e-10 relative
    over a closed loop, and never above the trace bound's ceiling."""
    from smampc.identification import ud_update_function, unpack_u

    s = SETTINGS
    ctrl = AdaptiveGpc(PLANT, s)
    lay = ctrl.layout
    assert s.nets is not None and s.nets.trace_bound is not None
    rng = np.random.default_rng(5)
    ref = 1.0 + 0.5 * np.sign(np.sin(np.arange(600) / 15.0))
    _run_linear(ctrl, PLANT, np.r_[ref, np.full(s.n2 + 1, ref[-1])], rng, noise=0.002)
    n = s.n_params
    U = unpack_u(ctrl.x[lay["U"]], n)
    trace = float(np.trace(U @ np.diag(ctrl.x[lay["D"]]) @ U.T))
    carried = float(ctrl.x[lay["tr_P"]][0])
    assert abs(carried - trace) <= 1e-10 * trace, (carried, trace)
    assert carried <= s.nets.trace_bound.t_max * (1 + 1e-12)
    with pytest.raises(ValueError, match="with_trace"):
        ud_update_function(n, forgetting=0.99, with_trace=True)


def _graph_next_state(ctrl: AdaptiveGpc, x: np.ndarray, y: float, w: np.ndarray) -> np.ndarray:
    """The step graph's next state from ``x`` (what ``ctrl.step`` must equal)."""
    out = ctrl.graph.step(x, y, w[: ctrl.graph.n_w], ctrl.settings.limits)
    return np.asarray(out[1]).ravel()


def test_covariance_reset_by_hand_resyncs_the_carried_trace() -> None:
    """Writing U and D between steps (a covariance reset) leaves tr_P stale; the next step
    re-derives it, so the trace bound acts on the true trace — without the re-derivation the
    carried value stays off for good."""
    from smampc.adaptive.graph import factor_trace, sync_trace

    s = SETTINGS
    ctrl = AdaptiveGpc(PLANT, s)
    lay, n = ctrl.layout, s.n_params
    assert ctrl.graph.trace_carried
    rng = np.random.default_rng(11)
    ref = 1.0 + 0.5 * np.sign(np.sin(np.arange(300) / 15.0))
    ref = np.r_[ref, np.full(s.n2 + 1, ref[-1])]
    _run_linear(ctrl, PLANT, ref, rng, noise=0.002)
    p_reset = 2.5
    ctrl.x[lay["U"]] = 0.0  # in place: P = p_reset · I
    ctrl.x[lay["D"]] = p_reset
    stale = ctrl.x.copy()
    assert abs(float(stale[lay["tr_P"]][0]) - n * p_reset) > 1.0  # it is stale
    w = ref[:ctrl.horizon + 1]
    # the counterfactual: the graph on the stale state keeps a wrong trace over held samples
    # (an applied update re-derives it from the factors; a rejected sample carries it)
    x_raw = _graph_next_state(ctrl, stale, math.nan, w)
    raw_err = abs(float(x_raw[lay["tr_P"]][0]) - factor_trace(x_raw, lay, n))
    assert raw_err > 1e-3 * factor_trace(x_raw, lay, n)
    ctrl.step(1.0, w)
    carried = float(ctrl.x[lay["tr_P"]][0])
    assert abs(carried - factor_trace(ctrl.x, lay, n)) <= 1e-10 * carried
    # the step ran on exactly the re-derived state
    synced = stale.copy()
    assert sync_trace(synced, lay, n)
    assert synced[lay["tr_P"]][0] == n * p_reset  # U = 0: the sum is exact
    x_ref = _graph_next_state(ctrl, synced, 1.0, w)
    np.testing.assert_array_equal(ctrl.x, x_ref)


def test_edits_that_keep_the_trace_true_keep_the_bits() -> None:
    """An edit that leaves U and D alone (here u_prev) does not touch tr_P: the step equals
    the graph's on the edited state to the bit."""
    s = SETTINGS
    ctrl = AdaptiveGpc(PLANT, s)
    lay = ctrl.layout
    rng = np.random.default_rng(12)
    ref = np.r_[np.full(200, 1.2), np.full(s.n2 + 1, 1.2)]
    _run_linear(ctrl, PLANT, ref, rng, noise=0.002)
    ctrl.x[lay["u_prev"]] = 0.3
    edited = ctrl.x.copy()
    w = ref[: ctrl.horizon + 1]
    ctrl.step(1.1, w)
    x_ref = _graph_next_state(ctrl, edited, 1.1, w)
    np.testing.assert_array_equal(ctrl.x, x_ref)


def test_nets_must_agree_with_the_model_check() -> None:
    """A projection that disagrees with the settings' model check (order, sign, box) would
    freeze the law on the start-up model without a word: it is refused."""
    from smampc.identification import SafetyNets

    with pytest.raises(ValueError, match=r"nets\.projection\.na=5 must equal na=3"):
        AdaptiveGpcSettings(na=3, nets=SafetyNets.sma_default(5, covariance="trace"))
    with pytest.raises(ValueError, match=r"nets\.projection\.sign=1 must equal gain_sign=-1"):
        AdaptiveGpcSettings(gain_sign=-1, nets=SafetyNets.sma_default(5, covariance="trace"))
    with pytest.raises(ValueError, match="DC-gain box"):
        AdaptiveGpcSettings(
            nets=SafetyNets.sma_default(5, dc_gain_min=0.1, dc_gain_max=1e3, covariance="trace")
        )
    AdaptiveGpcSettings(  # inside the box: accepted
        nets=SafetyNets.sma_default(5, dc_gain_min=1.0, dc_gain_max=100.0, covariance="trace")
    )


def test_fault_cuts_to_zero_even_above_u_min() -> None:
    """With a bias u_min > 0 a latched sensor fault still cuts the current to 0 A."""
    s = AdaptiveGpcSettings(
        na=2, nb=2, delay=1, n1=2, n2=12, nu=4, move_weight=0.5, forgetting=0.99, p0=5.0,
        dc_gain_min=0.2, dc_gain_max=50.0, u_min=0.2, u_max=2.0,
    )
    ctrl = AdaptiveGpc(PLANT, s)
    assert s.thermal is not None
    ctrl.reset(temperature=s.thermal.t_amb)  # a known cold wire (the default start is hot)
    w = np.full(ctrl.horizon + 1, 1.0)
    # (a live sensor: a constant reading while the estimate heats by 25 K would latch the
    # energy-in plausibility rule)
    u = [ctrl.step(0.5 + 0.01 * (k % 2), w) for k in range(30)]
    assert min(u) >= 0.2 and not ctrl.fault
    u_bad = [ctrl.step(math.nan, w) for _ in range(s.latch_after + 2)]
    assert ctrl.fault
    assert u_bad[-1] == 0.0
    assert ctrl.step(0.5, w) == 0.0  # latched until re-armed
    ctrl.rearm()
    assert ctrl.step(0.5, w) >= 0.2


def test_written_state_must_be_finite_and_rearm_keeps_the_bits() -> None:
    """A non-finite state written by hand is refused at the next step (C's smampc_set_x
    returns SMAMPC_E_CONFIG); re-arming writes x without touching U, D, tr_P, so the step
    equals the graph on the re-armed state to the bit (no trace re-derivation)."""
    s = SETTINGS
    ctrl = AdaptiveGpc(PLANT, s)
    lay = ctrl.layout
    w = np.full(ctrl.horizon + 1, 1.0)
    for _ in range(40):
        ctrl.step(0.5, w)
    for _ in range(s.latch_after + 1):
        ctrl.step(math.inf, w)
    assert ctrl.fault
    ctrl.rearm()
    rearmed = ctrl.x.copy()
    ctrl.step(0.6, w)
    x_ref = _graph_next_state(ctrl, rearmed, 0.6, w)
    np.testing.assert_array_equal(ctrl.x, x_ref)
    ctrl.x[lay["t_est"]] = math.nan
    with pytest.raises(ValueError, match=r"not finite in \['t_est'\]"):
        ctrl.step(0.6, w)


def test_gain_sign_as_float_and_osqp_type() -> None:
    assert AdaptiveGpcSettings(gain_sign=-1.0).gain_sign == -1
    with pytest.raises(ValueError, match="gain_sign=True"):
        AdaptiveGpcSettings(gain_sign=True)
    with pytest.raises(TypeError, match="osqp='x' must be an OsqpSettings"):
        AdaptiveGpcSettings(osqp="x")  # type: ignore[arg-type]


def test_non_numeric_slew_limit_is_named() -> None:
    with pytest.raises(TypeError, match=r"du_max='x' must be a real number"):
        AdaptiveGpcSettings(du_max="x")  # type: ignore[arg-type]
    assert AdaptiveGpcSettings(du_max=math.inf).du_max == math.inf


def test_efra_nets_bound_p0() -> None:
    from smampc.identification import SafetyNets

    s = AdaptiveGpcSettings()
    nets = SafetyNets.sma_default(5, dc_gain_min=s.dc_gain_min, dc_gain_max=s.dc_gain_max,
                                  covariance="efra")
    with pytest.raises(ValueError, match=r"p0=10000\.0 must be < 520\.4"):
        AdaptiveGpcSettings(p0=1e4, nets=nets)
    assert AdaptiveGpcSettings(p0=10.0, nets=nets).p0 == 10.0


def test_increment_stage_adds_the_increment_and_holds_otherwise() -> None:
    """u(t) = u(t−1) + Δu(t) (the paper's minus is an erratum); hold on a rejected sample or
    a non-finite increment."""
    import casadi as ca

    from smampc.adaptive.graph import increment_command

    du, up, valid = ca.SX.sym("du"), ca.SX.sym("up"), ca.SX.sym("valid")
    f = ca.Function("inc", [du, up, valid], [increment_command(du, up, valid)])
    assert float(f(0.125, 0.5, 1.0)) == 0.625
    assert float(f(-0.25, 0.5, 1.0)) == 0.25
    assert float(f(0.125, 0.5, 0.0)) == 0.5
    assert float(f(math.nan, 0.5, 1.0)) == 0.5
    assert float(f(math.inf, 0.5, 1.0)) == 0.5


def test_regressor_stage_is_eq15_as_the_identifier_builds_it() -> None:
    """The graph's regressor (eq. 15) equals ArxIdentifier's on the same data."""
    import casadi as ca

    from smampc.adaptive.graph import regressor
    from smampc.identification import ArxIdentifier

    s = AdaptiveGpcSettings()
    rng = np.random.default_rng(3)
    n = 40
    u = rng.uniform(0.0, 0.8, n)
    y = np.cumsum(rng.normal(0.0, 0.05, n)) + 3.0
    ident = ArxIdentifier(s.na, s.nb, delay=s.delay, dt=s.dt)
    for k in range(n):
        ident.update(u[k], y[k])
    # the state's histories after sample n−1: y(t−1) … y(t−na−1), Δu(t−1) … Δu(t−d−nb)
    y_hist = y[::-1][: s.na + 1]
    du = np.diff(u)[::-1]
    du_hist = du[: s.nb + s.delay]
    yh, dh = ca.SX.sym("yh", s.na + 1), ca.SX.sym("dh", s.nb + s.delay)
    f = ca.Function("phi", [yh, dh], [regressor(s, yh, dh)])
    phi = np.asarray(f(y_hist, du_hist), dtype=float).ravel()
    np.testing.assert_array_equal(phi, ident.regressor())
