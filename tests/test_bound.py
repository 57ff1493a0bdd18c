"""The best open-loop current found: IPOPT on a simplified model, re-simulated on the plant.

Short problems (a 4 s pulse on a 9 s run from a wire settled at 2.5 mm, 0.4–0.5 s current
blocks, one RK4 step per sample in the optimisation model) keep this file fast; the suite's
own bounds are checked in ``test_experiments.py``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from smampc.experiments import settle_current
from smampc.experiments.bound import (
    BoundResult,
    BoundSettings,
    multistart_bound,
    noise_floor,
    tracking_bound,
    warm_starts,
)
from smampc.plant import SmaActuator, SmaParameters, casadi_model
from smampc.sim import Pulse, Sine, Step

REF = Pulse(amplitude=0.8, start=1.0, width=4.0, base=2.5)
DURATION = 9.0
WINDOW = (1.0, 9.0)
FAST = BoundSettings(block=4, max_iter=150, max_substep=0.1)


@pytest.fixture(scope="module")
def small() -> tuple[SmaParameters, float, Pulse]:
    """A wire settled at 2.5 mm on its heating branch, and a short pulse (a fast problem)."""
    p = SmaParameters()
    hold, state = settle_current(p, 2.5, settle_time=30.0, iterations=10)
    p0 = dataclasses.replace(p, initial_temperature=float(state[0]),
                             initial_martensite=float(state[1]))
    return p0, hold, REF


@pytest.fixture(scope="module")
def problem(small: tuple) -> tuple[BoundResult, SmaParameters, float]:
    p0, hold, _ = small
    b = tracking_bound(REF, p0, duration=DURATION, window=WINDOW,
                       warm_start=np.full(90, hold), seed=3, settings=FAST)
    return b, p0, hold


def test_optimiser_improves_a_poor_start_on_the_true_plant(problem: tuple) -> None:
    b, _, _ = problem
    assert b.success or b.status == "Maximum_Iterations_Exceeded", b.status
    # holding the hold current ignores the pulse; the optimiser's current follows it
    assert b.source == "ipopt"
    assert b.rmse_mm == b.optimiser_rmse_mm
    assert b.rmse_mm < 0.5 * b.warm_start_rmse_mm, (b.rmse_mm, b.warm_start_rmse_mm)


def test_resimulated_rmse_is_close_to_the_optimiser_objective(problem: tuple) -> None:
    b, p0, _ = problem
    # one rise and one fall from the hold state: no nested minor loop, so the optimisation
    # model (Duhem kinetics) and the plant (return-point memory) nearly agree here
    assert abs(b.rmse_position_mm - b.model_rmse_mm) < 0.01
    # model_rmse_mm is the reported current's RMSE on the optimisation model: replay it
    # independently, one casadi_model step at a time, with the bound's own model settings
    p = dataclasses.replace(p0, max_substep=FAST.max_substep)
    model = casadi_model(p, smoothing=FAST.smoothing)
    x = np.asarray(model.x0, dtype=float)
    pos = []
    for u in b.current:
        pos.append(float(model.output(x)))
        x = np.asarray(model.step(x, float(u)), dtype=float).ravel()
    t = 0.1 * np.arange(b.current.size)
    sel = t >= WINDOW[0] - 1e-9
    rmse = float(np.sqrt(np.mean((np.array(pos)[sel] - REF(t)[sel]) ** 2)))
    assert b.model_rmse_mm == pytest.approx(rmse, rel=1e-9)


def test_bound_current_respects_the_limits_and_replays_step_by_step(problem: tuple) -> None:
    b, p0, _ = problem
    u = b.current
    assert np.all(u >= 0.0) and np.all(u <= p0.i_max)
    # piecewise constant over blocks of 4 samples
    assert np.all(np.diff(u)[np.arange(u.size - 1) % 4 != 3] == 0.0)
    # independent replay: SmaActuator.step one sample at a time, RMSE by hand
    plant = SmaActuator(p0, seed=3)
    y = [plant.last.measured]
    for k in range(u.size - 1):
        y.append(plant.step(float(u[k])))
    t = 0.1 * np.arange(u.size)
    sel = t >= WINDOW[0] - 1e-9
    e = REF(t)[sel] - np.array(y)[sel]
    assert b.rmse_mm == pytest.approx(float(np.sqrt(np.mean(e * e))), rel=1e-9)
    assert np.max(b.result.temperature) < p0.t_cutoff


def test_failure_is_reported_not_hidden(problem: tuple) -> None:
    _, p0, hold = problem
    b = tracking_bound(REF, p0, duration=DURATION, window=WINDOW,
                       warm_start=np.full(90, hold), seed=3,
                       settings=dataclasses.replace(FAST, max_iter=1))
    assert not b.success
    assert "Maximum" in b.status
    assert b.summary()["success"] is False


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="hessian"):
        BoundSettings(hessian="bfgs")
    with pytest.raises(ValueError, match="block"):
        BoundSettings(block=0)
    with pytest.raises(ValueError, match="warm_start"):
        tracking_bound(Step(1.0), SmaParameters(), duration=1.0, warm_start=np.zeros(3))
    with pytest.raises(ValueError, match="window"):
        tracking_bound(Step(1.0), SmaParameters(), duration=1.0, window=(5.0, 6.0))
    with pytest.raises(TypeError, match="fallback"):
        BoundSettings(fallback=1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="starts"):
        multistart_bound(Step(1.0), SmaParameters(), duration=1.0, starts={})


# ---------------------------------------------------------------------------- noise floor
@pytest.mark.parametrize(("ref", "inside"), [
    (Sine(period=20.0, amplitude=1.5, offset=2.5), True),
    (Step(4.0, time=1.0, initial=2.5), True),
    (Step(9.998, time=0.0, initial=0.004), False),  # above the top ADC code
])
def test_noise_floor_against_monte_carlo_of_the_sensor(ref: object, inside: bool) -> None:
    """The exact expectation against 4000 draws of the sensor equation of sma-plant.md."""
    p = SmaParameters()
    duration, window = 6.0, (1.0, 6.0)
    floor = noise_floor(ref, p, duration=duration, window=window)  # type: ignore[arg-type]
    rng = np.random.default_rng(11)
    t = 0.1 * np.arange(60)
    t = t[t >= window[0] - 1e-9]
    x = 1e-3 * ref(t)  # type: ignore[operator]
    q = p.sensor_span / 2**p.sensor_bits
    n = p.sensor_noise * rng.standard_normal((4000, t.size))
    y = q * np.clip(np.round((x + n) / q), 0, 2**p.sensor_bits - 1)
    mse = np.mean((y - x) ** 2, axis=1)  # one run's mean square error per draw
    est = math.sqrt(float(np.mean(mse)))
    se = float(np.std(mse)) / math.sqrt(mse.size) / (2 * est)  # delta method, m
    assert 1e3 * abs(est - floor * 1e-3) < 4 * 1e3 * se + 1e-9
    if inside:
        # inside the range: noise plus quantisation, ≈ sqrt(σ² + q²/12) = 5.77 µm
        assert 5.5e-3 < floor < 6.1e-3
    else:  # clipped at the top code: the error is the distance to it
        assert floor > 1e3 * (9.998e-3 - q * (2**p.sensor_bits - 1)) * 0.9


def test_noise_floor_of_the_actuator_sensor_itself() -> None:
    """The plant's own sensor on a wire held still: its measured RMSE about the true position
    matches the floor computed at that position (a second, independent route)."""
    p = SmaParameters()
    plant = SmaActuator(p, seed=5)
    tr = plant.simulate(np.zeros(3000))  # cold wire: the position does not move
    x = float(tr.position[0])
    assert np.ptp(tr.position) == 0.0
    e = tr.measured - x
    floor = noise_floor(Step(x, time=0.0, initial=x), p, duration=300.0, window=(0.0, 300.0))
    se = float(np.std(e * e)) / math.sqrt(e.size) / (2 * floor)
    assert math.sqrt(float(np.mean(e * e))) == pytest.approx(floor, abs=4 * se)


# ---------------------------------------------------------------------------- several starts
def test_warm_starts_cut_and_heat_where_the_reference_moves(small: tuple) -> None:
    p, hold, ref = small
    ws = warm_starts(ref, p, duration=9.0, hold_current=hold, lead=1.0, pulse=0.5)
    t = 0.1 * np.arange(90)
    assert set(ws) == {"hold", "cut", "pulses"}
    np.testing.assert_array_equal(ws["hold"], np.full(90, hold))
    # the reference falls at t = 5 s: cut to 0 A from 4 s (1 s ahead) until the edge
    assert np.all(ws["cut"][(t > 4.0 + 1e-9) & (t < 5.0 - 1e-9)] == 0.0)
    assert np.all(ws["cut"][t < 3.9] == hold)
    # it rises at t = 1 s: full heat for at most 0.5 s from 0 s, then hold
    assert np.count_nonzero(ws["pulses"] == p.i_max) == 5
    assert np.all(ws["pulses"][:5] == p.i_max)


def test_multistart_spread_fallback_and_exclusion_rule(small: tuple) -> None:
    """A controller's ratio is taken against the best start that is not its own current."""
    p, hold, ref = small
    duration, window = 9.0, (1.0, 9.0)
    good = tracking_bound(ref, p, duration=duration, window=window, seed=2,
                          settings=BoundSettings(block=5, max_iter=40, max_substep=0.1))
    starts = dict(warm_starts(ref, p, duration=duration, hold_current=hold))
    starts["ctrl"] = good.current  # a "controller" whose current is already good
    one = BoundSettings(block=5, max_iter=1, max_substep=0.1)  # no room to improve a start
    ms = multistart_bound(ref, p, duration=duration, window=window, starts=starts, seed=2,
                          settings=one)
    rmse = {k: b.rmse_mm for k, b in ms.starts.items()}
    assert ms.spread_mm == (min(rmse.values()), max(rmse.values()))
    assert ms.spread_mm[1] > 2 * ms.spread_mm[0]  # the starts really differ
    # with the fallback, every start reports min(optimiser, warm start)
    for b in ms.starts.values():
        assert b.rmse_mm == min(b.optimiser_rmse_mm, b.warm_start_rmse_mm)
    # the controller's own start wins overall (one IPOPT iteration cannot improve it) ...
    assert ms.best()[0] == "ctrl"
    assert ms.starts["ctrl"].rmse_mm == pytest.approx(good.rmse_mm, rel=1e-12)
    # ... but its ratio is taken against the best of the *other* starts, not 1
    name, other = ms.bound_for("ctrl")
    assert name != "ctrl"
    assert other.rmse_mm == min(v for k, v in rmse.items() if k != "ctrl")
    ratio = ms.ratio("ctrl", good.rmse_mm)
    assert ratio == pytest.approx(good.rmse_mm / other.rmse_mm, rel=1e-12)
    assert ratio < 1.0  # and it says the controller is below what the others found
    # a name that is not a start (another controller) is compared with the overall best
    assert ms.bound_for("pid")[0] == "ctrl"
    assert ms.noise_floor_mm == pytest.approx(noise_floor(ref, p, duration=duration,
                                                          window=window), rel=1e-12)
    with pytest.raises(ValueError, match="exclude"):
        ms.best(exclude=tuple(starts))
    # the switch: the optimiser's own answer, however it re-simulates
    raw = tracking_bound(ref, p, duration=duration, window=window, seed=2,
                         warm_start=starts["ctrl"],
                         settings=dataclasses.replace(one, fallback=False))
    assert raw.source == "ipopt"
    assert raw.rmse_mm == raw.optimiser_rmse_mm
    assert raw.rmse_mm == pytest.approx(ms.starts["ctrl"].optimiser_rmse_mm, rel=1e-9)
    assert raw.rmse_mm > ms.starts["ctrl"].rmse_mm  # here it is worse than the kept start
