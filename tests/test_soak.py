"""Long runs: a 1e6-step soak of the compiled adaptive GPC behind the Supervisor, and the
thermal worst case (an hour at maximum demand under perturbed convection and ambient).

``SMAMPC_BUDGET=N`` multiplies the soak length. Run with ``-s`` for the figures.
"""

from __future__ import annotations

import dataclasses
import math
import os
import resource
import tracemalloc
from typing import Any

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpcSettings
from smampc.model import Carima
from smampc.plant import SmaActuator, SmaParameters
from smampc.robustness import compiled_adaptive_gpc
from smampc.safety import Supervisor, SupervisorSettings

BUDGET = max(1, int(os.environ.get("SMAMPC_BUDGET", "1")))
DT = 0.1
M0 = Carima([1.0, -0.98, 0.0, 0.0, 0.0, 0.0], [0.2, 0.0, 0.0, 0.0], delay=3, dt=DT)


@pytest.fixture(scope="module")
def compiled(tmp_path_factory: pytest.TempPathFactory) -> Any:
    return compiled_adaptive_gpc(M0, AdaptiveGpcSettings(), work_dir=tmp_path_factory.mktemp("c"))


def test_soak_one_million_steps(compiled: Any) -> None:
    """Rest, tracking and fault phases in 1e6 steps: finite, in limits, D > 0, θ finite, flat."""
    n_total = 1_000_000 * BUDGET
    man = compiled.manifest
    sl_d, sl_th = man.slice_of("x", "D"), man.slice_of("x", "theta")
    u_max = float(compiled.p[man.slice_of("p", "u_max")][0])
    sup = Supervisor()
    sup.reset(t=-DT)
    rng = np.random.default_rng(7)
    noise = rng.standard_normal(n_total) * 0.003
    w = np.full(man.nw, 2.0)
    y_true = 1.0
    bad = 0
    d_min = math.inf
    phase_len = 20_000
    tracemalloc.start()
    rss = []
    snap0 = None
    for k in range(n_total):
        phase = (k // phase_len) % 3  # 0 rest, 1 tracking, 2 faults
        if k % phase_len == 0:
            if phase == 1:
                w[:] = 1.0 + 3.0 * rng.random()
            if sup.fault_latched:
                sup.rearm()
            if compiled.get("x", "fault")[0] > 0.5:
                x = compiled.x
                x[man.slice_of("x", "fault")] = 0.0
                x[man.slice_of("x", "reject_run")] = 0.0
                compiled.set_x(x)
        if phase == 0:
            y = 1.0  # at rest, no excitation: the RLS windup case
            w[:] = 1.0
        elif phase == 1:
            y = y_true + noise[k]
        else:
            y = math.nan if k % 97 < 3 else (12.0 if k % 89 == 0 else y_true + noise[k])
        t = k * DT
        chk = sup.check_measurement(y, t)
        req = compiled.step(y, w) if chk.usable else sup.last_command
        u = sup.condition(req, t)
        if not (math.isfinite(u) and 0.0 <= u <= u_max and 0.0 <= req <= u_max):
            bad += 1
        y_true += 0.1 * (8.0 * u - y_true)
        if k % 1000 == 0:
            x = compiled.x
            d = x[sl_d]
            d_min = min(d_min, float(d.min()))
            if not (np.all(d > 0.0) and np.all(np.isfinite(x[sl_th])) and np.all(np.isfinite(x))):
                bad += 1
        if k == n_total // 2:  # the bounded event log (1000 events) is full long before
            snap0 = tracemalloc.take_snapshot()
            rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    snap1 = tracemalloc.take_snapshot()
    tracemalloc.stop()
    rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    assert snap0 is not None
    growth = sum(s.size_diff for s in snap1.compare_to(snap0, "filename"))
    print(f"\nsoak: {n_total} steps, {bad} invariant violations, min D {d_min:.3g}, "
          f"python heap growth {growth} B over the second half, max RSS {rss[0]} → {rss[-1]} kB, "
          f"{sup.counters.faults} faults latched, {sup.counters.rejected} samples rejected")
    assert bad == 0
    assert growth < 50_000  # nothing grows once the bounded event log is full
    assert rss[-1] - rss[0] < 20_000


@pytest.mark.parametrize("h_scale", [0.5, 1.0, 1.5])
@pytest.mark.parametrize("t_amb", [10.0, 40.0])
def test_thermal_worst_case_one_hour_at_maximum_demand(h_scale: float, t_amb: float) -> None:
    """Maximum demand (u_max requested every sample: the bound of any controller's request,
    e.g. a reference far above the stroke) for 3600 s. Sensor rejections can only lower the
    current, so the supervisor is driven without them (the worst case).

    Measured (plant of this repository): the nominal thermal model keeps the wire below the
    trip for h_scale ≥ 1 (≤ 110.8 °C at 40 °C) but NOT at h_scale = 0.5 (the plant's own
    120 °C guard trips at every ambient). Remedy, tested here: a model built from the
    perturbed parameters, or one conservative model for the worst case (h_scale 0.5, 40 °C)
    used for every wire.
    """
    nominal = SmaParameters()
    wire = dataclasses.replace(nominal, h_scale=h_scale, t_amb=t_amb)
    worst = dataclasses.replace(nominal, h_scale=0.5, t_amb=40.0)
    n = 36_000
    out = {}
    for label, model_params in (("nominal", nominal), ("own", wire), ("worst-case", worst)):
        sup = Supervisor(SupervisorSettings.from_parameters(model_params))
        sup.reset(t=-DT)
        u = np.array([sup.condition(nominal.i_max, k * DT) for k in range(n)])
        plant = SmaActuator(wire, seed=0)
        traj = plant.simulate(u)
        out[label] = (float(np.max(traj.temperature)), plant.guard_trips, float(u.mean()))
    print(f"\nh_scale={h_scale}, t_amb={t_amb}: " + ", ".join(
        f"{k} model Tmax {v[0]:.1f} °C, guard trips {v[1]}, mean current {v[2]:.3f} A"
        for k, v in out.items()))
    for label in ("own", "worst-case"):
        assert out[label][0] < 120.0 and out[label][1] == 0, label
    if h_scale >= 1.0:
        assert out["nominal"][0] < 120.0 and out["nominal"][1] == 0
