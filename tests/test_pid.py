"""Tests for smampc.pid: the discrete law, anti-windup, bumpless changes, guards, design."""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from smampc.model import Carima
from smampc.pid import Pid, PidSettings, design_pid, pid_transfer_function
from smampc.sim import Controller, LinearPlant, simulate_closed_loop, step_reference

DT = 0.1
pytestmark = pytest.mark.filterwarnings("ignore:stability_margins. Falling back:UserWarning")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261214)


@pytest.fixture(scope="module")
def fopdt() -> Carima:
    """K e^{-0.3 s}/(3 s + 1), K = 5 mm/A, zero-order hold at 0.1 s (3 samples extra delay)."""
    g = control.c2d(control.tf([5.0], [3.0, 1.0]), DT) * control.tf([1], [1, 0, 0, 0], DT)
    return Carima.from_tf(g)


@pytest.fixture(scope="module")
def second_order() -> Carima:
    """A second-order lag with two samples of extra delay (nb = 2)."""
    g = control.c2d(control.tf([4.0], np.convolve([2.0, 1.0], [0.5, 1.0])), DT)
    return Carima.from_tf(g * control.tf([1], [1, 0, 0], DT))


def wide(kp: float, ki: float, kd: float = 0.0, **kw: float) -> Pid:
    return Pid(kp, ki, kd, dt=DT, u_min=-1e6, u_max=1e6, **kw)


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.1}, "dt"),
        ({"dt": math.nan}, "dt"),
        ({"dt": math.inf}, "dt"),
        ({"kp": -1.0}, "kp"),
        ({"ki": math.nan}, "ki"),
        ({"kd": -0.1}, "kd"),
        ({"b": 1.5}, "b"),
        ({"c": -0.1}, "c"),
        ({"u_max": -1.0}, "u_max"),
        ({"tracking_gain": 100.0}, "tracking_gain"),
        ({"derivative_filter": -1.0}, "derivative_filter"),
        ({"derivative_filter": 0.1, "derivative_filter_n": 10.0}, "derivative_filter"),
        ({"kp": 0.0, "derivative_filter_n": 10.0}, "derivative_filter_n"),
    ],
)
def test_invalid_settings_raise_naming_the_parameter(kwargs: dict, name: str) -> None:
    args = {"kp": 1.0, "ki": 0.5, "kd": 0.1, "dt": DT, **kwargs}
    kp, ki, kd = args.pop("kp"), args.pop("ki"), args.pop("kd")
    with pytest.raises(ValueError, match=name):
        Pid(kp, ki, kd, **args)


def test_settings_dataclass_is_frozen_and_validated() -> None:
    s = PidSettings(1.0, 0.5, 0.0, dt=DT)
    with pytest.raises(AttributeError):
        s.kp = 2.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="u_max=0 is outside"):
        PidSettings(1.0, 0.5, 0.0, dt=DT, u_min=0.0, u_max=0.0)


def test_pid_is_a_controller() -> None:
    pid = Pid(1.0, 0.1, dt=DT)
    assert isinstance(pid, Controller)
    assert pid.horizon == 0


# ------------------------------------------------------------------ the linear law
def test_unsaturated_law_equals_transfer_function(rng: np.random.Generator) -> None:
    """b = c = 1, no saturation: u = C(q⁻¹) e, checked with scipy.signal.lfilter."""
    kp, ki, kd, tf = 0.7, 0.4, 0.2, 0.05
    pid = wide(kp, ki, kd, derivative_filter=tf, tracking_gain=0.0)
    r = rng.normal(size=200)
    y = rng.normal(size=200)
    u = np.array([pid.step(yk, np.array([rk])) for rk, yk in zip(r, y, strict=True)])
    e = r - y
    # independent: sum of the three parts, each its own filter
    p = kp * e
    i = signal.lfilter([0.0, ki * DT], [1.0, -1.0], e)
    d = signal.lfilter([kd, -kd], [tf + DT, -tf], e)
    d -= signal.lfilter([1.0], [tf + DT, -tf], np.r_[kd * e[0], np.zeros(e.size - 1)])
    np.testing.assert_allclose(u, p + i + d, rtol=1e-12, atol=1e-12)
    # and python-control's view of the same C(z)
    ctf = pid_transfer_function(kp, ki, kd, dt=DT, derivative_filter=tf)
    t = DT * np.arange(e.size)
    resp = control.forced_response(ctf, t, e).outputs
    # C(z) starts from rest with e(-1) = 0: the first-sample derivative kick is the difference
    kick = signal.lfilter([kd], [tf + DT, -tf], np.r_[e[0], np.zeros(e.size - 1)])
    np.testing.assert_allclose(resp, p + i + d + kick, rtol=1e-10, atol=1e-10)


def test_setpoint_weights(rng: np.random.Generator) -> None:
    kp, ki, kd, b, c = 0.9, 0.3, 0.1, 0.4, 0.0
    pid = wide(kp, ki, kd, b=b, c=c, derivative_filter=0.02, tracking_gain=0.0)
    r = np.repeat(rng.normal(size=20), 10)
    y = rng.normal(size=200) * 0.1
    u = np.array([pid.step(yk, np.array([rk])) for rk, yk in zip(r, y, strict=True)])
    ed = c * r - y
    d = signal.lfilter([kd, -kd], [0.02 + DT, -0.02], ed)
    d -= signal.lfilter([1.0], [0.02 + DT, -0.02], np.r_[kd * ed[0], np.zeros(ed.size - 1)])
    expected = kp * (b * r - y) + signal.lfilter([0.0, ki * DT], [1.0, -1.0], r - y) + d
    np.testing.assert_allclose(u, expected, rtol=1e-12, atol=1e-12)


def test_output_limits_always_hold(rng: np.random.Generator) -> None:
    pid = Pid(5.0, 3.0, 0.5, dt=DT, derivative_filter=0.05)
    for _ in range(500):
        u = pid.step(rng.normal(scale=3.0), np.array([rng.normal(scale=3.0)]))
        assert 0.0 <= u <= 0.85


# ------------------------------------------------------------------ Ki = 0
def test_ki_zero_is_pd_with_constant_bias(fopdt: Carima) -> None:
    pid = Pid(0.3, 0.0, 0.0, dt=DT)
    assert pid.settings.tracking_gain == 0.0
    res = simulate_closed_loop(pid, LinearPlant(fopdt), step_reference(1.0), duration=60.0)
    assert np.all(np.isfinite(res.command))
    assert pid.integral == 0.0  # frozen: nothing integrates, nothing divided by Ki
    # P-only loop: y_ss = K kp r / (1 + K kp) (hand-computed), no saturation at this level
    k = fopdt.dc_gain
    assert res.measured[-1] == pytest.approx(k * 0.3 / (1 + k * 0.3), rel=1e-6)


# ------------------------------------------------------------------ anti-windup
def _windup_run(fopdt: Carima, tracking_gain: float | None) -> tuple[np.ndarray, np.ndarray, Pid]:
    """Unreachable 6 mm for 30 s (needs 1.2 A > 0.85 A), then a reachable 2 mm."""
    from smampc.sim import staircase_reference

    pid = Pid(0.5, 0.4, dt=DT, tracking_gain=tracking_gain)
    plant = LinearPlant(fopdt)
    res = simulate_closed_loop(pid, plant, staircase_reference([6.0, 2.0], 30.0), duration=70.0)
    return res.time, res.measured, pid


def test_back_calculation_bounds_integrator_and_recovers_faster(fopdt: Carima) -> None:
    t, y_aw, pid_aw = _windup_run(fopdt, None)
    _, y_no, _ = _windup_run(fopdt, 0.0)
    # bounded: at steady saturation I = u_max + (Ki/Kt − Kp) e, |e| ≤ 6 mm
    kt = pid_aw.settings.tracking_gain
    assert kt > 0
    integral_bound = 0.85 + 6.0 * abs(0.4 / kt - 0.5)
    # re-run recording the integral state
    from smampc.sim import staircase_reference

    for kt_try, bound in ((None, integral_bound), (0.0, None)):
        pid = Pid(0.5, 0.4, dt=DT, tracking_gain=kt_try)
        res = simulate_closed_loop(
            pid, LinearPlant(fopdt), staircase_reference([6.0, 2.0], 30.0), duration=30.0
        )
        integral = res.diagnostics["i"]
        if bound is not None:
            assert np.max(integral) <= bound + 1e-9
        else:  # without back-calculation the integral keeps growing (≈ Ki e per second)
            assert integral[-1] > 5.0
    # recovery after the step down: time until |y − 2| < 0.1 mm stays true
    after = t >= 30.0

    def settle(y: np.ndarray) -> float:
        bad = np.nonzero(np.abs(y[after] - 2.0) >= 0.1)[0]
        return float(t[after][bad[-1] + 1] - 30.0) if bad.size else 0.0

    assert settle(y_aw) < 0.5 * settle(y_no)
    assert np.max(y_aw[after]) < np.max(y_no[after])


# ------------------------------------------------------------------ bumpless
def test_set_gains_keeps_output_continuous(rng: np.random.Generator) -> None:
    a, b = Pid(0.5, 0.3, 0.0, dt=DT), Pid(0.5, 0.3, 0.0, dt=DT)
    r = 0.2
    ys = rng.uniform(0.0, 0.2, size=30)
    for y in ys:
        assert a.step(y, np.array([r])) == b.step(y, np.array([r]))
    a.set_gains(kp=1.7, ki=0.1, b=0.5)
    # same (r, y) as the last sample: the output must not move (Kd = 0: no filter dynamics)
    u_a = a.step(ys[-1], np.array([r]))
    naive = Pid(1.7, 0.1, 0.0, dt=DT, b=0.5)
    naive.integral = b.integral
    u_b = b.step(ys[-1], np.array([r]))
    assert u_a == pytest.approx(u_b, abs=1e-12)
    assert abs(naive.step(ys[-1], np.array([r])) - u_b) > 1e-2  # without compensation: a bump


def test_set_gains_with_derivative_rescales_state() -> None:
    pid = Pid(0.5, 0.3, 0.2, dt=DT, derivative_filter=0.5, u_min=-10, u_max=10)
    for y in (0.0, 0.05, 0.15, 0.2):
        pid.step(y, np.array([1.0]))
    d_old, i_old, v_old = pid.derivative, pid.integral, pid.info["v"]
    p_old = pid.info["p"]
    pid.set_gains(kd=0.4)
    assert pid.derivative == pytest.approx(2.0 * d_old)
    # P + I + D at the last (r, y), with the integral update already made for the next step
    assert p_old + pid.integral + pid.derivative == pytest.approx(p_old + i_old + d_old, abs=1e-12)
    assert v_old == pytest.approx(p_old + (i_old - 0.3 * DT * 0.8) + d_old, abs=1e-12)
    with pytest.raises(ValueError, match="kp"):
        pid.set_gains(kp=-1.0)
    assert pid.settings.kd == 0.4  # the failed change left the controller untouched


def test_track_gives_bumpless_transfer(fopdt: Carima) -> None:
    pid = Pid(0.5, 0.4, 0.0, dt=DT)
    plant = LinearPlant(fopdt)
    plant.reset()
    u_other = 0.3  # another controller holds 0.3 A for 20 s; the PID only tracks
    y = plant.last.measured
    for _ in range(200):
        pid.step(y, np.array([1.0]))
        pid.track(u_other, instant=True)
        y = plant.step(u_other)
    u_first = pid.step(y, np.array([1.0]))
    # the first PID command continues from the applied one (only this sample's P change)
    assert abs(u_first - u_other) < 0.02
    # same (r, y) again after an instant track: exactly the applied command
    pid.track(0.42, instant=True)
    assert pid.step(y, np.array([1.0])) == pytest.approx(0.42, abs=1e-12)


def test_tracking_mode_is_back_calculation_with_applied_command() -> None:
    a, b = Pid(0.5, 0.4, 0.0, dt=DT), Pid(0.5, 0.4, 0.0, dt=DT)
    for y in (0.0, 0.1, 0.3):
        u = a.step(y, np.array([1.0]))
        b.step(y, np.array([1.0]))
    i_before = a.integral
    a.track(u)  # the command it returned: nothing changes
    assert a.integral == i_before
    a.track(0.1)
    kt = a.settings.tracking_gain
    assert a.integral == pytest.approx(i_before + kt * DT * (0.1 - u), abs=1e-15)
    assert a.u == 0.1
    # continuous tracking of a constant applied current converges: v → u_a + Ki e / Kt
    for _ in range(500):
        a.step(0.3, np.array([1.0]))
        a.track(0.1)
    assert a.info["v"] == pytest.approx(0.1 + 0.4 * 0.7 / kt, rel=1e-6)


# ------------------------------------------------------------------ non-finite inputs
def test_non_finite_measurement_holds_last_command(rng: np.random.Generator) -> None:
    a = Pid(0.8, 0.5, 0.1, dt=DT, derivative_filter=0.05)
    bad = [math.nan, math.inf, -math.inf, 1e308, -1e308]
    u_last = a.u
    for k in range(400):
        y = float(rng.normal(scale=0.5))
        r = np.array([1.0])
        if k % 7 == 3:
            yb = bad[k % len(bad)]
            u = a.step(yb, r)
            assert math.isfinite(u) and 0.0 <= u <= 0.85
            if not math.isfinite(yb):
                assert u == u_last
                assert a.info["held"] == 1.0
            continue
        u_last = a.step(y, r)
        assert math.isfinite(u_last) and 0.0 <= u_last <= 0.85
    # a non-finite reference is held as well, and so is an empty preview
    assert a.step(0.1, np.array([math.nan])) == a.u
    assert a.step(0.1, np.array([])) == a.u


def test_rejected_sample_leaves_state_identical() -> None:
    a = Pid(0.8, 0.5, 0.1, dt=DT, derivative_filter=0.05)
    b = Pid(0.8, 0.5, 0.1, dt=DT, derivative_filter=0.05)
    seq_a = [0.1, 0.3, math.nan, 0.25, -math.inf, 0.2]
    seq_b = [0.1, 0.3, 0.25, 0.2]
    ua = [a.step(y, np.array([0.5])) for y in seq_a]
    ub = [b.step(y, np.array([0.5])) for y in seq_b]
    assert [u for u, y in zip(ua, seq_a, strict=True) if math.isfinite(y)] == ub


# ------------------------------------------------------------------ closed loop
def test_zero_steady_state_error_on_linear_plant(second_order: Carima) -> None:
    design = design_pid(second_order, method="simc", derivative=True)
    # the law on a linear plant: without the SMA wire's protection (a linear plant is no wire)
    res = simulate_closed_loop(design.pid(protection=None), LinearPlant(second_order),
                               step_reference(1.5),
                               duration=80.0)
    assert np.max(res.current) <= 0.85
    assert abs(res.measured[-1] - 1.5) < 1e-6


# ------------------------------------------------------------------ design
def _independent_loop(design: object, model: Carima) -> object:
    """L(z) built with python-control arithmetic from the gains (not from smampc.pid)."""
    z = control.tf([1, 0], [1], DT)
    kp, ki, kd, tf = design.kp, design.ki, design.kd, design.derivative_filter  # type: ignore[attr-defined]
    c = kp + ki * DT / (z - 1)
    if kd > 0:
        c = c + kd * (z - 1) / ((tf + DT) * z - tf)
    return c * model.to_tf()


@pytest.mark.parametrize("target", [1.4, 1.6])
@pytest.mark.parametrize("derivative", [False, True])
def test_design_ms_meets_and_uses_its_target(
    fopdt: Carima, second_order: Carima, target: float, derivative: bool
) -> None:
    for model in (fopdt, second_order):
        d = design_pid(model, method="ms", ms_target=target, derivative=derivative)
        loop = _independent_loop(d, model)
        gm, pm, sm, _, wgc, _ = control.stability_margins(loop)
        assert 1.0 / sm <= target * (1 + 1e-4)
        assert 1.0 / sm >= target * (1 - 2e-3)  # the constraint is active (Ki maximised)
        assert d.ms == pytest.approx(1.0 / sm, rel=1e-9)
        assert d.phase_margin_deg == pytest.approx(pm, rel=1e-9)
        assert d.gain_margin == pytest.approx(gm, rel=1e-9)
        assert d.crossover_rad_s == pytest.approx(wgc, rel=1e-9)
        # dense-grid sensitivity, independent of stability_margins
        s = control.feedback(1, loop)
        w = np.linspace(1e-3, math.pi / DT, 20000)
        assert np.max(np.abs(control.frequency_response(s, w).complex)) <= target * (1 + 1e-4)
        assert np.all(np.abs(control.feedback(loop, 1).poles()) < 1.0)
        # a 2 % larger integral gain at the same Kp violates the target
        bigger = _independent_loop(dataclasses.replace(d, ki=1.02 * d.ki), model)
        _, _, sm2, *_ = control.stability_margins(bigger)
        assert 1.0 / sm2 > target


def test_design_simc_rule(fopdt: Carima) -> None:
    d = design_pid(fopdt, method="simc")
    assert d.reduction["gain"] == pytest.approx(5.0, rel=1e-9)
    assert d.reduction["tau1"] == pytest.approx(3.0, rel=1e-4)
    assert d.reduction["theta"] == pytest.approx(0.3, abs=1e-4)
    theta = 0.3 + DT / 2  # + half a sample for the hold
    assert d.kp == pytest.approx(3.0 / (5.0 * 2 * theta), rel=1e-3)
    assert d.ki == pytest.approx(d.kp / min(3.0, 8 * theta), rel=1e-3)
    gm, pm, sm, *_ = control.stability_margins(_independent_loop(d, fopdt))
    assert d.ms == pytest.approx(1.0 / sm, rel=1e-9)
    # SIMC with τc = θ is known for Ms ≈ 1.6–1.7 and GM ≈ 3 on FOPDT plants
    assert 1.4 < d.ms < 1.8 and 2.5 < gm < 3.5 and pm > 45
    slower = design_pid(fopdt, method="simc", tau_c=3 * theta)
    assert slower.kp < d.kp and slower.ms < d.ms


def test_design_factory_and_errors(fopdt: Carima) -> None:
    d = design_pid(fopdt, method="ms")
    pid = d.pid(u_max=0.5)
    assert pid.settings.u_max == 0.5 and pid.settings.kp == d.kp
    with pytest.raises(ValueError, match="method"):
        design_pid(fopdt, method="zn")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dc_gain"):
        design_pid(Carima([1.0, -0.9], [-0.1], dt=DT))
    with pytest.raises(ValueError, match="pole"):
        design_pid(Carima([1.0, -1.1], [-0.1], dt=DT))
    with pytest.raises(ValueError, match="ms_target"):
        design_pid(fopdt, method="ms", ms_target=0.9)


_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(min_value=-10.0, max_value=10.0),
)


@settings(max_examples=200, deadline=None)
@given(
    gains=st.tuples(*(st.floats(min_value=0.0, max_value=1e6) for _ in range(3))),
    tf=st.floats(min_value=0.0, max_value=10.0),
    ys=st.lists(_values, min_size=1, max_size=40),
    rs=st.lists(_values, min_size=1, max_size=40),
    tracked=st.lists(_values, min_size=0, max_size=40),
)
def test_any_input_gives_finite_command_within_limits(
    gains: tuple[float, float, float], tf: float, ys: list, rs: list, tracked: list
) -> None:
    pid = Pid(*gains, dt=DT, derivative_filter=tf)
    for k, y in enumerate(ys):
        u = pid.step(y, np.array([rs[k % len(rs)]]))
        assert math.isfinite(u) and 0.0 <= u <= 0.85
        if tracked:
            pid.track(tracked[k % len(tracked)], instant=k % 2 == 0)
            assert math.isfinite(pid.u) and 0.0 <= pid.u <= 0.85
