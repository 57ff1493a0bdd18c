"""Long runs: a 1e6-step soak of the generated adaptive step driven in C (tests/soak_driver.c),
the Supervisor's memory over 2e5 samples, and the thermal worst case (an hour at maximum
demand under perturbed convection and ambient).

``SMAMPC_BUDGET=N`` multiplies the soak length. Run with ``-s`` for the figures.
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpcSettings
from smampc.model import Carima
from smampc.plant import SmaActuator, SmaParameters
from smampc.safety import Supervisor, SupervisorSettings

BUDGET = max(1, int(os.environ.get("SMAMPC_BUDGET", "1")))
DT = 0.1
M0 = Carima([1.0, -0.98, 0.0, 0.0, 0.0, 0.0], [0.2, 0.0, 0.0, 0.0], delay=3, dt=DT)


SOAK_DRIVER = Path(__file__).with_name("soak_driver.c")


@pytest.fixture(scope="module")
def soak_build(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The generated adaptive step (start-up model M0) linked with ``soak_driver.c``."""
    from smampc.adaptive import build_step_function
    from smampc.codegen import build_host, generate

    base = tmp_path_factory.mktemp("soak")
    step, manifest = build_step_function(AdaptiveGpcSettings(), M0)
    generate(step, manifest, base / "src")
    built = build_host(base / "src", base / "build", replay=False,
                       extra_programs={"soak_driver": [SOAK_DRIVER]})
    return built


def _run_soak(program: Path, n: int, seed: int) -> dict[str, float]:
    out = subprocess.run([str(program), str(n), str(seed)], capture_output=True, text=True,
                         check=True, timeout=600).stdout
    return {k: float(v) for k, v in (kv.split("=") for kv in out.split())}


def test_soak_one_million_steps_in_c(soak_build: Any) -> None:
    """1e6 steps of the generated adaptive step with rest, tracking and fault phases (the
    whole loop in C: tests/soak_driver.c): every step finite, within [0, u_max], status OK,
    state finite, D > 0; disconnects latched by the third NaN and 0 A after; the step does
    not allocate (heap in use identical before, half-way and after) and the RSS is flat."""
    n = 1_000_000 * BUDGET
    t0 = time.perf_counter()
    r = _run_soak(soak_build.executables["soak_driver"], n, seed=7)
    wall = time.perf_counter() - t0
    print(f"\nC soak: {int(r['steps'])} steps in {wall:.1f} s ({r['seconds']:.1f} s CPU), "
          f"{int(r['violations'])} invariant violations, {int(r['disconnects'])} disconnects, "
          f"{int(r['faults_latched'])} faults latched, D in [{r['min_d']:.3g}, "
          f"{r['max_d']:.3g}], heap {int(r['heap0'])}/{int(r['heap_half'])}/"
          f"{int(r['heap_end'])} B, max RSS {int(r['rss_half_kb'])} → {int(r['rss_end_kb'])} kB")
    assert r["steps"] == n
    for key in ("nonfinite_u", "out_of_limits", "bad_status", "bad_state", "late_latch",
                "late_cutoff"):
        assert r[key] == 0, key
    assert r["disconnects"] > 50 and r["faults_latched"] >= r["disconnects"]
    assert 0.0 < r["min_d"] <= r["max_d"] < math.inf
    assert r["heap0"] == r["heap_half"] == r["heap_end"]  # no allocation in the step
    assert r["rss_end_kb"] - r["rss_half_kb"] < 1024


def test_soak_driver_detects_violations(soak_build: Any, tmp_path: Path) -> None:
    """Negative control: the same driver counts violations when the current limit is below
    what the controller is allowed to command (u_max check against a tighter bound)."""
    src = SOAK_DRIVER.read_text().replace(
        "u_max = (double)smampc_p(&s)[SMAMPC_P_U_MAX_OFFSET];",
        "u_max = 0.5 * (double)smampc_p(&s)[SMAMPC_P_U_MAX_OFFSET];")
    bad = tmp_path / "soak_bad.c"
    bad.write_text(src)
    build = soak_build.build_dir
    lib = build.parent / "src" / "lib"
    subprocess.run([soak_build.compiler, *soak_build.flags, f"-I{lib}", "-o",
                    str(tmp_path / "soak_bad"), str(bad), str(build / "smampc.o"), "-lm"],
                   check=True)
    r = _run_soak(tmp_path / "soak_bad", 100_000, seed=7)
    assert r["out_of_limits"] > 0 and r["violations"] > 0


def test_supervisor_memory_flat_after_the_event_log_fills() -> None:
    """The Python Supervisor over 2e5 samples of alternating faults: the bounded event log
    (1000 events) fills, then the heap does not grow."""
    n = 200_000 * BUDGET
    sup = Supervisor()
    sup.reset(t=-DT)
    tracemalloc.start()
    snap0 = None
    u = 0.0
    for k in range(n):
        t = k * DT
        y = math.nan if k % 50 < 4 else 2.0
        if sup.fault_latched and k % 50 == 10:
            sup.rearm()
        chk = sup.check_measurement(y, t)
        u = sup.condition(0.4 if chk.usable else sup.last_command, t)
        assert math.isfinite(u)
        if k == n // 2:
            snap0 = tracemalloc.take_snapshot()
    snap1 = tracemalloc.take_snapshot()
    tracemalloc.stop()
    assert snap0 is not None
    growth = sum(s.size_diff for s in snap1.compare_to(snap0, "filename"))
    print(f"\nsupervisor: {n} samples, {sup.counters.rejected} rejected, "
          f"{sup.counters.events_dropped} events dropped (log full), heap growth "
          f"{growth} B over the second half")
    assert sup.counters.events_dropped > 0  # the bounded event log is full
    assert growth < 50_000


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
