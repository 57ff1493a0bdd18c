"""Return-point memory and wiping-out of the simulated wire (``hysteresis="memory"``).

Each property is checked on the memory model and, where it is the artefact the memory removes,
shown to fail on the bare Duhem kinetics (``hysteresis="duhem"``), so the tests can fail.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from smampc.plant import SmaActuator, SmaParameters
from smampc.plant import _integrator as integ
from smampc.plant import physics as ph
from smampc.plant import validation as V

MEMORY = SmaParameters()
DUHEM = SmaParameters(hysteresis="duhem")


def test_memory_is_the_default() -> None:
    assert SmaParameters().hysteresis == "memory"
    assert SmaParameters().memory_depth == 8


@pytest.mark.parametrize(("amplitude", "period"), [(0.02, 0.4), (0.05, 2.0)])
def test_constant_power_dither_does_not_ratchet(amplitude: float, period: float) -> None:
    first, drift = V.dither_drift(MEMORY, amplitude, period, duration=20.0)
    assert abs(drift) <= 0.05
    assert abs(first) > 0.01  # the first period does move the wire: the dither is not trivial
    _, drift_duhem = V.dither_drift(DUHEM, amplitude, period, duration=20.0)
    assert drift_duhem > 0.5  # the Duhem wire creeps through the band


def test_return_point_memory_and_wiping_out() -> None:
    ex = V.return_point_excursion(MEMORY)
    assert ex["cooling_dxi"] >= 0.2  # the excursion transforms ...
    assert abs(ex["cooling_dx_mm"]) > 1.0  # ... and moves the wire
    assert ex["return_error"] <= 1e-3
    assert ex["wipe_error"] <= 2e-3
    assert ex["inside_error"] <= 1e-4
    duhem = V.return_point_excursion(DUHEM)
    assert duhem["return_error"] > 1e-2 and duhem["wipe_error"] > 1e-2


def test_reheating_follows_the_scaled_branch_closed_form() -> None:
    """ξ(θ) = ξ_t + s (f_h(θ) − f_h(θ_t)), s through the reversal r and its target t."""
    act = SmaActuator(MEMORY, seed=0)
    tt = MEMORY.transformation_temperatures()
    while act.last.temperature < 0.5 * (tt["a_s"] + tt["a_f"]):
        act.step(0.6, 0.005)
    while act.last.temperature > tt["m_s"] - 3.0:
        act.step(0.0, 0.005)
    rows = []
    while act.last.temperature < tt["a_s"] + 3.0:
        act.step(0.6, 0.005)
        rows.append((act.last.temperature, act.last.martensite))
    mem = act.memory
    assert mem.direction == 1.0 and mem.depth == 2.0
    (th_r, _, xi_r, _), (th_t, _, xi_t, _) = mem.points[0], mem.points[1]
    pv = MEMORY.physics_values()
    shift = (MEMORY.stress - MEMORY.sigma_ref) / MEMORY.c_a

    def fh(theta: float) -> float:
        return float(ph.major_heating(ph.FLOAT_OPS, pv, theta, branch="logistic")[0])

    s = (xi_r - xi_t) / (fh(th_r) - fh(th_t))
    err = max(abs(xi - (xi_t + s * (fh(t - shift) - fh(th_t)))) for t, xi in rows[5:])
    assert err < 1e-5


def test_memory_state_is_exposed_bounded_and_deterministic() -> None:
    rng = np.random.default_rng(5)
    u = np.repeat(rng.uniform(0.0, 0.6, 120), 5)
    a, b = SmaActuator(MEMORY, seed=3), SmaActuator(MEMORY, seed=3)
    tr = a.simulate(u)
    for v in u:
        b.step(float(v))
    assert np.all((tr.memory_depth >= 0) & (tr.memory_depth <= MEMORY.memory_depth))
    assert tr.memory_depth.max() >= 2
    assert set(np.unique(tr.direction)) <= {-1.0, 1.0}
    assert tr.reversals.shape == (u.size + 1, MEMORY.memory_depth, 4)
    assert a.memory == b.memory == a.last.memory
    assert a.last.temperature == b.last.temperature
    used = tr.reversals[-1, : tr.memory_depth[-1]]
    assert np.all((used[:, 2] >= 0.0) & (used[:, 2] <= 1.0))
    a.reset()
    assert a.memory.depth == 0.0 and a.memory.direction == 1.0


def test_python_floats_and_casadi_interval_agree_with_memory() -> None:
    z = integ.initial_state(MEMORY)
    fn = integ.interval_function(MEMORY)
    pv = integ.parameter_vector(MEMORY)
    zc = z.copy()
    zp = [float(v) for v in z]
    depth = 0.0
    for v in [0.8] * 14 + [0.0] * 30 + [0.5] * 8 + [0.0] * 5 + [0.6] * 10:
        zc = fn(zc, v, MEMORY.dt, pv)[0].full().ravel()
        zp = integ.python_interval(MEMORY, zp, v, MEMORY.dt)
        depth = max(depth, zc[integ.I_MEMORY + 1])
    assert depth >= 2
    np.testing.assert_allclose(zc, np.array(zp), rtol=1e-12, atol=1e-12)


def test_full_stack_drops_the_oldest_reversal() -> None:
    p = dataclasses.replace(MEMORY, memory_depth=2)
    act = SmaActuator(p, seed=0)
    act.simulate(np.full(12, 0.8))
    act.simulate(np.zeros(40))
    act.simulate(np.full(6, 0.5))
    act.simulate(np.zeros(10))  # a third reversal: the stack holds two
    assert act.memory.depth == 2.0
    assert act.memory.direction == -1.0


@pytest.mark.parametrize(("field", "value"), [("hysteresis", "preisach"), ("memory_depth", 1),
                                              ("memory_depth", 64)])
def test_invalid_memory_settings_raise(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        SmaParameters(**{field: value})  # type: ignore[arg-type]
