"""The sample protocol (reset/step/horizon/track) of Gpc and ConstrainedGpc.

A designed law simulated directly with ``simulate_closed_loop``: the step must be the law of
eq. 41 on the histories it keeps (checked against :meth:`Gpc.increment` on histories built
independently from the raw records, with and without a T filter), keep its limits, hold on a
non-finite measurement, and agree with the QP variant while no constraint is active.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from smampc.gpc import Gpc, t_filter_history
from smampc.gpc.constrained import ConstrainedGpc
from smampc.model import Carima
from smampc.sim import Controller, LinearPlant, Sine, Step, simulate_closed_loop

MODEL = Carima([1.0, -1.5, 0.56], [0.2, 0.1], delay=1, dt=0.1)
TUNING = dict(n1=2, n2=12, nu=4, move_weight=0.5)


def _raw_reference_run(ctrl: Gpc, y: np.ndarray, w: np.ndarray, u0: float,
                       t_filter: list[float] | None) -> np.ndarray:
    """Commands from Gpc.increment on histories rebuilt from the raw records every sample."""
    s = ctrl.settings
    u_prev, du_raw, out = u0, [], []
    for k in range(y.size):
        if t_filter is None:
            y_hist = np.concatenate([y[: k + 1][::-1], np.full(s.n_y_past, y[0])])
            du_hist = np.concatenate([np.array(du_raw[::-1]), np.zeros(s.n_du_past)])
        else:
            y_hist, du_hist = t_filter_history(t_filter, y[: k + 1], np.array(du_raw),
                                               n_y=s.n_y_past, n_du=s.n_du_past)
        du = ctrl.increment(y_hist[: s.n_y_past], du_hist[: s.n_du_past],
                            w[k, s.n1 : s.n2 + 1])
        u = min(max(u_prev + du, ctrl.u_min), ctrl.u_max)
        du_raw.append(u - u_prev)
        u_prev = u
        out.append(u)
    return np.array(out)


@pytest.mark.parametrize("t_filter", [None, [1.0, -0.7]])
def test_step_is_the_law_on_its_histories(rng: np.random.Generator,
                                          t_filter: list[float] | None) -> None:
    ctrl = Gpc(MODEL, **TUNING, t_filter=t_filter, u_min=-1.0, u_max=1.0)
    n = 60
    y = np.cumsum(rng.normal(0.0, 0.05, n)) + 0.3
    w = rng.uniform(0.0, 1.0, (n, ctrl.horizon + 1))
    ctrl.reset(0.2)
    got = np.array([ctrl.step(y[k], w[k]) for k in range(n)])
    ref = _raw_reference_run(ctrl, y, w, 0.2, t_filter)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    assert np.any(got == 1.0) or np.any(got == -1.0)  # the clip was exercised


def test_protocol_and_closed_loop_on_the_model() -> None:
    ctrl = Gpc(MODEL, **TUNING, u_min=0.0, u_max=5.0)
    assert isinstance(ctrl, Controller)
    assert ctrl.horizon == TUNING["n2"]
    plant = LinearPlant(MODEL, i_max=5.0)
    res = simulate_closed_loop(ctrl, plant, Step(1.0, time=1.0), duration=20.0)
    assert abs(res.measured[-1] - 1.0) < 1e-6  # integral action: no offset
    assert np.all((res.current >= 0.0) & (res.current <= 5.0))
    assert "du_law" in res.diagnostics
    # reset() makes a second run identical
    res2 = simulate_closed_loop(ctrl, plant, Step(1.0, time=1.0), duration=20.0)
    np.testing.assert_array_equal(res.current, res2.current)


def test_nonfinite_measurement_holds_and_changes_no_state() -> None:
    ctrl = Gpc(MODEL, **TUNING, u_min=0.0, u_max=2.0)
    w = np.full(ctrl.horizon + 1, 1.0)
    ctrl.reset(0.5)
    for _ in range(5):
        ctrl.step(0.2, w)
    before = (ctrl.u_prev, ctrl._sample.y_past.copy(), ctrl._sample.du_past.copy())
    for bad in (math.nan, math.inf, -math.inf, "x"):
        assert ctrl.step(bad, w) == before[0]  # type: ignore[arg-type]
        assert ctrl.info["measurement_ok"] == 0.0
    assert ctrl.u_prev == before[0]
    np.testing.assert_array_equal(ctrl._sample.y_past, before[1])
    np.testing.assert_array_equal(ctrl._sample.du_past, before[2])


def test_preview_length_and_limits_are_checked() -> None:
    ctrl = Gpc(MODEL, **TUNING)
    with pytest.raises(ValueError, match="w_future has 5 values; 13 are needed"):
        ctrl.step(0.0, np.zeros(5))
    with pytest.raises(ValueError, match="u_max"):
        Gpc(MODEL, **TUNING, u_min=1.0, u_max=0.5)
    with pytest.raises(ValueError, match="u0"):
        ctrl.reset(2.0)  # outside [0, 0.85]


def test_track_records_the_applied_current() -> None:
    a = Gpc(MODEL, **TUNING, u_min=0.0, u_max=2.0)
    w = np.full(a.horizon + 1, 1.0)
    a.reset(0.0)
    u0 = a.step(0.0, w)
    assert u0 > 0.1
    a.track(0.1)  # the plant applied 0.1 A, not u0
    assert a.u_prev == 0.1
    assert a._sample.du_past[0] == pytest.approx(0.1)  # Δu(t−1) is the applied increment
    u1 = a.step(0.05, w)
    assert math.isfinite(u1) and 0.0 <= u1 <= 2.0


def test_constrained_matches_gpc_without_active_constraints_and_keeps_limits() -> None:
    gpc = Gpc(MODEL, **TUNING, u_min=-5.0, u_max=5.0)
    qp = ConstrainedGpc(MODEL, **TUNING, u_min=-5.0, u_max=5.0)
    assert isinstance(qp, Controller) and qp.horizon == TUNING["n2"]
    ref = Sine(period=8.0, amplitude=0.3, offset=0.5)
    r1 = simulate_closed_loop(gpc, LinearPlant(MODEL, i_min=-5.0, i_max=5.0), ref,
                              duration=10.0)
    r2 = simulate_closed_loop(qp, LinearPlant(MODEL, i_min=-5.0, i_max=5.0), ref,
                              duration=10.0)
    np.testing.assert_allclose(r2.current, r1.current, rtol=0, atol=1e-4 * 5.0)
    assert np.all(r2.diagnostics["qp_fallback"] == 0.0)
    # tight limits: the QP plan respects them and the command stays inside
    tight = ConstrainedGpc(MODEL, **TUNING, u_min=0.0, u_max=0.3)
    r3 = simulate_closed_loop(tight, LinearPlant(MODEL, i_max=0.3), Step(2.0, time=0.5),
                              duration=5.0)
    assert np.all((r3.command >= 0.0) & (r3.command <= 0.3))
    assert np.max(r3.command) == pytest.approx(0.3)
