"""The tracking bound: IPOPT on the smoothed model, re-simulated on the true plant.

A short problem (a 20 s sine over 30 s, metrics over the last 10 s, 0.4 s current blocks)
keeps this file fast (IPOPT needs 130–260 iterations from the best controller's warm start,
hence max_iter 400); the suite's own bounds are checked in ``test_experiments.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from smampc.bound import BoundResult, BoundSettings, tracking_bound
from smampc.experiments import CONTROLLERS, identify_rig, make_controller
from smampc.plant import SmaActuator
from smampc.sim import Sine, Step, simulate_closed_loop

REF = Sine(period=20.0, amplitude=1.5, offset=2.5)
DURATION = 30.0
WINDOW = (20.0, 30.0)


@pytest.fixture(scope="module")
def problem() -> tuple[dict[str, float], dict[str, np.ndarray], BoundResult, object]:
    rig = identify_rig(seed=0)
    rmse: dict[str, float] = {}
    currents: dict[str, np.ndarray] = {}
    for name in CONTROLLERS:
        res = simulate_closed_loop(make_controller(name, rig), SmaActuator(rig.initial_params,
                                   seed=3), REF, duration=DURATION)
        sel = res.time >= WINDOW[0] - 1e-9
        rmse[name] = float(np.sqrt(np.mean(res.error[sel] ** 2)))
        currents[name] = res.current
    best = min(rmse, key=rmse.__getitem__)
    b = tracking_bound(REF, rig.initial_params, duration=DURATION, window=WINDOW,
                       warm_start=currents[best], seed=3,
                       settings=BoundSettings(block=4, max_iter=400))
    return rmse, currents, b, rig


def test_bound_below_every_controller(problem: tuple) -> None:
    rmse, _, b, _ = problem
    assert b.success, b.status
    for name, v in rmse.items():
        assert b.rmse_mm <= v, (name, b.rmse_mm, v)
    # the optimiser really improved on its warm start (a 20 s sine is hard for feedback):
    # measured 0.0905 mm from the adaptive GPC's 0.1409 mm (132 iterations) since the lean
    # adaptive step; 0.5× with the earlier EFRA estimator, whose GPC run was worse
    assert b.source == "ipopt"
    assert b.rmse_mm < 0.8 * b.warm_start_rmse_mm


def test_resimulated_rmse_is_close_to_the_optimiser_objective(problem: tuple) -> None:
    _, _, b, _ = problem
    assert abs(b.rmse_position_mm - b.model_rmse_mm) < 0.006
    assert b.rmse_position_mm == pytest.approx(b.model_rmse_mm, rel=0.35)


def test_bound_current_respects_the_limits_and_replays_step_by_step(problem: tuple) -> None:
    _, _, b, rig = problem
    u = b.current
    assert np.all(u >= 0.0) and np.all(u <= rig.params.i_max)
    # piecewise constant over blocks of 4 samples
    assert np.all(np.diff(u)[np.arange(u.size - 1) % 4 != 3] == 0.0)
    # independent replay: SmaActuator.step one sample at a time, RMSE by hand
    plant = SmaActuator(rig.initial_params, seed=3)
    y = [plant.last.measured]
    for k in range(u.size - 1):
        y.append(plant.step(float(u[k])))
    t = 0.1 * np.arange(u.size)
    sel = t >= WINDOW[0] - 1e-9
    e = REF(t)[sel] - np.array(y)[sel]
    assert b.rmse_mm == pytest.approx(float(np.sqrt(np.mean(e * e))), rel=1e-9)
    assert np.max(b.result.temperature) < rig.params.t_cutoff


def test_failure_is_reported_not_hidden(problem: tuple) -> None:
    _, currents, _, rig = problem
    b = tracking_bound(REF, rig.initial_params, duration=DURATION, window=WINDOW,
                       warm_start=currents["gpc"], seed=3,
                       settings=BoundSettings(block=10, max_iter=1))
    assert not b.success
    assert "Maximum" in b.status
    assert b.summary()["success"] is False


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="hessian"):
        BoundSettings(hessian="bfgs")
    with pytest.raises(ValueError, match="block"):
        BoundSettings(block=0)
    from smampc.plant import SmaParameters

    with pytest.raises(ValueError, match="warm_start"):
        tracking_bound(Step(1.0), SmaParameters(), duration=1.0, warm_start=np.zeros(3))
    with pytest.raises(ValueError, match="window"):
        tracking_bound(Step(1.0), SmaParameters(), duration=1.0, window=(5.0, 6.0))
