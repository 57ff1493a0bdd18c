"""Tests for smampc.metrics: against control.step_info and hand-computed values."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from smampc.metrics import METRIC_KEYS, compute_metrics, step_segment_metrics
from smampc.model import Carima
from smampc.pid import Pid
from smampc.sim import (
    LinearPlant,
    SimResult,
    pulse_reference,
    simulate_closed_loop,
    sine_reference,
    step_reference,
)

DT = 0.1


def synthetic(
    reference: list[float],
    measured: list[float],
    current: list[float],
    *,
    dt: float = 1.0,
    power: list[float] | None = None,
    temperature: list[float] | None = None,
    window: tuple[float, float] | None = None,
    i_max: float = 1.0,
) -> SimResult:
    n = len(reference)
    nan = np.full(n, np.nan)
    meta: dict[str, object] = {"dt": dt, "i_max": i_max}
    if window is not None:
        meta["metric_window"] = list(window)
    return SimResult(
        time=dt * np.arange(n),
        reference=np.array(reference, float),
        measured=np.array(measured, float),
        position=np.array(measured, float),
        command=np.array(current, float),
        current=np.array(current, float),
        temperature=nan if temperature is None else np.array(temperature, float),
        martensite=nan,
        power=nan if power is None else np.array(power, float),
        metadata=meta,
    )


@pytest.fixture(scope="module")
def model() -> Carima:
    g = control.c2d(control.tf([4.0], np.convolve([2.0, 1.0], [0.5, 1.0])), DT)
    return Carima.from_tf(g * control.tf([1], [1, 0, 0], DT))


def test_hand_computed_values() -> None:
    #            t = 0    1    2    3    4    5    6    7    8    9
    ref = [0.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]
    y = [0.0, 0.0, 1.0, 2.5, 2.2, 1.9, 2.02, 1.99, 2.0, 2.01]
    cur = [0.0, 1.0, 1.0, 0.5, 0.2, 0.3, 0.4, 0.4, 0.4, 0.4]
    res = synthetic(
        ref,
        y,
        cur,
        power=[2 * c * c for c in cur],
        temperature=[25, 40, 60, 70, 65] * 2,
        window=(1.0, math.inf),
    )
    m = compute_metrics(res)
    assert list(m) == list(METRIC_KEYS)
    e = np.array([2.0, 1.0, -0.5, -0.2, 0.1, -0.02, 0.01, 0.0, -0.01])
    assert m["rmse_mm"] == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-12)
    assert m["max_abs_error_mm"] == 2.0
    assert m["iae_mm_s"] == pytest.approx(np.sum(np.abs(e)), rel=1e-12)
    # from y0 = 0 at t = 1 to 2: peak 2.5 → 25 %
    assert m["overshoot_pct"] == pytest.approx(25.0, rel=1e-12)
    # band 0.04 mm: last outside is t = 5 (1.9) → settled at t = 6, i.e. 5 s after the step
    assert m["settling_time_s"] == 5.0
    # last 10 % of 9 samples → the last sample: e = -0.01
    assert m["steady_state_error_mm"] == pytest.approx(-0.01, abs=1e-12)
    assert m["energy_J"] == pytest.approx(2 * sum(c * c for c in cur[1:]), rel=1e-12)
    assert m["peak_temperature_C"] == 70.0
    assert m["max_current_A"] == 1.0 and m["min_current_A"] == 0.2
    assert m["time_at_limit_s"] == 2.0
    # energy from a passed resistance instead of the power log
    m_r = compute_metrics(res, resistance=2.0)
    assert m_r["energy_J"] == pytest.approx(m["energy_J"], rel=1e-12)


def test_window_and_whole_run() -> None:
    res = synthetic([1.0] * 5, [0.0, 0.5, 1.0, 1.0, 1.0], [0.1, 0.2, 0.3, 0.4, 1.0])
    m = compute_metrics(res)  # no stored window: the whole run
    assert m["iae_mm_s"] == pytest.approx(1.5)
    m2 = compute_metrics(res, window=(2.0, 3.0))
    assert m2["rmse_mm"] == 0.0 and m2["max_current_A"] == 0.4
    assert math.isnan(m2["overshoot_pct"])  # Δ = 0: no step in this window
    with pytest.raises(ValueError, match="window"):
        compute_metrics(res, window=(10.0, 20.0))
    with pytest.raises(ValueError, match="window"):
        compute_metrics(res, window=(3.0, 1.0))
    with pytest.raises(ValueError, match="signal"):
        compute_metrics(res, signal="true")  # type: ignore[arg-type]
    assert math.isnan(m["energy_J"]) and math.isnan(m["peak_temperature_C"])


@pytest.mark.parametrize(("y0", "final", "kp", "ki"), [(0.0, 2.0, 0.6, 0.6), (1.0, 0.3, 0.4, 0.3)])
def test_step_metrics_match_control_step_info(
    model: Carima, y0: float, final: float, kp: float, ki: float
) -> None:
    plant = LinearPlant(model, u0=y0 / model.dc_gain, y0=y0, i_min=-10, i_max=10)
    pid = Pid(kp, ki, dt=DT, u_min=-10, u_max=10)
    pid.reset(u0=y0 / model.dc_gain)  # both at the rest point (y0, u0) before the step
    ts = 3.0
    res = simulate_closed_loop(
        pid, plant, step_reference(final, time=ts, initial=y0), duration=60.0, reset=False
    )
    m = compute_metrics(res)
    sel = res.time >= ts - 1e-9
    info = control.step_info(res.measured[sel] - y0, res.time[sel] - ts, final_output=final - y0)
    assert info["Overshoot"] > 1.0  # a case where overshoot is non-trivial
    assert m["overshoot_pct"] == pytest.approx(info["Overshoot"], rel=1e-9)
    assert m["settling_time_s"] == pytest.approx(info["SettlingTime"], abs=DT)
    assert abs(m["steady_state_error_mm"]) < 1e-4
    # a pulse: step metrics on its on-phase
    pid.reset(u0=y0 / model.dc_gain)
    plant.reset()
    res_p = simulate_closed_loop(
        pid, plant, pulse_reference(final - y0, start=ts, width=40.0, base=y0), duration=60.0,
        reset=False,
    )
    mp = compute_metrics(res_p)
    assert mp["overshoot_pct"] == pytest.approx(info["Overshoot"], rel=1e-9)


def test_sine_window_after_first_period(model: Carima) -> None:
    res = simulate_closed_loop(
        Pid(0.6, 0.6, dt=DT), LinearPlant(model), sine_reference(20.0, 1.0, 2.0), duration=60.0
    )
    m = compute_metrics(res)
    sel = res.time >= 20.0 - 1e-9
    e = res.reference[sel] - res.measured[sel]
    assert m["rmse_mm"] == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-12)
    assert m["iae_mm_s"] == pytest.approx(np.sum(np.abs(e)) * DT, rel=1e-12)
    assert m["energy_J"] == pytest.approx(np.sum(res.current[sel] ** 2) * 2.2 * DT, rel=1e-12)
    for key in ("overshoot_pct", "settling_time_s", "steady_state_error_mm"):
        assert math.isnan(m[key])
    whole = compute_metrics(res, window=(0.0, math.inf))
    assert whole["rmse_mm"] > m["rmse_mm"]  # the start-up transient is excluded by default


def test_step_segment_metrics_edge_cases() -> None:
    t = np.arange(5.0)
    assert math.isnan(step_segment_metrics(t[:2], np.zeros(2), 1.0)["overshoot_pct"])
    # never settles: last sample outside the band
    out = step_segment_metrics(t, np.array([0.0, 0.5, 0.8, 0.9, 0.5]), 1.0)
    assert math.isnan(out["settling_time_s"]) and out["overshoot_pct"] == 0.0
    # downward step: overshoot below the final value
    out = step_segment_metrics(t, np.array([2.0, 1.0, 0.8, 1.0, 1.0]), 1.0)
    assert out["overshoot_pct"] == pytest.approx(20.0) and out["settling_time_s"] == 3.0


def test_overshoot_is_relative_to_the_reference_step_for_preview_controllers() -> None:
    """A controller with preview starts moving before the step: overshoot and settling use
    the reference step r_f − r_0, not r_f − y(step time)."""
    t = np.arange(0.0, 10.0, 0.1)
    # the output is already at 3.8 of a 2.5 → 4.0 step when the step comes, peaks at 4.3
    y = 4.0 + 0.3 * np.exp(-t) * np.cos(2.0 * t) - 0.5 * np.exp(-3.0 * t)
    got = step_segment_metrics(t, y, 4.0, r_initial=2.5)
    peak_beyond = float(np.max(y - 4.0))
    assert got["overshoot_pct"] == pytest.approx(100.0 * peak_beyond / 1.5, rel=1e-12)
    # the y0-based convention would divide by r_f − y0 = 0.5 + … and report a far larger value
    old = step_segment_metrics(t, y, 4.0)
    assert old["overshoot_pct"] > 2.5 * got["overshoot_pct"]
    outside = np.nonzero(np.abs(y - 4.0) >= 0.02 * 1.5)[0]
    assert got["settling_time_s"] == pytest.approx(t[outside[-1] + 1], abs=1e-12)


def test_step_segment_ends_the_preview_horizon_before_the_next_change() -> None:
    """A predictive controller leaves a pulse's level ``controller_horizon`` samples before the
    falling edge: that part is not steady state. r = 1 for 40 samples then 0; y reaches 1 at
    sample 10 and leaves it at sample 30 (10 samples early)."""
    r = [1.0] * 40 + [0.0] * 20
    y = [min(1.0, k / 10) for k in range(30)] + [1.0 - (k + 1) / 10 for k in range(10)] + [0.0] * 20
    res = synthetic(r, y, [0.5] * 60, window=(0.0, 59.0))
    plain = compute_metrics(res)
    assert plain["steady_state_error_mm"] > 0.5  # the early exit counted as "steady"
    assert math.isnan(plain["settling_time_s"])
    res.metadata["controller_horizon"] = 10
    trimmed = compute_metrics(res)
    assert trimmed["steady_state_error_mm"] == 0.0
    assert trimmed["settling_time_s"] == pytest.approx(10.0)
    assert trimmed["rmse_mm"] == plain["rmse_mm"]  # the tracking metrics use the whole window
