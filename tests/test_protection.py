"""The shared protection rules on the simulated wire: restart, plausibility, elapsed time, PID.

Every closed loop runs the simulated wire with the plant's own overheat guard moved out of the
way (``t_cutoff = 400 °C``), so the wire temperature shows what the controller's protection
does. The controllers never read the plant's parameters or state.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpc, AdaptiveGpcSettings, default_start_model
from smampc.pid import design_pid
from smampc.plant import SmaActuator, SmaParameters
from smampc.safety import (
    RECORD_SIZE,
    Reason,
    Rule,
    Supervisor,
    SupervisorSettings,
    ThermalModel,
    decode_temperature_record,
    encode_temperature_record,
    start_temperature,
    wrap,
)

TRIP = 120.0
CUTOFF_OFF = 400.0
Q = 10.0 / 1024  # one ADC code (mm)


def _plant(**kw: Any) -> SmaActuator:
    return SmaActuator(SmaParameters(t_cutoff=CUTOFF_OFF, **kw), seed=3)


def _gpc(cooling: Any = None) -> AdaptiveGpc:
    """The adaptive GPC with the fixed nominal thermal model (``cooling=None``): the rules'
    mechanics these tests check are that model's (tests/test_cooling_learning.py runs the
    learned default through the same faults)."""
    s = AdaptiveGpcSettings(cooling=cooling)
    return AdaptiveGpc(default_start_model(s), s)


def _loop(ctrl: Any, plant: SmaActuator, n: int, r: float | Callable[[float], float], *,
          sensor: Callable[[float, float], float] | None = None, period: float = 0.1,
          dt_arg: bool = False, t0: float = 0.0) -> tuple[float, float]:
    """Run n samples; returns (peak wire °C, time of the first latched fault or nan)."""
    horizon = int(getattr(ctrl, "horizon", 0))
    y = plant.last.measured
    peak, latch = plant.last.temperature, math.nan
    for k in range(n):
        t = t0 + k * period
        rv = r(t) if callable(r) else r
        ym = sensor(t, y) if sensor is not None else y
        w = np.full(horizon + 1, rv)
        u = ctrl.step(ym, w, dt=period) if dt_arg else ctrl.step(ym, w)
        assert math.isfinite(u) and 0.0 <= u <= 0.85
        if math.isnan(latch) and _fault(ctrl):
            latch = t
        y = plant.step(u, dt=period)
        peak = max(peak, plant.last.temperature)
    return peak, latch


def _fault(ctrl: Any) -> bool:
    if hasattr(ctrl, "supervisor"):
        return bool(ctrl.supervisor.fault_latched)
    if getattr(ctrl, "protection", None) is not None:
        return bool(ctrl.protection.fault)
    return bool(ctrl.fault)


# ====================================================================== the rules
def test_exp_neg_from_basic_operations_is_accurate() -> None:
    from smampc.safety.protection import exp_neg

    xs = np.concatenate([np.linspace(0.0, 40.0, 20001), [1e-300, 1e-9, 0.0175, 0.0614]])
    rel = max(abs(exp_neg(float(x)) / math.exp(-float(x)) - 1.0) for x in xs)
    assert rel <= 1e-13
    assert exp_neg(math.nan) == 1.0 and exp_neg(-3.0) == 1.0  # clipped to x ≥ 0
    assert 0.0 < exp_neg(1e9) <= math.exp(-40.0) * (1 + 1e-12)


def test_thermal_rule_is_the_graphs_to_the_bit() -> None:
    """Written once: the graph's estimate after one sample is the float rule's, bit for bit."""
    from smampc.safety.protection import thermal_advance

    c = _gpc()
    th = c.settings.thermal
    rng = np.random.default_rng(5)
    for _ in range(20):
        t0, u0, dt = float(rng.uniform(25, 130)), float(rng.uniform(0, 0.85)), float(
            rng.uniform(0.01, 0.35))
        c.reset(temperature=t0)
        c.x[c.layout["u_prev"]] = u0
        c.step(2.0, np.full(21, 2.0), dt=dt)
        assert c.info["temperature_estimate"] == thermal_advance(th, t0, u0, dt)


# ====================================================================== item: restart
def test_reset_and_init_start_at_the_worst_case() -> None:
    c = _gpc()
    th = c.settings.thermal
    assert c.temperature_estimate == th.t_trip
    us = [c.step(0.0, np.full(21, 2.5)) for _ in range(30)]
    n_zero = next(k for k, u in enumerate(us) if u > 0.0)
    t_cool = th.tau * math.log((th.t_trip - th.t_amb) / (th.t_reenable - th.t_amb))
    assert abs(n_zero * 0.1 - t_cool) <= 0.15  # zero current for the cool-down
    # a measured temperature, or a command history, starts elsewhere
    c.reset(temperature=30.0)
    assert c.temperature_estimate == 30.0 and c.step(0.0, np.full(21, 2.5)) > 0.0
    c.reset(history=(0.4, math.inf))
    assert c.temperature_estimate == pytest.approx(th.steady_state(0.4), abs=1e-12)
    assert c.u_prev == 0.4


@pytest.mark.parametrize("learned", [False, True])
@pytest.mark.parametrize("h_scale", [1.0, 0.8])
def test_hot_restart_after_a_minute_at_maximum_demand_stays_below_the_trip(
        h_scale: float, learned: bool) -> None:
    """The review's case: restarting right after a minute at maximum demand took the wire to
    148.7 °C (nominal cooling) and 165 °C (20 % less cooling) when the estimate restarted at
    25 °C (fixed nominal model and the learned default)."""
    plant = _plant(h_scale=h_scale)
    c = AdaptiveGpc(default_start_model(AdaptiveGpcSettings()), AdaptiveGpcSettings()) \
        if learned else _gpc()
    _loop(c, plant, 600, 7.0)
    c.reset()  # the restart: nothing known
    peak, _ = _loop(c, plant, 300, 7.0)
    assert peak < TRIP


def test_persisted_temperature_record() -> None:
    rec = encode_temperature_record(104.25, 1000.0)
    assert len(rec) == RECORD_SIZE and rec[:4] == b"SMAT"
    assert decode_temperature_record(rec, 1003.0, max_age=60.0) == (104.25, 3.0)
    assert decode_temperature_record(rec, 1061.0, max_age=60.0) is None  # too old
    assert decode_temperature_record(rec, 999.0, max_age=60.0) is None  # from the future
    for i in range(RECORD_SIZE):  # any corrupted byte is caught by the CRC
        bad = bytearray(rec)
        bad[i] ^= 0x10
        assert decode_temperature_record(bytes(bad), 1003.0, max_age=60.0) is None
    assert decode_temperature_record(rec[:-1], 1003.0, max_age=60.0) is None
    # the restart cools the saved temperature over its age, at zero current
    c = _gpc()
    th = c.settings.thermal
    temp, age = decode_temperature_record(rec, 1003.0, max_age=60.0) or (0.0, 0.0)
    c.reset(temperature=temp, age=age)
    expect = th.t_amb + (104.25 - th.t_amb) * math.exp(-3.0 / th.tau)
    assert c.temperature_estimate == pytest.approx(expect, rel=1e-13)
    assert decode_temperature_record(c.temperature_record(5.0), 5.0, 1.0) == (
        c.temperature_estimate, 0.0)
    with pytest.raises(ValueError, match="temperature"):
        encode_temperature_record(math.nan, 0.0)
    assert start_temperature(th) == th.t_trip


# ====================================================================== item: plausibility
FAULTS: dict[str, Callable[[float, float], float]] = {
    "zero": lambda t, y: 0.0 if t >= 10.0 else y,
    "flicker01": lambda t, y: (Q * (round(t / 0.1) % 2)) if t >= 10.0 else y,
}


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_zero_and_flicker_latch_in_the_graph_at_half_cooling(fault: str) -> None:
    """Bare GPC held 0.476 A on an exact 0 mm (150.6 °C at half cooling); a 0/1-code flicker
    escaped every layer (150.9 °C). Now a plausibility rule latches within 5 s."""
    plant = _plant(h_scale=0.5)
    c = _gpc()
    c.reset(history=(0.3, math.inf))
    peak, latch = _loop(c, plant, 600, 2.5, sensor=FAULTS[fault])
    assert latch - 10.0 <= 5.0
    assert c.fault and c.u_prev == 0.0
    assert c.info["protection_rule"] in (Rule.HOT_AT_BOTTOM, Rule.ENERGY)
    assert peak < TRIP + 5.0


def test_stuck_sensor_while_the_command_changes_latches() -> None:
    """Stuck at 2.5 mm while a sine reference moves the command: the energy-in rule.

    It latches after the fault, not before (it used to latch at 0.7 s, on the healthy wire
    still at the bottom of its stroke: the energy rule now leaves the bottom to the
    hot-at-bottom rule), measured 11.8 s after the fault, peak 100.5 °C."""
    plant = _plant(h_scale=0.5)
    c = _gpc()
    c.reset(history=(0.3, math.inf))
    peak, latch = _loop(c, plant, 600, lambda t: 2.5 + 2.0 * math.sin(2 * math.pi * t / 20.0),
                        sensor=lambda t, y: 2.5 if t >= 10.0 else y)
    assert 10.0 <= latch <= 10.0 + 15.0
    assert c.info["protection_rule"] in (Rule.ENERGY, Rule.NO_VARIANCE)
    assert peak < TRIP


def test_supervisor_latches_a_flicker_with_a_plausibility_reason() -> None:
    """The Supervisor runs the same rules: a 0/1-code flicker latches within 5 s."""
    plant = _plant(h_scale=0.5)
    inner = _gpc()
    sup = Supervisor(SupervisorSettings(cooling=None))
    sv = wrap(inner, sup, dt=0.1)
    sv.reset()
    inner.reset(history=(0.3, math.inf))
    sup.reset(t=-0.1, history=(0.3, math.inf))
    inner.x[inner.layout["hot_time"]] = 0.0
    # the inner controller's own rules would latch too; switch them off to see the Supervisor's
    inner.graph = AdaptiveGpc(default_start_model(inner.settings), AdaptiveGpcSettings(
        plausibility=_no_rules(), cooling=None)).graph
    _, latch = _loop(sv, plant, 600, 2.5, sensor=FAULTS["flicker01"])
    assert latch - 10.0 <= 5.0
    assert sup.fault_reason in (Reason.HOT_AT_BOTTOM, Reason.ENERGY)


def _no_rules() -> Any:
    from smampc.safety import PlausibilityLimits

    return PlausibilityLimits(hot_time=1e9, frozen_time=0.0, energy_rise=math.inf)


# ====================================================================== item: elapsed time
def test_overrun_and_broken_clock_latch_a_fault() -> None:
    for bad in (0.5, math.nan, 0.0, -0.1, math.inf):
        c = _gpc()
        c.reset(temperature=30.0)
        assert c.step(1.0, np.full(21, 2.5), dt=0.1) > 0.0
        assert c.step(1.0, np.full(21, 2.5), dt=bad) == 0.0
        assert c.fault and c.info["protection_rule"] == Rule.OVERRUN
    c = _gpc()
    c.reset(temperature=30.0)
    assert c.step(1.0, np.full(21, 2.5), dt=0.35) > 0.0 and not c.fault  # the bound itself


def test_slow_loop_at_035s_stays_below_the_trip() -> None:
    """A 0.35 s loop at maximum demand drove the wire to 171.7–196 °C: the estimate counted
    samples, not seconds."""
    plant = _plant()
    c = _gpc()
    c.reset(history=(0.3, math.inf))
    peak, latch = _loop(c, plant, 350, 7.0, period=0.35, dt_arg=True)
    assert peak < TRIP and math.isnan(latch)


def test_slew_limit_scales_with_the_elapsed_time() -> None:
    s = AdaptiveGpcSettings(du_max=0.01)
    c = AdaptiveGpc(default_start_model(s), s)
    c.reset(temperature=30.0)
    u1 = c.step(0.0, np.full(21, 4.0), dt=0.1)
    u2 = c.step(0.0, np.full(21, 4.0), dt=0.3)
    assert u1 == pytest.approx(0.01) and u2 - u1 == pytest.approx(0.03)


# ====================================================================== item: PID
def _rig_pid() -> Any:
    s = AdaptiveGpcSettings()
    design = design_pid(default_start_model(s), method="ms", ms_target=1.5)
    pid = design.pid(u_min=0.0, u_max=0.85)
    return pid


def test_pid_latches_on_nan_instead_of_holding() -> None:
    pid = _rig_pid()
    pid.reset(0.3)
    for _ in range(5):
        assert pid.step(2.0, np.array([2.5])) > 0.0
    us = [pid.step(math.nan, np.array([2.5])) for _ in range(3)]
    assert pid.protection.fault and us[-1] == 0.0
    assert pid.step(2.0, np.array([2.5])) == 0.0  # latched until re-armed
    pid.protection.rearm()
    assert pid.step(2.0, np.array([2.5])) > 0.0


@pytest.mark.parametrize("case", ["stuck0", "signflip", "ref7mm"])
def test_pid_under_faults_stays_below_the_trip(case: str) -> None:
    """The bare PID drove the wire to 205–224 °C under these faults."""
    plant = _plant()
    pid = _rig_pid()
    pid.reset(0.35)
    sensor = {"stuck0": lambda t, y: 0.0 if t >= 10 else y,
              "signflip": lambda t, y: -y if t >= 10 else y}.get(case)
    r = (lambda t: 7.0 if t >= 10 else 2.5) if case == "ref7mm" else 2.5
    peak, _ = _loop(pid, plant, 600, r, sensor=sensor)
    assert peak < TRIP


def test_thermal_model_shares_the_rule() -> None:
    th = ThermalModel.sma_default()
    from smampc.safety.protection import thermal_advance, thermal_cap

    assert th.step(80.0, 0.5, 0.1) == thermal_advance(th, 80.0, 0.5, 0.1)
    assert th.current_cap(112.0, 0.85, 0.35) == thermal_cap(th, 112.0, 0.85, 0.35)
