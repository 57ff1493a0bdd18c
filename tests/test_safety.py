"""Unit tests of smampc.safety: the supervisor on its own, against simple independent oracles."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from smampc.safety import (
    CommandLimits,
    EventKind,
    FallbackSettings,
    Mode,
    Reason,
    SensorLimits,
    Supervisor,
    SupervisorSettings,
    ThermalModel,
    WatchdogSettings,
    wrap,
)

DT = 0.1
#: a wire known to be at the default model's ambient (a measured start: the default start is
#: the worst case, the trip temperature)
COLD = 25.0


def make(**sections: object) -> Supervisor:
    return Supervisor(SupervisorSettings(**sections))  # type: ignore[arg-type]


#: the fixed nominal thermal model (the cooling learner off): the thermal mechanics these
#: tests check are that model's (tests/test_cooling_learning.py covers the learned default)
NOMINAL = SupervisorSettings(cooling=None)


def make_nominal(**sections: object) -> Supervisor:
    return Supervisor(SupervisorSettings(cooling=None, **sections))  # type: ignore[arg-type]


def kinds(sup: Supervisor) -> list[EventKind]:
    return [e.kind for e in sup.events]


# ===================================================================== settings validation
@pytest.mark.parametrize(
    ("factory", "name", "value", "interval"),
    [
        (lambda v: SensorLimits(y_max=v), "y_max", -1.0, "(-0.5, inf]"),
        (lambda v: SensorLimits(rail_low=v), "rail_low", 0.0, "[-inf, -0.5]"),
        (lambda v: SensorLimits(rail_high=v), "rail_high", 5.0, "[7, inf]"),
        (lambda v: SensorLimits(max_rate=v), "max_rate", 0.0, "(0, inf]"),
        (lambda v: SensorLimits(stuck_epsilon=v), "stuck_epsilon", -1e-3, "[0, inf]"),
        (lambda v: SensorLimits(disconnect_limit=v), "disconnect_limit", 4, "[1, 3]"),
        (lambda v: SensorLimits(reject_limit=v), "reject_limit", 0, "[1, inf]"),
        (lambda v: CommandLimits(u_max=v), "u_max", -0.1, "(0, 5]"),
        (lambda v: CommandLimits(u_min=v), "u_min", 0.85, "[0, 0.85)"),
        (lambda v: CommandLimits(slew=v), "slew", 0.0, "(0, inf]"),
        (lambda v: WatchdogSettings(max_age=v), "max_age", 0.0, "(0, inf]"),
        (lambda v: FallbackSettings(recovery_samples=v), "recovery_samples", 0, "[1, inf]"),
        (lambda v: SupervisorSettings(max_events=v), "max_events", 0, "[1, inf]"),
        (
            lambda v: dataclasses.replace(ThermalModel.sma_default(), t_reenable=v),
            "t_reenable",
            130.0,
            "(25, 120)",
        ),
        (
            lambda v: dataclasses.replace(ThermalModel.sma_default(), t_derate=v),
            "t_derate",
            20.0,
            "(25, 120)",
        ),
        (
            lambda v: dataclasses.replace(ThermalModel.sma_default(), t_trip=v),
            "t_trip",
            20.0,
            "(25, inf]",
        ),
        (
            lambda v: dataclasses.replace(ThermalModel.sma_default(), conductance=v),
            "conductance",
            -1.0,
            "(0, inf]",
        ),
        (
            lambda v: ThermalModel.from_wire(v, 0.12, 6450, 837, 60, 2.2, 25, 120),
            "diameter",
            0.0,
            "(0, inf]",
        ),
    ],
)
def test_invalid_settings_name_parameter_value_and_range(factory, name, value, interval):
    with pytest.raises(ValueError) as info:
        factory(value)
    msg = str(info.value)
    assert msg.startswith(f"{name}=")
    assert f"{value:g}" in msg
    assert interval in msg


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_settings_are_rejected(bad):
    with pytest.raises(ValueError, match="slew"):
        CommandLimits(slew=bad)
    with pytest.raises(ValueError, match="max_rate"):
        SensorLimits(max_rate=bad)


def test_wrong_types_raise_type_error():
    with pytest.raises(TypeError, match="stuck_samples"):
        SensorLimits(stuck_samples=2.5)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="thermal"):
        SupervisorSettings(thermal=CommandLimits())  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="settings"):
        Supervisor(CommandLimits())  # type: ignore[arg-type]


def test_settings_are_frozen():
    s = SupervisorSettings.sma_default()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.command.u_max = 2.0  # type: ignore[misc]


# ======================================================================== thermal model
def test_from_wire_formulas_and_default_time_constant():
    d, length, rho, c, h, r = 0.254e-3, 0.12, 6450.0, 837.0, 60.0, 2.2
    th = ThermalModel.from_wire(d, length, rho, c, h, r, 25.0, 120.0)
    assert th.heat_capacity == pytest.approx(rho * math.pi * d**2 / 4 * c, rel=1e-15)
    assert th.conductance == pytest.approx(h * math.pi * d, rel=1e-15)
    assert th.resistance == pytest.approx(r / length, rel=1e-15)
    # τ = ρ c d / (4 h) (sma-plant.md): 5.7 s for the 0.010" wire at h = 60
    assert th.tau == pytest.approx(rho * c * d / (4 * h), rel=1e-12)
    assert 5.4 * 0.75 < th.tau < 5.4 * 1.25
    assert (th.t_derate, th.t_reenable) == (110.0, 100.0)


def test_default_model_is_conservative_about_the_steady_state():
    th = ThermalModel.sma_default()
    # 0.85 A forever: sma-plant.md quotes ≈ 230 °C for the wire; the model must say more
    assert th.steady_state(0.85) > 230.0
    # martensite resistance: ρ_M L0 / A0
    assert th.resistance == pytest.approx(1.0e-6 / (math.pi * 0.254e-3**2 / 4), rel=1e-12)


def test_from_parameters_reads_plant_like_attributes():
    params = SimpleNamespace(
        diameter=0.254e-3,
        length=0.12,
        density=6450.0,
        specific_heat=837.0,
        resistivity_austenite=0.89e-6,
        resistivity_martensite=1.00e-6,
        t_amb=40.0,
        h_scale=0.5,
        t_cutoff=110.0,
        i_max=0.6,
    )
    th = ThermalModel.from_parameters(params)
    ref = ThermalModel.sma_default()
    assert th.resistance == pytest.approx(ref.resistance, rel=1e-12)  # the larger resistivity
    assert th.conductance == pytest.approx(0.5 * ref.conductance, rel=1e-12)
    assert (th.t_amb, th.t_trip, th.t_derate, th.t_reenable) == (40.0, 110.0, 100.0, 90.0)
    s = SupervisorSettings.from_parameters(params, watchdog=WatchdogSettings(max_age=1.0))
    assert s.command.u_max == 0.6
    assert s.watchdog.max_age == 1.0
    with pytest.raises(AttributeError, match="diameter"):
        ThermalModel.from_parameters(SimpleNamespace(length=0.1))


def test_from_parameters_accepts_the_real_plant_parameters():
    plant = pytest.importorskip("smampc.plant")
    th = ThermalModel.from_parameters(plant.SmaParameters())
    ref = ThermalModel.sma_default()
    for f in ("heat_capacity", "conductance", "resistance", "t_amb", "t_trip"):
        assert getattr(th, f) == pytest.approx(getattr(ref, f), rel=1e-12)


def test_step_is_the_exact_solution_of_the_heat_balance():
    th = ThermalModel.sma_default()
    rng = np.random.default_rng(1)
    for _ in range(20):
        temp0 = float(rng.uniform(20.0, 150.0))
        cur = float(rng.uniform(0.0, 0.85))
        dt = float(rng.uniform(1e-3, 20.0))

        def rhs(_t, y, cur=cur):
            # C' dT/dt = I² R' − G' (T − T_amb), integrated numerically (independent oracle)
            return [
                (cur**2 * th.resistance - th.conductance * (y[0] - th.t_amb)) / th.heat_capacity
            ]

        sol = solve_ivp(rhs, (0.0, dt), [temp0], rtol=1e-12, atol=1e-12, method="DOP853")
        assert th.step(temp0, cur, dt) == pytest.approx(sol.y[0, -1], rel=1e-9, abs=1e-9)
        # composition: two half steps equal one full step (exact discretisation)
        half = th.step(th.step(temp0, cur, dt / 2), cur, dt / 2)
        assert half == pytest.approx(th.step(temp0, cur, dt), rel=1e-13)


def test_max_current_reaches_the_trip_exactly_after_the_hold():
    th = ThermalModel.sma_default()
    for temp in (25.0, 60.0, 100.0, 119.0):
        for dt in (0.05, 0.35, 3.0):
            i = th.max_current(temp, dt)
            assert th.step(temp, i, dt) == pytest.approx(th.t_trip, abs=1e-9)
    assert th.max_current(130.0, 0.35) == 0.0
    assert th.derate_factor(100.0) == 1.0
    assert th.derate_factor(115.0) == pytest.approx(0.5)
    assert th.derate_factor(125.0) == 0.0


# ======================================================================= supervisor: thermal
def test_estimate_matches_closed_form_for_constant_current():
    sup = Supervisor(NOMINAL)
    th = sup.settings.thermal
    sup.reset(t=-DT, temperature=COLD)
    current = 0.3  # steady state ≈ 62 °C: below the derating band, so the command is constant
    t0 = 0.0
    for k in range(300):
        t = k * DT
        u = sup.condition(current, t)
        assert u == current
        expect = th.steady_state(current) + (th.t_amb - th.steady_state(current)) * math.exp(
            -(t - t0) / th.tau
        )
        assert sup.temperature == pytest.approx(expect, rel=1e-12)
    assert sup.counters.derated == 0


@pytest.mark.parametrize("dt", [0.01, 0.1, 0.35])
def test_holding_u_max_with_fresh_commands_never_exceeds_the_trip(dt):
    sup = Supervisor(NOMINAL)
    th = sup.settings.thermal
    sup.reset(t=-dt, temperature=COLD)
    temps = []
    for k in range(int(600 / dt)):
        sup.condition(0.85, k * dt)
        temps.append(sup.temperature)
    temps_a = np.array(temps)
    assert temps_a.max() <= th.t_trip + 1e-9
    assert temps_a.max() > th.t_derate  # the demand did push it into the band
    assert sup.counters.trips == 0


@pytest.mark.parametrize("dt", [0.5, 1.0, 3.0])
def test_holding_u_max_longer_than_max_age_exceeds_trip_by_at_most_one_sample_rise(dt):
    sup = Supervisor()
    th = sup.settings.thermal
    sup.reset(t=-dt, temperature=COLD)
    prev = sup.temperature
    exceeded = 0
    for k in range(int(1200 / dt)):
        u = sup.condition(0.85, k * dt)
        temp = sup.temperature
        if temp > th.t_trip:
            assert u == 0.0
            if temp > prev:  # rose above the trip: from at most the trip, within one sample
                exceeded += 1
                assert prev <= th.t_trip
            else:  # above the trip only while cooling down with zero current
                assert sup.counters.trips == exceeded
        prev = temp
    assert sup.counters.trips == exceeded >= 1


def test_trip_enforces_cool_down_until_reenable():
    sup = Supervisor(NOMINAL)
    th = sup.settings.thermal
    sup.reset(temperature=125.0)  # the first call sets the time base: no cooling before it
    off = []
    for k in range(100):
        u = sup.condition(0.85, k * DT)
        off.append(u == 0.0)
        if not sup.tripped:
            break
    # zero current while the estimate cools from 125 to 100 °C: t = τ ln((125−Ta)/(100−Ta))
    t_cool = th.tau * math.log((125.0 - th.t_amb) / (th.t_reenable - th.t_amb))
    n_zero = sum(off[:-1])
    assert all(off[:-1])
    assert (n_zero - 1) * DT < t_cool <= (n_zero + 1) * DT
    assert sup.temperature <= th.t_reenable
    assert kinds(sup)[:2] == [EventKind.THERMAL_TRIP, EventKind.DERATING]
    assert EventKind.THERMAL_REENABLE in kinds(sup)
    trip = sup.events[0]
    assert "125.00 °C >= t_trip 120" in trip.detail and "zero current" in trip.action


def test_derating_caps_the_command_linearly():
    sup = Supervisor(NOMINAL)
    th = sup.settings.thermal
    for temp in (105.0, 112.5, 115.0, 119.0):
        sup.reset(t=-1.0, temperature=temp)  # a long idle time: the slew does not bind
        u = sup.condition(0.85, 0.0)
        t_now = th.step(temp, 0.0, 1.0)  # the estimate cooled during the idle second
        cap = min(0.85 * th.derate_factor(t_now), th.max_current(t_now, 0.35))
        assert u == pytest.approx(min(0.85, cap), rel=1e-12)
        if t_now > th.t_derate:
            assert u < 0.85


# =================================================================== supervisor: command
def test_slew_limits_increases_only():
    sup = make(command=CommandLimits(slew=2.0))
    sup.reset(t=0.0, temperature=COLD)
    dt = 0.01
    for k in range(1, 60):
        u = sup.condition(0.85, k * dt)
        assert u == pytest.approx(min(2.0 * k * dt, 0.85), abs=1e-12)
    assert sup.condition(0.0, 0.6) == 0.0  # decreases are immediate
    assert sup.condition(0.85, 0.61) == pytest.approx(0.02, abs=1e-12)
    assert sup.counters.slew_limited >= 42


def test_first_command_after_plain_reset_is_zero():
    sup = Supervisor()
    sup.reset(temperature=COLD)
    assert sup.condition(0.5, 0.0) == 0.0  # no time elapsed to ramp over
    assert sup.condition(0.5, 0.05) == pytest.approx(0.425)


def test_plain_reset_starts_at_the_worst_case_and_cools_down_first():
    """A restart may follow a run at maximum demand: without a measured temperature or a
    command history the estimate starts at the trip temperature, the trip latches and the
    current stays 0 until the model has cooled the estimate to t_reenable (τ ln(95/75))."""
    sup = Supervisor(NOMINAL)
    th = sup.settings.thermal
    assert sup.temperature == th.t_trip
    us = [sup.condition(0.5, k * DT) for k in range(40)]
    n_zero = next(k for k, u in enumerate(us) if u > 0.0)
    t_cool = th.tau * math.log((th.t_trip - th.t_amb) / (th.t_reenable - th.t_amb))
    assert (n_zero - 1) * DT <= t_cool <= (n_zero + 1) * DT
    assert EventKind.THERMAL_TRIP in kinds(sup)
    # a command history (a hold current for ever) starts at the model's steady state
    sup.reset(t=-DT, history=(0.3, math.inf))
    assert sup.temperature == pytest.approx(th.steady_state(0.3), abs=1e-12)
    assert sup.condition(0.3, 0.0) == pytest.approx(0.3)


@pytest.mark.parametrize(
    ("request_", "expect"), [(-3.0, 0.0), (1e300, 0.85), (-math.inf, 0.4), (0.7, 0.7)]
)
def test_requests_are_clipped_or_held(request_, expect):
    sup = Supervisor()
    sup.reset(t=-1.0, temperature=COLD)
    assert sup.condition(0.4, 0.0) == 0.4
    assert sup.condition(request_, 0.1) == expect


def test_non_finite_request_holds_while_fresh_then_zero():
    sup = Supervisor()  # max_age 0.35 s
    sup.reset(t=-DT, temperature=COLD)
    assert sup.condition(0.3, 0.0) == 0.3
    held = [sup.condition(math.nan, k * DT) for k in range(1, 6)]
    # the last finite request is 0.1, 0.2, 0.3 s old: held; 0.4 s and older: zero
    assert held == [0.3, 0.3, 0.3, 0.0, 0.0]
    assert sup.counters.bad_requests == 5
    assert kinds(sup).count(EventKind.BAD_REQUEST) == 1
    assert sup.condition(0.2, 0.6) == 0.2
    sup.condition(math.inf, 0.7)
    assert kinds(sup).count(EventKind.BAD_REQUEST) == 2


def test_clock_faults_give_no_increase_and_raise_the_estimate():
    sup = Supervisor()
    th = sup.settings.thermal
    sup.reset(t=-DT, temperature=COLD)
    assert sup.condition(0.5, 0.0) == 0.5
    temp = sup.temperature
    for bad_t in (math.nan, 0.0, -5.0, math.inf):
        assert sup.condition(0.85, bad_t) <= 0.5
    assert sup.counters.clock_faults == 4
    assert kinds(sup).count(EventKind.CLOCK) == 1
    assert sup.temperature >= th.step(temp, 0.5, 0.35) - 1e-12


# ===================================================================== supervisor: watchdog
def test_watchdog_expires_stale_commands_and_accounts_the_heat_exactly():
    sup = Supervisor(NOMINAL)
    th = sup.settings.thermal
    sup.reset(t=-1.0, temperature=COLD)
    assert sup.condition(0.5, 0.0) == 0.5
    assert sup.command_at(0.2) == 0.5
    assert sup.command_at(0.35) == 0.5
    assert not sup.expire(0.3)
    assert sup.command_at(0.36) == 0.0
    assert sup.counters.watchdog_expiries == 1
    ev = sup.events[-1]
    assert ev.kind is EventKind.WATCHDOG_EXPIRED and ev.action == "command set to 0"
    assert sup.temperature == pytest.approx(th.step(th.t_amb, 0.5, 0.35), rel=1e-13)
    # the next command integrates zero current after the expiry, and ramps from 0
    u = sup.condition(0.85, 1.0)
    expect = th.step(th.step(th.t_amb, 0.5, 0.35), 0.0, 0.65)
    assert sup.temperature == pytest.approx(expect, rel=1e-13)
    assert u == 0.85  # slew budget 8.5 A/s × 1 s from 0
    assert not sup.expire(1.1)
    assert sup.expire(math.nan)  # cannot prove freshness


def test_without_expire_the_whole_interval_is_accounted_with_the_held_current():
    sup = Supervisor(NOMINAL)
    th = sup.settings.thermal
    sup.reset(t=-1.0, temperature=COLD)
    sup.condition(0.5, 0.0)
    sup.condition(0.0, 1.0)  # the drive held 0.5 A for a whole second: conservative
    assert sup.temperature == pytest.approx(th.step(th.t_amb, 0.5, 1.0), rel=1e-13)


# ===================================================================== supervisor: sensor
@pytest.mark.parametrize(
    ("y", "reason"),
    [
        (math.nan, Reason.NON_FINITE),
        (math.inf, Reason.NON_FINITE),
        (-math.inf, Reason.NON_FINITE),
        ("junk", Reason.NON_FINITE),
        (9.9, Reason.RAIL),
        (-1.0, Reason.RAIL),
        (8.0, Reason.GUARD_BAND),
        (-0.7, Reason.GUARD_BAND),
        (4.1, Reason.RATE),  # 2.1 mm in 0.1 s > 20 mm/s × 0.1 s + 0.05 mm
        (4.0, Reason.OK),
        (2.0, Reason.OK),
    ],
)
def test_each_rejection_reason(y, reason):
    sup = Supervisor()
    assert sup.check_measurement(2.0, 0.0).valid
    check = sup.check_measurement(y, DT)
    assert check.reason is reason
    assert check.valid is (reason is Reason.OK)
    assert not check.fault


def test_time_must_increase():
    sup = Supervisor()
    assert sup.check_measurement(2.0, 1.0).valid
    for t in (1.0, 0.5, math.nan, math.inf):
        assert sup.check_measurement(2.0, t).reason is Reason.TIME
    assert sup.counters.time == 4


def test_a_spike_does_not_move_the_rate_reference():
    sup = Supervisor()
    assert sup.check_measurement(2.0, 0.0).valid
    assert sup.check_measurement(6.5, 0.1).reason is Reason.RATE
    # compared with 2.0 mm at t = 0 (not the spike): 4.2 mm in 0.2 s is too fast
    assert sup.check_measurement(6.2, 0.2).reason is Reason.RATE
    assert sup.check_measurement(2.5, 0.3).valid


def test_stuck_sensor_while_current_flows():
    sup = make(sensor=SensorLimits(stuck_samples=5, reject_limit=3))
    sup.reset(t=-DT, temperature=COLD)
    reasons = []
    for k in range(10):
        reasons.append(sup.check_measurement(3.0, k * DT).reason)
        sup.condition(0.5, k * DT)
    # samples 0..4 are equal with current flowing in the 4 intervals between: the 5th is stuck
    assert reasons[:4] == [Reason.OK] * 4
    assert reasons[4:7] == [Reason.STUCK] * 3
    assert sup.mode is Mode.FAULT and sup.fault_reason is Reason.STUCK
    # no current: a constant reading is a wire at rest, not a stuck sensor
    sup2 = make(sensor=SensorLimits(stuck_samples=5))
    assert all(sup2.check_measurement(3.0, k * DT).valid for k in range(50))


def test_disconnect_latches_within_disconnect_limit_and_cuts_current():
    sup = Supervisor()  # disconnect_limit 2
    sup.reset(t=-DT, temperature=COLD)
    sup.check_measurement(2.0, 0.0)
    assert sup.condition(0.5, 0.0) == 0.5
    c1 = sup.check_measurement(math.nan, 0.1)
    assert not c1.valid and not c1.fault
    assert sup.condition(0.5, 0.1) == 0.5  # one glitch: the command is held, not cut
    c2 = sup.check_measurement(9.95, 0.2)  # rail
    assert c2.fault and c2.latched
    assert sup.condition(0.5, 0.2) == 0.0
    assert sup.mode is Mode.FAULT
    assert kinds(sup) == [EventKind.SENSOR_REJECT, EventKind.FAULT_LATCHED]
    assert "NON_FINITE" in sup.events[0].detail and "RAIL" in sup.events[1].detail
    assert sup.events[1].time == pytest.approx(0.2)


def test_reject_limit_latches_and_rearm_needs_a_healthy_sensor():
    sup = make(sensor=SensorLimits(reject_limit=3, rearm_samples=4))
    sup.reset(t=-DT, temperature=COLD)
    t = 0.0
    for y in (2.0, 8.0, 8.0):
        assert not sup.check_measurement(y, t).fault
        t += DT
    assert sup.check_measurement(8.0, t).latched
    assert sup.condition(0.5, t) == 0.0
    assert not sup.rearm()  # sensor still bad
    for _ in range(3):
        t += DT
        assert sup.check_measurement(2.0, t).valid
        assert not sup.check_measurement(2.0, t).valid  # same time: TIME reject resets health
        t += DT
        assert sup.check_measurement(2.0, t).valid
    assert sup.rearm() is False  # only 1 healthy sample since the last reject
    for _ in range(3):
        t += DT
        sup.check_measurement(2.0, t)
        assert sup.condition(0.5, t) == 0.0
    assert sup.rearm() is True
    assert sup.mode is Mode.NORMAL
    t += DT
    assert sup.condition(0.85, t) == pytest.approx(0.85)
    assert sup.counters.rearms == 1 and sup.counters.rearms_refused == 2
    k = kinds(sup)
    assert k.count(EventKind.FAULT_LATCHED) == 1 and k[-1] is EventKind.REARMED
    assert not sup.rearm()  # nothing to re-arm


# ===================================================================== supervisor: fallback
def test_fallback_state_machine_with_hysteresis():
    sup = make(fallback=FallbackSettings(failures_to_fallback=2, recovery_samples=3))
    assert sup.report_primary_health(False, "qp failed") is Mode.NORMAL
    assert sup.report_primary_health(False, "qp failed", t=1.0) is Mode.FALLBACK
    assert sup.report_primary_health(True) is Mode.FALLBACK
    assert sup.report_primary_health(True) is Mode.FALLBACK
    assert sup.report_primary_health(False) is Mode.FALLBACK  # resets the healthy count
    for _ in range(2):
        assert sup.report_primary_health(True) is Mode.FALLBACK
    assert sup.report_primary_health(True, t=2.0) is Mode.NORMAL
    ev = [e for e in sup.events if e.kind in (EventKind.FALLBACK_ENTERED, EventKind.FALLBACK_LEFT)]
    assert [e.kind for e in ev] == [EventKind.FALLBACK_ENTERED, EventKind.FALLBACK_LEFT]
    assert ev[0].detail == "primary unhealthy: qp failed" and ev[0].time == 1.0
    assert ev[1].time == 2.0
    assert sup.counters.fallbacks == 1 and sup.counters.primary_failures == 3


def test_fault_dominates_fallback():
    sup = Supervisor()
    sup.report_primary_health(False)
    for k in range(2):
        sup.check_measurement(math.nan, k * DT)
    assert sup.mode is Mode.FAULT
    for _ in range(50):
        assert sup.report_primary_health(True) is Mode.FAULT


def test_event_log_is_bounded_and_counts_drops():
    # every second sample rejected: the intermittent-sensor rule is switched off here so that
    # only the ten SENSOR_REJECT events are logged
    sup = make(max_events=3, sensor=SensorLimits(window_samples=0))
    for k in range(10):
        sup.check_measurement(2.0, 2 * k * DT)
        sup.check_measurement(8.0, (2 * k + 1) * DT)  # a new reject run every second sample
    assert len(sup.events) == 3
    assert sup.counters.events_dropped == 7
    assert sup.events[-1].time == pytest.approx(1.9)
    sup.reset(temperature=COLD)
    assert sup.events == [] and sup.counters.measurements == 0


# ================================================================================= wrap
class CountingP:
    """A proportional controller that counts its calls and records what it was tracked to."""

    horizon = 3
    #: the command history before reset: at rest for ever (a cold wire)
    start_history = (0.0, math.inf)

    def __init__(self, gain: float = 0.2, output: float | None = None) -> None:
        self.gain = gain
        self.output = output
        self.calls = 0
        self.tracked: list[float] = []

    def reset(self) -> None:
        self.calls = 0
        self.tracked = []

    def step(self, y: float, w_future: np.ndarray) -> float:
        self.calls += 1
        if self.output is not None:
            return self.output
        return self.gain * (float(w_future[0]) - y)

    def track(self, u: float) -> None:
        self.tracked.append(u)

    @property
    def info(self) -> dict[str, float]:
        return {"calls": float(self.calls)}


def test_wrap_equals_manual_supervision_and_skips_bad_samples():
    rng = np.random.default_rng(7)
    ys = list(2.0 + 0.01 * rng.standard_normal(60))
    ys[10] = math.nan
    ys[20] = 100.0
    w = np.full(4, 4.0)
    inner = CountingP()
    wrapped = wrap(inner, Supervisor(), dt=DT)
    assert wrapped.horizon == 3
    manual_inner = CountingP()
    manual = Supervisor()
    manual.reset(t=-DT, temperature=COLD)
    for k, y in enumerate(ys):
        u = wrapped.step(y, w)
        t = k * DT
        chk = manual.check_measurement(y, t)
        req = manual_inner.step(y, w) if chk.usable else manual.last_command
        assert u == manual.condition(req, t)
    assert inner.calls == len(ys) - 2  # the NaN and the out-of-band sample were skipped
    assert inner.tracked[-1] == wrapped.supervisor.last_command
    info = wrapped.info
    assert info["safety_rejected"] == 2.0 and info["calls"] == inner.calls
    assert all(isinstance(v, float) for v in info.values())
    assert info["safety_command"] == wrapped.supervisor.last_command
    wrapped.reset()
    assert inner.calls == 0 and wrapped.supervisor.counters.measurements == 0


def test_wrap_falls_back_bumplessly_when_primary_fails():
    primary = CountingP(output=math.nan)
    fallback = CountingP(output=0.3)
    wrapped = wrap(
        primary,
        Supervisor(SupervisorSettings(fallback=FallbackSettings(recovery_samples=2))),
        dt=DT,
        fallback=fallback,
    )
    w = np.full(4, 3.0)
    us = [wrapped.step(2.0, w) for _ in range(5)]
    assert us == [0.3] * 5
    assert wrapped.supervisor.mode is Mode.FALLBACK
    assert primary.tracked == us  # the primary is told what was applied (bumpless return)
    primary.output = 0.4
    us = [wrapped.step(2.0, w) for _ in range(3)]
    assert us == [0.3, 0.4, 0.4]  # two healthy reports to return, then the primary
    assert wrapped.supervisor.mode is Mode.NORMAL


def test_wrap_reports_exceptions_and_unhealthy_info_as_failures():
    class Broken(CountingP):
        def step(self, y, w_future):
            raise ZeroDivisionError("b0 = 0")

    class Unhealthy(CountingP):
        @property
        def info(self):
            return {"healthy": 0.0, "reason": "wrong gain sign"}

    for ctrl, text in ((Broken(), "ZeroDivisionError: b0 = 0"), (Unhealthy(), "wrong gain sign")):
        wrapped = wrap(ctrl, Supervisor(), dt=DT)
        u = wrapped.step(2.0, np.zeros(4))
        assert math.isfinite(u) and 0.0 <= u <= 0.85
        assert wrapped.supervisor.mode is Mode.FALLBACK
        entered = [e for e in wrapped.supervisor.events if e.kind is EventKind.FALLBACK_ENTERED]
        assert len(entered) == 1 and text in entered[0].detail
    with pytest.raises(TypeError, match="controller"):
        wrap(object(), Supervisor(), dt=DT)
    with pytest.raises(ValueError, match="dt"):
        wrap(CountingP(), Supervisor(), dt=0.0)


def test_call_form_holds_on_rejected_samples():
    hook, manual = Supervisor(), Supervisor()
    hook.reset(t=-DT, temperature=COLD)
    manual.reset(t=-DT, temperature=COLD)
    ys = [2.0, 2.01, math.nan, 2.02, 50.0, 2.03]
    reqs = [0.4, 0.6, 0.85, 0.2, 0.85, 0.3]
    for k, (y, r) in enumerate(zip(ys, reqs, strict=True)):
        t = k * DT
        chk = manual.check_measurement(y, t)
        expect = manual.condition(r if chk.valid else manual.last_command, t)
        assert hook(r, y, t) == expect
    assert hook.counters.rejected == 2


def test_intermittent_sensor_latches_a_fault():
    """A NaN on every other sample never makes two consecutive disconnects, but 5 rejections
    in the last 10 samples latch the FAULT (sample 9, zero current); isolated glitches do not;
    re-arming clears the window."""
    sup = make()
    sup.reset(t=-DT, temperature=COLD)
    latched = None
    for k in range(40):
        chk = sup.check_measurement(math.nan if k % 2 else 1.0 + 1e-3 * k, k * DT)
        u = sup.condition(0.5, k * DT)
        if chk.fault and latched is None:
            latched = k
            assert u == 0.0
    assert latched == 9
    assert "of the last 10" in next(e for e in sup.events
                                     if e.kind is EventKind.FAULT_LATCHED).detail
    ok = make()
    ok.reset(t=-DT, temperature=COLD)
    for k in range(200):
        chk = ok.check_measurement(math.nan if k % 25 == 0 else 1.0 + 1e-3 * (k % 7), k * DT)
        ok.condition(0.5, k * DT)
        assert not chk.fault
    with pytest.raises(ValueError, match="window_rejects=11"):
        SensorLimits(window_samples=10, window_rejects=11)
