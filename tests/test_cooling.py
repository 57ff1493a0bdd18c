"""The online cooling estimate: one-sided, frozen when in doubt, and the envelope it protects."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpcSettings, default_start_model
from smampc.pid import design_pid
from smampc.plant import SmaActuator, SmaParameters
from smampc.safety import CoolingEstimator, CoolingLimits, Protection, ThermalModel
from smampc.safety.protection import thermal_advance

TRIP = 120.0


def _pid(cooling: CoolingEstimator | None) -> tuple[object, Protection]:
    design = design_pid(default_start_model(AdaptiveGpcSettings()), method="ms", ms_target=1.5)
    prot = Protection(ThermalModel.sma_default(), dt=0.1, cooling=cooling)
    pid = design.pid(protection=prot)
    pid.reset(0.0)
    return pid, prot


def test_prior_is_the_worst_case_and_limits_are_validated() -> None:
    est = CoolingEstimator()
    b = est.bounds
    assert not b.learned and b.h_scale_low == pytest.approx(0.5) and b.ambient_high == 40.0
    with pytest.raises(ValueError, match="t_band_high"):
        CoolingLimits(t_band_high=30.0)
    # untrusted or non-finite samples never teach it anything
    for _ in range(600):
        est.update(0.6, 2.5 + 0.01 * (_ % 2), 0.1, trusted=False)
        est.update(math.nan, 2.5, 0.1)
    assert not est.bounds.learned


@pytest.mark.parametrize(("h_scale", "ambient"), [(0.5, 40.0), (1.0, 25.0), (1.5, 10.0)])
def test_learned_model_is_hotter_than_the_wire_at_its_hold(h_scale: float, ambient: float) -> None:
    """One-sided: after learning in band, the estimate's model at the hold current is at or
    above the wire's temperature (it never allows more than proven). The loop holds the band
    with the nominal model (the worst-case prior alone keeps a wire that needs more than
    ≈ 0.30 A out of the band); the estimate observes the same samples."""
    est = CoolingEstimator()
    pid, prot = _pid(None)
    plant = SmaActuator(SmaParameters(h_scale=h_scale, t_amb=ambient, t_cutoff=400.0), seed=4)
    y = plant.last.measured
    us, temps = [], []
    for _ in range(900):
        u_prev = prot.u
        u = pid.step(y, np.array([2.5]))  # type: ignore[attr-defined]
        y = plant.step(u)
        est.update(u_prev, y, 0.1)
        us.append(u)
        temps.append(plant.last.temperature)
    # the heat balance is linear in I²: compare means over the last 20 s (the loop may cycle)
    u_hold = math.sqrt(float(np.mean(np.square(us[-200:]))))
    assert est.bounds.in_band_time >= 60.0  # the loop held the band: data were offered
    # (on these wires the band's honest width and the 10–40 °C ambient range leave the bound
    # below the worst-case prior: h_scale ≥ 0.2–0.35 proven at holds of 0.2–0.3 A)
    model = est.model()
    t_model = thermal_advance(model, model.t_amb, u_hold, math.inf)
    assert t_model >= float(np.mean(temps[-200:]))
    # and the learned convection bound is below the wire's (h 60–67 at the band × h_scale)
    assert est.bounds.h_scale_low <= h_scale * 67.0 / 60.0


def test_a_hold_that_proves_strong_cooling_is_learned_and_forgotten() -> None:
    """0.42 A for 40 s inside the band proves G' ≥ (∫I²R'_A − slack)/(W (85 − 10 °C))."""
    est = CoolingEstimator()
    lim = est.limits
    for k in range(400):
        b = est.update(0.42, 2.5 + 0.01 * (k % 2), 0.1)
    seg = 39.9  # the first interval enters the band and is not counted
    expect = (0.42 ** 2 * lim.resistance_low * seg - lim.slack) / (seg * 75.0)
    assert b.learned and b.conductance == pytest.approx(expect, rel=1e-9)
    assert b.ambient_high == lim.t_amb_min
    for _ in range(6000):  # 10 min out of the band: the proof fades toward the prior
        b = est.update(0.0, 0.0, 0.1)
    even = lim.conductance_even
    assert b.conductance < even + 0.37 * (expect - even)


def test_stuck_sensor_mid_band_teaches_nothing() -> None:
    """A wiper stuck at 2.5 mm must not prove 'strong cooling': the learning is frozen."""
    est = CoolingEstimator()
    for _ in range(900):
        est.update(0.6, 2.5, 0.1)
    assert not est.bounds.learned


# (the envelope at maximum demand after learning: tests/test_cooling_learning.py)
