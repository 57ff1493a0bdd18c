"""The real job: identify the simulated SMA wire (na = 5, nb = 4, d = 3, Ts = 0.1 s).

Excitation. A PRBS literally centred on the hold current (0.45 ± 0.2 A) keeps the wire above
Af: it never extends, the record carries no information, and the long high runs trip the
overheat guard (first test). The PRBS used below has levels 0.20 A and 0.40 A (bias 0.30 A):
the upper level is the low end of the hold range (steady state just above Af(σ) ≈ 77 °C), the
lower one settles below Mf(σ) ≈ 41 °C, so long runs sweep the whole hysteresis band; bits of
4 s (clock 40) are needed because the wire only moves after a 2–6 s thermal dead time.

Floor. A linear ARX model of a hysteretic wire cannot free-run-simulate it; what GPC needs is
the prediction over its horizon (N2 = 20 samples = 2 s). The floor is therefore that the
model's 20-step-ahead validation fit beats the persistence predictor ``ŷ(t+20) = y(t)`` — the
fit of "assume nothing changes", the minimum for a model to be of any use to the controller —
by at least 5 NRMSE points (measured: ≈ 86 % against ≈ 75 %).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("smampc.plant")

from smampc.identification import (
    ArxIdentifier,
    arx_regression,
    batch_arx,
    nrmse_fit,
    prbs,
    predict_arx,
)
from smampc.plant import SmaActuator

DT, NA, NB, D, N2 = 0.1, 5, 4, 3, 20
N_WARM, N_ID, N_VAL = 300, 4000, 2000


def _fit_k(y: np.ndarray, pred: np.ndarray) -> float:
    ok = ~np.isnan(pred)
    return nrmse_fit(y[ok], pred[ok])


def _persistence(y: np.ndarray, k: int) -> np.ndarray:
    p = np.full_like(y, np.nan)
    p[k:] = y[:-k]
    return p


@pytest.fixture(scope="module")
def record() -> dict[str, np.ndarray]:
    u = prbs(N_ID + N_VAL, bias=0.30, amplitude=0.10, i_max=0.85, clock=40, order=9, seed=17)
    tr = SmaActuator(seed=1).simulate(np.concatenate([np.full(N_WARM, 0.30), u]), dt=DT)
    y = tr.measured[N_WARM:-1]  # y(t) measured before u(t) is applied
    cur = tr.current[N_WARM:]
    assert tr.guard_trips == 0
    return {"u": cur, "y": y}


def test_literal_hold_current_prbs_carries_no_information() -> None:
    u = prbs(2000, bias=0.45, amplitude=0.2, clock=5, order=9, seed=17)
    tr = SmaActuator(seed=1).simulate(np.concatenate([np.full(N_WARM, 0.45), u]), dt=DT)
    y = tr.measured[N_WARM:]
    assert np.ptp(y) < 0.1  # mm, of a 5 mm stroke: the wire stays contracted
    assert tr.guard_trips > 0


def test_identify_wire_batch_and_recursive(record: dict[str, np.ndarray]) -> None:
    u, y = record["u"], record["y"]
    ui, yi, uv, yv = u[:N_ID], y[:N_ID], u[N_ID:], y[N_ID:]
    assert np.ptp(yi) > 4.5  # the record sweeps the stroke
    fit = batch_arx(ui, yi, NA, NB, delay=D, dt=DT)
    models = {"batch": fit.model}
    # recursive, λ = 1 and no nets: least squares again (vague prior p0 = 1e6)
    rls = ArxIdentifier(NA, NB, delay=D, dt=DT, forgetting=1.0, p0=1e6, safety=None)
    # recursive with the SMA safety nets (EFRA, dead zone, freeze, gain box, rejection)
    sma = ArxIdentifier(NA, NB, delay=D, dt=DT, forgetting=0.995, p0=100.0)
    for ut, yt in zip(ui, yi, strict=True):
        rls.update(ut, yt)
        sma.update(ut, yt)
    models["rls"] = rls.model
    models["rls+nets"] = sma.model
    assert np.allclose(rls.theta, fit.theta, rtol=1e-4, atol=1e-6)
    p_fit = _fit_k(yv, _persistence(yv, N2))
    print(f"\nwire, validation {N_VAL * DT:.0f} s: persistence {N2}-step fit {p_fit:.1f} %")
    for name, m in models.items():
        f20 = _fit_k(yv, predict_arx(m, uv, yv, horizon=N2))
        f1 = _fit_k(yv, predict_arx(m, uv, yv, horizon=1))
        print(
            f"  {name:9s} {N2}-step fit {f20:.1f} %, 1-step fit {f1:.2f} %, "
            f"DC gain {m.dc_gain:.3f} mm/A, max|pole| {np.abs(m.poles).max():.3f}"
        )
        assert f20 > p_fit + 5.0
        assert f1 > _fit_k(yv, _persistence(yv, 1))
    c = sma.estimator_counters
    print(
        f"  nets: applied {c.applied}, dead zone {c.dead_zone}, frozen {c.frozen}, "
        f"projected {c.projected}, rejected {c.rejected}"
    )
    assert c.rejected == 0 and c.unstable == 0
    g = models["rls+nets"].dc_gain
    assert 0.5 * (1 - 1e-9) <= g <= 500.0 * (1 + 1e-9)  # the gain box held


def test_heating_and_cooling_gains_differ(record: dict[str, np.ndarray]) -> None:
    """Local gain while heating vs while cooling.

    Batch fits on the heating rows (u(t−1−d) at the high level) and the cooling rows, and the
    tracking estimate (UD RLS, λ = 0.98, the adaptive loop's view) at the end of each level:
    its 2-s step response g_20 is larger while heating. Physics: the local thermal gain
    ∂T/∂I = 2 I R/(h A) is twice as large at 0.40 A as at 0.20 A, and after a reversal to
    cooling the wire must first cross the hysteresis gap (Af → Ms) before it moves.
    """
    u, y = record["u"], record["y"]
    _, _, t = arx_regression(u, y, NA, NB, delay=D)
    high = u[t - 1 - D] > 0.30
    out = {}
    for name, w in (("heating", high), ("cooling", ~high)):
        f = batch_arx(u, y, NA, NB, delay=D, dt=DT, weights=w.astype(float))
        th = f.theta
        x, z = 1 + th[:NA].sum(), th[NA:].sum()
        grad = np.concatenate([np.full(NA, -z / x**2), np.full(NB, 1 / x)])
        out[name] = (f.model.dc_gain, float(np.sqrt(grad @ f.covariance @ grad)))
    track = ArxIdentifier(NA, NB, delay=D, dt=DT, forgetting=0.98, p0=100.0, safety=None)
    ends = set(np.nonzero(np.diff(u))[0].tolist())  # last sample of each PRBS level
    g_heat, g_cool = [], []
    for k in range(u.shape[0]):
        track.update(u[k], y[k])
        if k in ends and k > 400:
            g = track.model.step_response(N2 + 1)[N2]
            (g_heat if u[k] > 0.30 else g_cool).append(g)
    mh, mc = float(np.median(g_heat)), float(np.median(g_cool))
    print(
        f"\nbatch DC gain heating {out['heating'][0]:.3f} ± {out['heating'][1]:.3f} mm/A, "
        f"cooling {out['cooling'][0]:.3f} ± {out['cooling'][1]:.3f} mm/A"
    )
    print(
        f"tracking RLS 2-s step response: heating median {mh:.3f} mm/A "
        f"({len(g_heat)} levels), cooling median {mc:.3f} mm/A ({len(g_cool)})"
    )
    assert mh > 1.2 * mc > 0.0
