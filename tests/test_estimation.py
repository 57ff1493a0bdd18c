"""The wire's state estimator (EKF) and the grey-box fit of its lot parameters.

The estimator is compared with the simulated wire's true state (which only the test reads),
the fit with a lot-varied wire whose parameters are known, and the refusal with a record the
model cannot explain. Every wire has the simulator's default kinetics (return-point memory)
unless a test says otherwise (the Duhem wire: model mismatch).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os

import numpy as np
import pytest

from smampc.estimation import (
    LOT_NAMES,
    MAX_FIT_RMSE,
    EkfSettings,
    ExtendedKalmanFilter,
    PoorFitError,
    fit_lot,
    identification_current,
    run_identification,
)
from smampc.estimation._model import empty_memory, wire_model
from smampc.experiments import settle_current
from smampc.plant import SmaActuator, SmaParameters


def _held_wire(params: SmaParameters, seed: int) -> tuple[SmaActuator, float]:
    """A plant settled (150 s) at the current that holds it at 2.5 mm, and that current.

    Settled: a wire still creeping at the start of the record biases the output-error fit
    along the direction it hardly determines (a common offset of shift and ambient).
    """
    p, i0 = _settled(params)
    return SmaActuator(p, seed=seed), i0


@functools.lru_cache(maxsize=8)
def _settled(params: SmaParameters) -> tuple[SmaParameters, float]:
    i0, state = settle_current(params, 2.5, settle_time=150.0)
    return dataclasses.replace(params, initial_temperature=float(state[0]),
                               initial_martensite=float(state[1])), i0


@pytest.fixture(scope="module")
def nominal_record() -> dict[str, object]:
    plant, i0 = _held_wire(SmaParameters(), seed=3)
    u = identification_current(i0)
    y, temp, xi = [], [], []
    for v in u:
        y.append(plant.step(float(v)))
        temp.append(plant.last.temperature)
        xi.append(plant.last.martensite)
    return {"u": u, "y": np.array(y), "T": np.array(temp), "xi": np.array(xi), "i0": i0,
            "y0": float(plant.last.measured)}


def test_ekf_tracks_the_true_state(nominal_record):
    """Heat pulses and free cooling from the hold state: the estimate follows T and ξ."""
    rec = nominal_record
    u, y = rec["u"], rec["y"]
    ekf = ExtendedKalmanFilter()
    # the wire is at the hold current before the record: start from the first reading
    ekf.start(float(y[0]), rec["i0"])
    est = [ekf.x.copy()]
    for k in range(1, len(u)):
        ekf.predict(float(u[k]))
        ekf.update(float(y[k]))
        est.append(ekf.x.copy())
    est = np.array(est)
    err_t = est[:, 0] - rec["T"]
    err_xi = est[:, 1] - rec["xi"]
    assert np.sqrt(np.mean(err_xi**2)) < 0.01
    # T is observable through ξ inside the band only; outside it the model propagates it
    assert np.sqrt(np.mean(err_t**2)) < 3.0
    assert np.max(np.abs(err_t)) < 8.0
    assert not ekf.diverged
    assert 0.1 < ekf.nis < 10.0


def test_predictor_has_the_wires_return_point_memory():
    """Open loop from the hold state, nominal parameters: the predictor with memory follows
    the simulated wire (heat pulse, dead band after the reversal, cooling, minor loops of a
    dither) to the sensor's size; the memoryless (Duhem) predictor ratchets away from it."""
    plant, i0 = _held_wire(SmaParameters(), seed=0)
    u = np.r_[np.full(10, 0.5), np.full(40, 0.0), np.full(60, i0),
              np.tile(np.r_[np.full(5, i0 + 0.03), np.full(5, i0 - 0.03)], 8)]
    true_pos = []
    for v in u:
        plant.step(float(v))
        true_pos.append(plant.last.position)
    true_pos = np.array(true_pos)
    x0 = np.array([plant.params.initial_temperature, plant.params.initial_martensite])
    errors = {}
    for kinetics in ("memory", "duhem"):
        m = wire_model(len(u), hysteresis=kinetics)
        pos, _ = m.rollout(x0, empty_memory(8), u.reshape(1, -1), [1.0, 0.0, 25.0])
        errors[kinetics] = np.abs(np.asarray(pos).ravel() - true_pos)
    assert errors["memory"].max() < 0.01, errors["memory"].max()
    assert errors["duhem"].max() > 0.1, errors["duhem"].max()


def test_ekf_memory_follows_the_wire_through_minor_loops():
    """A dither about the hold current: the EKF's stack records the reversals and closes the
    loops (its depth stays bounded), and the estimate stays on the wire."""
    plant, i0 = _held_wire(SmaParameters(), seed=4)
    ekf = ExtendedKalmanFilter()
    ekf.start(plant.last.measured, i0)
    u = np.r_[np.full(10, i0 + 0.1), np.full(30, 0.0), np.full(20, i0),
              np.tile(np.r_[np.full(4, i0 + 0.04), np.full(4, i0 - 0.04)], 10)]
    depths, err = [], []
    for v in u:
        y = plant.step(float(v))
        ekf.predict(float(v))
        ekf.update(y)
        depths.append(ekf.memory[1])
        err.append(ekf.x[1] - plant.last.martensite)
    assert max(depths) >= 2  # reversals were stored
    assert max(depths) <= 8
    assert np.sqrt(np.mean(np.square(err))) < 0.01
    assert not ekf.diverged


def test_ekf_start_from_hold_current():
    """Start-up: ξ from the reading, T the temperature the hold current keeps."""
    plant, i0 = _held_wire(SmaParameters(), seed=0)
    ekf = ExtendedKalmanFilter()
    ekf.start(plant.last.measured, i0)
    assert ekf.x[0] == pytest.approx(plant.last.temperature, abs=1.5)
    assert ekf.x[1] == pytest.approx(plant.last.martensite, abs=0.01)
    with pytest.raises(ValueError, match="hold_current"):
        ekf.start(2.5, -1.0)
    with pytest.raises(ValueError, match="y="):
        ekf.start(math.nan, i0)


def test_ekf_gate_and_divergence():
    """A spike is gated (the estimate does not move); a run of them flags divergence."""
    plant, i0 = _held_wire(SmaParameters(), seed=0)
    s = EkfSettings(gate_limit=3)
    ekf = ExtendedKalmanFilter(settings=s)
    y = plant.last.measured
    ekf.start(y, i0)
    for _ in range(5):
        ekf.predict(i0)
        assert ekf.update(plant.step(i0))
    x_before = ekf.x.copy()
    ekf.predict(i0)
    assert not ekf.update(plant.step(i0) + 4.0)
    assert abs(ekf.x[1] - x_before[1]) < 1e-3
    assert not ekf.diverged
    for _ in range(2):
        ekf.predict(i0)
        ekf.update(plant.step(i0) + 4.0)
    assert ekf.diverged
    # a consistent filter's NIS (mean ≈ 1) against a wrongly small R: divergence by NIS
    ekf2 = ExtendedKalmanFilter(settings=EkfSettings(r=1e-9, q_temperature=1e-3,
                                                     q_martensite=1e-6, window=10))
    plant2, _ = _held_wire(SmaParameters(), seed=1)
    ekf2.start(plant2.last.measured, i0)
    for _ in range(30):
        ekf2.predict(i0)
        ekf2.update(plant2.step(i0))
    assert ekf2.nis > ekf2.settings.nis_limit
    assert ekf2.diverged


def test_ekf_settings_are_validated():
    with pytest.raises(ValueError, match="gate"):
        EkfSettings(gate=0.0)
    with pytest.raises(ValueError, match="nis_limit"):
        EkfSettings(nis_limit=0.5)
    with pytest.raises(ValueError, match="theta"):
        ExtendedKalmanFilter(theta=[1.0, 0.0])


def test_compiled_predictor_equals_the_vm():
    """The C-compiled rollout gives the CasADi VM's numbers (same operations)."""
    from smampc.estimation._model import compiled, compiler_available

    if not compiler_available():
        if os.environ.get("SMAMPC_REQUIRE_ALL") == "1":
            pytest.fail("no C compiler (SMAMPC_REQUIRE_ALL=1 turns this skip into a failure)")
        pytest.skip("no C compiler")
    m = wire_model(10)
    c = compiled(m.rollout)
    x0 = np.array([71.6, 0.5])
    u = np.linspace(0.0, 0.85, 10).reshape(1, 10)
    th = np.array([1.0, 0.0, 25.0])
    m0 = m.empty_memory()
    a = np.asarray(m.rollout(x0, m0, u, th)[0])
    b = np.asarray(c(x0, m0, u, th)[0])
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------------- grey box
LOT_WIRE = {"h_scale": 0.75, "a_s": 71.0, "a_f": 81.0, "m_s": 55.0, "m_f": 45.0,
            "t_amb": 28.0}


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("lot", ["nominal", "varied"])
def test_greybox_recovers_the_wire(lot, seed):
    """Known parameters of a nominal and a lot-varied wire (both with return-point memory)
    lie within 3 reported standard deviations, for three noise seeds."""
    params = SmaParameters(**LOT_WIRE) if lot == "varied" else SmaParameters()
    plant, i0 = _held_wire(params, seed=seed)
    u, y = run_identification(plant.step, i0)
    fit = fit_lot(u, y, i0).require()
    truth = np.array([params.h_scale, params.a_s - 68.0, params.t_amb])
    z = np.abs(fit.theta - truth) / fit.std
    assert np.all(z < 3.0), dict(zip(LOT_NAMES, z, strict=True))
    # the residual is the sensor's (≈ 6 µm), far below the refusal threshold
    assert fit.rmse < 0.008
    assert fit.rmse < MAX_FIT_RMSE
    # h_scale is determined to a few per cent
    assert fit.std[0] < 0.05
    if lot == "varied":
        assert abs(fit.theta[0] - 1.0) > 5 * fit.std[0]  # it moved far from the nominal 1
    # shift and ambient are nearly collinear in a position record; their difference (the
    # band's distance above ambient) is well determined
    d = np.array([0.0, 1.0, -1.0])
    assert math.sqrt(d @ fit.covariance @ d) < 1.5
    assert abs(d @ (fit.theta - truth)) < 3 * math.sqrt(d @ fit.covariance @ d) + 0.5


def test_greybox_on_a_wire_not_yet_settled():
    """Held 30 s instead of 150 s before the record (as ``smampc reproduce --quick`` does):
    the wire still creeps at the start; the fitted start-temperature offset explains it and
    the lot parameters stay within their uncertainty (a fit from the hold balance alone put
    the shift on its bound and was refused)."""
    params = SmaParameters()
    i0, state = settle_current(params, 2.5, settle_time=30.0)
    p = dataclasses.replace(params, initial_temperature=float(state[0]),
                            initial_martensite=float(state[1]))
    plant = SmaActuator(p, seed=0)
    u, y = run_identification(plant.step, i0)
    fit = fit_lot(u, y, i0).require()
    truth = np.array([1.0, 0.0, 25.0])
    assert np.all(np.abs(fit.theta - truth) < 3.0 * fit.std)
    assert fit.rmse < 0.008
    assert fit.start_offset < 0.0  # below the balance: still heating up


def test_greybox_under_model_mismatch_duhem_wire():
    """A wire with the other kinetics (bare Duhem, which ratchets): the memory model still
    fits it below the refusal threshold, with a residual above the sensor's (the mismatch
    shows) and an uncertainty, inflated by that residual, that covers the truth."""
    plant, i0 = _held_wire(SmaParameters(hysteresis="duhem"), seed=0)
    u, y = run_identification(plant.step, i0)
    fit = fit_lot(u, y, i0).require()
    assert 0.008 < fit.rmse < MAX_FIT_RMSE
    truth = np.array([1.0, 0.0, 25.0])
    assert np.all(np.abs(fit.theta - truth) < 3.0 * fit.std)


def test_greybox_refuses_a_poor_fit(nominal_record):
    """A record the model cannot explain (a drifting sensor) raises PoorFitError."""
    rec = nominal_record
    u, y = rec["u"], rec["y"]
    t = 0.1 * np.arange(len(y))
    y_bad = y + 0.15 * np.sin(2 * np.pi * t / 7.0)
    fit = fit_lot(u, y_bad, rec["i0"])
    assert fit.rmse > MAX_FIT_RMSE
    with pytest.raises(PoorFitError, match="residual RMS"):
        fit.require()
    # the clean record of the same wire passes
    assert fit_lot(u, y, rec["i0"]).require().rmse < 0.012
    with pytest.raises(ValueError, match="same length"):
        fit_lot(u[:5], y[:5], rec["i0"])


def test_rollout_sensitivities_equal_the_recursion_and_finite_differences():
    """``rollout_sens`` (one CasADi call) gives the forward recursion over ``rollout_jac``'s
    stage linearisations, and the finite differences of the rollout where no reversal is
    near (a heating plan from the hold state)."""
    n = 12
    m = wire_model(n)
    x0 = np.array([71.6, 0.5])
    m0 = m.empty_memory()
    th = np.array([1.0, 0.0, 25.0])
    u = np.linspace(0.40, 0.55, n)
    temp, pos, j_pos, j_t = (np.asarray(v)
                             for v in m.rollout_sens(x0, m0, u.reshape(1, n), th))
    xs, am, bm, pm, cm = (np.asarray(v) for v in m.rollout_jac(x0, m0, u.reshape(1, n), th))
    np.testing.assert_allclose(temp.ravel(), xs[0], rtol=0, atol=1e-12)
    sens = np.zeros((2, n))
    ref_pos, ref_t = np.zeros((n, n)), np.zeros((n, n))
    for j in range(n):
        sens = am[:, j].reshape(2, 2, order="F") @ sens
        sens[:, j] = bm[:, j]
        ref_pos[j] = cm[:, j] @ sens
        ref_t[j] = sens[0]
    np.testing.assert_allclose(j_pos, ref_pos, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(j_t, ref_t, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pos.ravel(), pm.ravel(), rtol=0, atol=1e-12)
    h = 1e-6
    for i in (0, 5):
        du = np.zeros(n)
        du[i] = h
        p_hi, t_hi = (np.asarray(v).ravel() for v in m.rollout(x0, m0, (u + du).reshape(1, n), th))
        p_lo, t_lo = (np.asarray(v).ravel() for v in m.rollout(x0, m0, (u - du).reshape(1, n), th))
        np.testing.assert_allclose((p_hi - p_lo) / (2 * h), j_pos[:, i], rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose((t_hi - t_lo) / (2 * h), j_t[:, i], rtol=1e-4, atol=1e-4)
