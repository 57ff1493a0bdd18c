"""Tests of the SMA wire simulator ``smampc.plant``.

The seven validations of ``../shared/sma-plant.md`` at the spec's tolerances; integration
accuracy against ``scipy.integrate.solve_ivp`` (rtol 1e-9); independent closed forms (Duhem
branches, strain law, steady state, energy by quadrature); determinism; drive, guard, sensor
and bad-input behaviour.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from smampc.plant import (
    PlantTrajectory,
    SmaActuator,
    SmaParameters,
    casadi_model,
)
from smampc.plant import physics as ph
from smampc.plant import validation as V

DEFAULT = SmaParameters()
#: The bare Duhem kinetics: the integrator's accuracy is checked on it against solve_ivp of the
#: same ODE (the memory model's branches are checked against their closed forms in
#: test_plant_memory.py).
DUHEM = SmaParameters(hysteresis="duhem")


# ----------------------------------------------------------------------------- validations
@pytest.fixture(scope="module")
def validation_rows() -> list[V.ValidationResult]:
    return V.run_validations(DEFAULT)


@pytest.mark.parametrize("item", [1, 2, 3, 4, 5, 6, 7])
def test_spec_validation_item(validation_rows: list[V.ValidationResult], item: int) -> None:
    rows = [r for r in validation_rows if r.item == item]
    assert rows, f"no measurement for item {item}"
    failed = [r for r in rows if not r.passed]
    assert not failed, V.format_table(failed)


def test_validation_tolerances_are_the_specs(validation_rows: list[V.ValidationResult]) -> None:
    by_name = {r.name: r for r in validation_rows}
    cool = [r for r in validation_rows if r.item == 1]
    assert len(cool) == 9
    for r in cool:
        assert r.lower == pytest.approx(0.75 * r.target)
        assert r.upper == pytest.approx(1.25 * r.target)
    stroke = by_name["full stroke under the dead weight"]
    assert (stroke.lower, stroke.upper) == (4.7, 5.3)
    h85 = by_name["time to 95 % stroke at 0.85 A"]
    assert (h85.lower, h85.upper) == (1.0, 2.0)
    assert "energy balance closure" in by_name
    assert "FAIL" not in V.format_table(validation_rows)


def test_validation_row_fails_outside_interval() -> None:
    row = V.ValidationResult(2, "x", 5.4, 5.0, 4.7, 5.3, "mm")
    assert not row.passed
    assert not V.ValidationResult(2, "x", math.nan, 5.0, 4.7, 5.3, "mm").passed


# ----------------------------------------------------------------------------- accuracy
def _reference(params: SmaParameters, u: np.ndarray, dt: float) -> np.ndarray:
    """solve_ivp (DOP853, rtol 1e-9) of the same ODE, one call per hold interval."""
    p = params.physics_values()
    voltage = params.drive == "voltage"
    spring = params.spring_rate > 0

    def f(_t: float, y: np.ndarray, uk: float) -> list[float]:
        r = ph.rhs(ph.FLOAT_OPS, p, y[0], y[1], uk, branch=params.branch, voltage=voltage,
                   spring=spring)
        return [r["dT"], r["dxi"]]

    z = np.array([params.start_temperature, params.initial_martensite])
    out = [z]
    for uk in u:
        sol = solve_ivp(f, (0.0, dt), z, method="DOP853", rtol=1e-9, atol=1e-12, args=(uk,))
        z = sol.y[:, -1]
        out.append(z)
    return np.array(out)


def _programme(rng: np.random.Generator) -> np.ndarray:
    """Heat, cool, random holds: crosses both bands, stays below the cut-off."""
    return np.concatenate([np.full(18, 0.85), np.zeros(50), np.full(10, 0.5),
                           rng.uniform(0.0, 0.6, 30), np.zeros(100)])


@pytest.mark.parametrize(
    ("overrides", "tol_t", "tol_xi"),
    [
        ({}, 1e-5, 1e-6),  # logistic: RK4 at 5 ms is ~1e-7 K
        ({"branch": "cosine"}, 2e-2, 2e-3),  # kinks at the band ends cost RK4 its order
        ({"drive": "voltage", "v_max": 2.0}, 1e-5, 1e-6),
        ({"spring_rate": 400.0, "load": 6.0}, 1e-5, 1e-6),
    ],
)
def test_rk4_matches_solve_ivp(rng: np.random.Generator, overrides: dict[str, Any],
                               tol_t: float, tol_xi: float) -> None:
    params = dataclasses.replace(DUHEM, **overrides)
    u = _programme(rng)
    if params.drive == "voltage":
        u = u * 2.0 / 0.85
    tr = SmaActuator(params, seed=0).simulate(u)
    ref = _reference(params, u, params.dt)
    assert np.max(np.abs(tr.temperature - ref[:, 0])) < tol_t
    assert np.max(np.abs(tr.martensite - ref[:, 1])) < tol_xi
    assert tr.temperature.max() > params.transformation_temperatures()["a_f"]  # crossed bands
    assert tr.martensite.min() < 0.05 and tr.martensite[-1] > 0.5


def test_substep_refinement_converges_at_fourth_order(rng: np.random.Generator) -> None:
    u = _programme(rng)[:60]
    ref = _reference(DUHEM, u, DUHEM.dt)
    errs = []
    for h in (0.02, 0.01):
        p = dataclasses.replace(DUHEM, max_substep=h)
        tr = SmaActuator(p, seed=0).simulate(u)
        errs.append(np.max(np.abs(tr.temperature - ref[:, 0])))
    # halving h cuts the error ≈ 16×; the non-smooth branch switch allows some slack
    assert errs[0] / errs[1] > 8.0


# ----------------------------------------------------------------------------- closed forms
def _branches(params: SmaParameters, tr: PlantTrajectory) -> tuple[np.ndarray, np.ndarray]:
    return V.major_branches(params, tr.temperature, tr.stress)


def test_heating_from_martensite_follows_duhem_closed_form() -> None:
    # heating from ξ0 at θ0: ξ = ξ0 f_h(θ) / f_h(θ0) (the Duhem ODE integrated by hand)
    tr = SmaActuator(DEFAULT, seed=0).simulate(np.full(200, 0.7), dt=0.01)
    _, fh = _branches(DEFAULT, tr)
    closed = tr.martensite[0] * fh / fh[0]
    assert np.max(np.abs(tr.martensite - closed)) < 1e-6


def test_cooling_from_reversal_follows_duhem_closed_form() -> None:
    act = SmaActuator(DEFAULT, seed=0)
    act.simulate(np.full(115, 0.85), dt=0.01)  # partial heating: ξ_r inside the band
    xi_r = act.last.martensite
    assert 0.1 < xi_r < 0.9
    tr = act.simulate(np.zeros(1500), dt=0.01)
    fc, _ = _branches(DEFAULT, tr)
    # cooling from (ξ_r, θ_r): 1 − ξ = (1 − ξ_r)(1 − f_c(θ)) / (1 − f_c(θ_r))
    closed = 1.0 - (1.0 - xi_r) * (1.0 - fc) / (1.0 - fc[0])
    assert np.max(np.abs(tr.martensite - closed)) < 1e-6
    assert tr.martensite[-1] > 0.99  # re-joined the major branch at Mf


def test_stroke_matches_strain_law() -> None:
    p = DEFAULT
    s = p.load / (math.pi * p.diameter**2 / 4)
    expected = p.length * (s / p.e_m - s / p.e_a + p.h_max * (1 - math.exp(-p.k_t * s)))
    assert p.full_stroke() == pytest.approx(expected, rel=1e-12)
    assert 1e3 * expected == pytest.approx(5.02, abs=0.01)
    assert s == pytest.approx(157.9e6, rel=1e-3)


def test_convection_coefficient_independent_formula() -> None:
    # Churchill–Chu laminar with air properties at the film temperature, written out again
    t, ta, d = 60.0, 25.0, DEFAULT.diameter
    tf = (t + ta) / 2 + 273.15
    mu = 1.716e-5 * (tf / 273.15) ** 1.5 * (273.15 + 110.4) / (tf + 110.4)
    k = 0.0241 * (tf / 273.15) ** 1.5 * (273.15 + 194.0) / (tf + 194.0)
    rho = 101325.0 / (287.05 * tf)
    ra = 9.80665 * (1 / tf) * (t - ta) * d**3 * 0.71 / (mu / rho) ** 2
    nu = 0.36 + 0.518 * ra**0.25 / (1 + (0.559 / 0.71) ** (9 / 16)) ** (4 / 9)
    h_rad = 0.3 * 5.670374419e-8 * ((t + 273.15) ** 4 - (ta + 273.15) ** 4) / (t - ta)
    assert DEFAULT.heat_transfer_coefficient(t) == pytest.approx(nu * k / d + h_rad, rel=1e-6)
    for temp in (50.0, 80.0, 110.0):
        assert 58.0 < DEFAULT.heat_transfer_coefficient(temp) < 70.0  # spec: ≈ 60–67


def test_steady_current_holds_temperature() -> None:
    target = 95.0
    i = DEFAULT.steady_current(target, 0.0)
    # spec: ≈ 0.42–0.46 A holds the wire just above Af; 0.85 A held would reach ≈ 230 °C
    af = DEFAULT.transformation_temperatures()["a_f"]
    assert 0.42 < DEFAULT.steady_current(af + 10.0) < 0.46
    assert DEFAULT.steady_current(215.0) < 0.85 < DEFAULT.steady_current(245.0)
    act = SmaActuator(DEFAULT, seed=0)
    act.simulate(np.full(600, i))
    assert act.last.temperature == pytest.approx(target, abs=0.05)


def test_joule_energy_by_independent_quadrature() -> None:
    p = dataclasses.replace(DEFAULT, drive="voltage")
    dt = 0.005
    u = np.full(400, 1.6)
    tr = SmaActuator(p, seed=0).simulate(u, dt=dt)
    # V²/R(ξ) integrated by the trapezoid rule on the sampled resistance
    power = u[0] ** 2 / tr.resistance
    e_trap = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * dt)])
    assert np.allclose(tr.energy_joule, e_trap, rtol=2e-4, atol=1e-6)
    assert np.allclose(tr.current, np.sqrt(tr.power / (0.5 * (tr.resistance[1:]
                                                               + tr.resistance[:-1]))),
                       rtol=1e-3)


def test_energy_balance_closes_on_random_drive(rng: np.random.Generator) -> None:
    tr = SmaActuator(DEFAULT, seed=0).simulate(rng.uniform(0, 0.85, 300))
    stored = DEFAULT.heat_capacity * (tr.temperature - tr.temperature[0]) \
        - DEFAULT.latent_heat_total * (tr.martensite - tr.martensite[0])
    assert np.allclose(tr.energy_joule - tr.energy_loss, stored, rtol=0, atol=1e-11)


def test_position_vs_temperature_is_inside_major_loop_and_vs_current_lags() -> None:
    rows = V.validate_minor_loops(DEFAULT)
    # the turning-point branches are scaled copies of the major ones: inside the major loop
    # up to the logistic tails and the step a loop closes in (spec: 1e-4 of ξ, 0.5 µm)
    assert rows[0].measured < 1e-4
    assert V.validate_minor_loops(DUHEM)[0].measured < 1e-9
    # a faster current triangle needs more current to reach half stroke
    assert rows[-1].measured > 0.05


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.lists(st.floats(-2.0, 3.0, allow_nan=False), min_size=60, max_size=60))
def test_any_finite_command_sequence_keeps_invariants(commands: list[float]) -> None:
    act = SmaActuator(DEFAULT, seed=0)
    act.simulate(np.full(60, 0.85))  # start hot, near the cut-off
    tr = act.simulate(commands)
    assert np.all((tr.current >= 0.0) & (tr.current <= DEFAULT.i_max + 1e-12))
    assert tr.temperature.max() <= DEFAULT.t_cutoff + 1.0
    assert np.all((tr.martensite >= -1e-9) & (tr.martensite <= 1 + 1e-9))
    assert tr.clamp_count == sum(1 for c in commands if c < 0 or c > DEFAULT.i_max)
    stored = DEFAULT.heat_capacity * (tr.temperature[-1] - tr.temperature[0]) \
        - DEFAULT.latent_heat_total * (tr.martensite[-1] - tr.martensite[0])
    assert tr.energy_joule[-1] - tr.energy_loss[-1] == pytest.approx(stored, abs=1e-11)
    assert np.all(np.isfinite(tr.measured)) and np.all(tr.measured >= 0.0)


# ----------------------------------------------------------------------------- determinism
def test_same_seed_bit_identical_and_simulate_equals_step_loop(rng: np.random.Generator) -> None:
    u = rng.uniform(-0.1, 0.9, 150)
    a, b = SmaActuator(DEFAULT, seed=7), SmaActuator(DEFAULT, seed=7)
    ya = np.array([a.step(v) for v in u])
    yb = np.array([b.step(v) for v in u])
    assert np.array_equal(ya, yb)
    b.reset()
    tr = b.simulate(u)
    assert np.array_equal(tr.measured[1:], ya)
    assert a.last.temperature == tr.temperature[-1]
    assert a.last.position == tr.position[-1]
    assert a.clamp_count == b.clamp_count == int(np.count_nonzero((u < 0) | (u > 0.85)))
    c = SmaActuator(DEFAULT, seed=8)
    yc = np.array([c.step(v) for v in u])
    assert not np.array_equal(yc, ya)
    assert np.max(np.abs(yc - ya)) < 0.05  # same wire, other noise


def test_reset_restarts_everything() -> None:
    a = SmaActuator(DEFAULT, seed=3)
    first = [a.step(0.8) for _ in range(20)]
    a.step(-1.0)
    a.reset()
    assert a.time == 0.0 and a.clamp_count == 0 and a.guard_trips == 0
    assert a.last.temperature == DEFAULT.t_amb and a.last.martensite == 1.0
    assert [a.step(0.8) for _ in range(20)] == first


def test_long_step_is_split_into_control_periods() -> None:
    a, b = SmaActuator(DEFAULT, seed=0), SmaActuator(DEFAULT, seed=0)
    a.step(0.5, 0.5)
    for _ in range(5):
        b.step(0.5)
    assert a.last.temperature == pytest.approx(b.last.temperature, rel=0, abs=1e-12)
    assert a.time == pytest.approx(0.5)
    assert a.last.current == pytest.approx(0.5, rel=1e-12)


# ----------------------------------------------------------------------------- drive, guard
def test_clamping_is_recorded() -> None:
    a = SmaActuator(DEFAULT, seed=0)
    a.step(1.5)
    assert a.last.clamped and a.last.current == pytest.approx(0.85)
    a.step(-0.3)
    assert a.last.clamped and a.last.current == 0.0
    a.step(0.2)
    assert not a.last.clamped and a.last.current == pytest.approx(0.2)
    assert a.clamp_count == 2
    tr = a.simulate([0.1, 2.0, -1.0, 0.85])
    assert tr.clamped.tolist() == [False, True, True, False]
    assert tr.clamp_count == 2 and a.clamp_count == 4
    assert np.allclose(tr.current, [0.1, 0.85, 0.0, 0.85])
    assert tr.command.tolist() == [0.1, 2.0, -1.0, 0.85]


def test_guard_trips_and_re_enables_with_hysteresis() -> None:
    a = SmaActuator(DEFAULT, seed=0)
    tr = a.simulate(np.full(2000, 0.85), dt=0.01)
    assert tr.guard_trips >= 2 and a.guard_trips == tr.guard_trips
    late = tr.temperature[500:]
    assert late.max() <= DEFAULT.t_cutoff + 0.5
    lo = DEFAULT.t_cutoff - DEFAULT.guard_hysteresis
    assert lo - 0.5 <= late.min() < lo + 0.5  # cools to the re-enable point, then reheats
    assert tr.guard_tripped[500:].any() and not tr.guard_tripped[:10].any()
    assert tr.current[500:].mean() < 0.85  # the applied current records the cut


def test_guard_latch_holds_until_cooled() -> None:
    a = SmaActuator(DEFAULT, seed=0)
    while a.guard_trips == 0:
        a.step(0.85)
    assert a.guard_latched
    a.step(0.85)
    assert a.last.current < 0.85 * 0.5 and a.last.guard_tripped


def test_pwm_quantisation() -> None:
    p = dataclasses.replace(DEFAULT, pwm_bits=4)
    a = SmaActuator(p, seed=0)
    tr = a.simulate([0.1, 0.33, 0.5])
    q = 0.85 / 15
    assert np.allclose(tr.current / q, np.round(tr.current / q), atol=1e-9)
    assert np.allclose(tr.current, np.round(np.array([0.1, 0.33, 0.5]) / q) * q)


def test_voltage_drive_current_is_v_over_r() -> None:
    p = dataclasses.replace(DEFAULT, drive="voltage", v_max=2.0)
    a = SmaActuator(p, seed=0)
    a.step(1.9, 0.01)  # cold wire, ξ ≈ 1: R = R_M
    assert a.last.current == pytest.approx(1.9 / p.resistance(1.0), rel=1e-6)
    a.step(5.0)
    assert a.last.clamped


def test_bias_spring_raises_stress_as_wire_contracts() -> None:
    p = dataclasses.replace(DEFAULT, spring_rate=500.0, load=6.0)
    tr = SmaActuator(p, seed=0).simulate(np.full(40, 0.7))
    x = tr.position[-1] * 1e-3
    assert tr.stress[-1] == pytest.approx((6.0 + 500.0 * x) / p.area, rel=1e-9)
    assert tr.stress[0] == pytest.approx(6.0 / p.area)
    dead = SmaActuator(dataclasses.replace(DEFAULT, load=6.0), seed=0).simulate(np.full(40, 0.7))
    assert tr.position[-1] < dead.position[-1]


def test_hard_stops_clamp_position() -> None:
    p = dataclasses.replace(DEFAULT, stop_max=3.0e-3)
    tr = SmaActuator(p, seed=0).simulate(np.full(30, 0.8))
    assert tr.position.max() == pytest.approx(3.0)
    assert tr.martensite[-1] < 0.05  # the wire itself still transformed


def test_sensor_quantisation_noise_and_offset() -> None:
    p = dataclasses.replace(DEFAULT, sensor_offset=2e-3)
    a = SmaActuator(p, seed=11)
    y = np.array([a.step(0.0) for _ in range(2000)])
    q = 10.0 / 1024
    assert np.allclose(y / q, np.round(y / q), atol=1e-9)
    err = y - (a.last.position + 2.0)
    assert abs(err.mean()) < 1e-3
    expected = math.sqrt((5e-3) ** 2 + q**2 / 12)
    assert err.std() == pytest.approx(expected, rel=0.1)
    low = SmaActuator(dataclasses.replace(DEFAULT, sensor_offset=-1e-3), seed=0)
    assert low.step(0.0) == 0.0  # ADC rail


# ----------------------------------------------------------------------------- casadi model
def test_casadi_model_follows_plant_on_sine() -> None:
    n = 400
    t = np.arange(n) * DEFAULT.dt
    u = np.clip(0.45 + 0.3 * np.sin(2 * np.pi * t / 20.0), 0, 0.85)
    u[:15] = 0.85
    tr = SmaActuator(DEFAULT, seed=0).simulate(u)
    model = casadi_model(DEFAULT, smoothing=0.01)
    x = model.x0.copy()
    pos = [float(model.output(x))]
    for uk in u:
        x = model.step(x, uk).full().ravel()
        pos.append(float(model.output(x)))
    err = np.abs(np.array(pos) - tr.position)
    assert err.max() < 5e-3 and tr.position.max() - tr.position.min() > 3.0
    # it is differentiable: finite, nonzero sensitivity of T to the current
    import casadi as ca
    xs, us = ca.SX.sym("x", 2), ca.SX.sym("u")
    jac = ca.Function("j", [xs, us], [ca.jacobian(model.step(xs, us), us)])
    g = jac([70.0, 0.5], 0.5).full()
    assert np.all(np.isfinite(g)) and g[0, 0] > 0 and g[1, 0] < 0


# ----------------------------------------------------------------------------- parameters
def test_flexinol_presets() -> None:
    assert SmaParameters.flexinol(0.010) == DEFAULT
    small = SmaParameters.flexinol(0.003)
    assert small.diameter == pytest.approx(0.003 * 0.0254)
    mean_r = 0.5 * (small.resistance(0.0) + small.resistance(1.0)) / small.length
    assert mean_r / 200.0 == pytest.approx(0.5 * (DEFAULT.resistance(0) + DEFAULT.resistance(1))
                                           / DEFAULT.length / 18.5)
    assert small.stress == pytest.approx(DEFAULT.stress)
    with pytest.raises(ValueError, match="diameter_inch"):
        SmaParameters.flexinol(0.007)


def test_lot_variation_ranges() -> None:
    lots = [DEFAULT.lot_variation(s) for s in range(200)]
    shifts = np.array([q.a_s - DEFAULT.a_s for q in lots])
    assert np.all(np.abs(shifts) <= 5.0) and np.ptp(shifts) > 8.0
    assert all(q.m_s - q.m_f > 0 and q.a_f - q.a_s > 0 for q in lots)
    assert all(0.5 <= q.h_scale <= 1.5 and 10 <= q.t_amb <= 40 for q in lots)
    assert DEFAULT.lot_variation(5) == DEFAULT.lot_variation(5) != DEFAULT.lot_variation(6)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("diameter", -1e-4, "diameter"),
        ("diameter", math.nan, "diameter"),
        ("length", math.inf, "length"),
        ("a_s", 80.0, "a_f"),  # As ≥ Af
        ("m_f", 52.0, "m_s"),  # Mf ≥ Ms
        ("i_max", 0.0, "i_max"),
        ("t_cutoff", 20.0, "t_cutoff"),
        ("emissivity", 1.5, "emissivity"),
        ("branch", "linear", "branch"),
        ("drive", "pwm", "drive"),
        ("max_substep", 0.5, "max_substep"),
        ("initial_martensite", 1.2, "initial_martensite"),
        ("stop_max", -1e-3, "stop_max"),
    ],
)
def test_invalid_parameters_raise(field: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match) as info:
        SmaParameters(**{field: value})  # type: ignore[arg-type]
    assert "allowed" in str(info.value) or "not one of" in str(info.value) \
        or "finite" in str(info.value)


def test_parameters_are_frozen_and_keyword_only() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        DEFAULT.diameter = 1e-3  # type: ignore[misc]
    with pytest.raises(TypeError):
        SmaParameters(0.254e-3)  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        SmaParameters(sensor_bits=10.5)  # type: ignore[arg-type]


def test_bad_commands_raise() -> None:
    a = SmaActuator(DEFAULT, seed=0)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="current"):
            a.step(bad)
        with pytest.raises(ValueError, match="dt"):
            a.step(0.1, bad)
    with pytest.raises(ValueError, match="dt"):
        a.step(0.1, 0.0)
    with pytest.raises(ValueError, match="current"):
        a.simulate([0.1, math.nan])
    with pytest.raises(ValueError, match="current"):
        a.simulate([])
    with pytest.raises(ValueError, match="dt"):
        a.simulate([0.1], dt=1.0)
    assert a.time == 0.0 and a.clamp_count == 0  # nothing happened
    with pytest.raises(TypeError):
        SmaActuator(params="default")  # type: ignore[arg-type]
