"""Protection figures: hot restart, sensor faults, slow loops, PID under faults.

Every run uses the simulated wire with the plant's own overheat guard moved out of the way
(``t_cutoff = 400 °C``), so the wire temperature shows what the *controller's* protection
does. The controllers are designed on the nominal wire (seed 0) and never read the
perturbed plant. Prints one line per figure (peak wire temperature, time to latch).

Run: ``python benchmarks/protection_figures.py [--only NAME]`` (≈ 1–2 min on a loaded core).
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from smampc.experiments import identify_rig, make_controller
from smampc.plant import SmaActuator, SmaParameters
from smampc.safety import Supervisor, SupervisorSettings, wrap

CUTOFF_OFF = 400.0
Q = 10.0 / 1024  # one ADC code, mm


def _latched(ctrl: Any) -> bool:
    inner = getattr(ctrl, "inner", ctrl)
    sup = getattr(inner, "supervisor", None)
    if sup is not None:
        return bool(sup.fault_latched)
    if hasattr(inner, "fault"):
        return bool(inner.fault)
    prot = getattr(inner, "protection", None)
    return bool(prot is not None and prot.fault)


def _step(ctrl: Any, y: float, w: np.ndarray, dt: float | None) -> float:
    inner = getattr(ctrl, "inner", ctrl)
    if dt is not None and "dt" in inspect.signature(inner.step).parameters:
        return float(inner.step(y, w, dt=dt))
    return float(ctrl.step(y, w))


def run(
    ctrl: Any,
    plant: SmaActuator,
    *,
    duration: float,
    r: float | Callable[[float], float] = 2.5,
    sensor: Callable[[float, float], float] | None = None,
    period: float = 0.1,
    fault_from: float = 0.0,
    reset: bool = True,
    pass_dt: bool = True,
) -> tuple[float, float]:
    """Closed loop; returns (peak wire temperature °C, first latch time s or nan)."""
    if reset:
        ctrl.reset()
    n = round(duration / period)
    horizon = int(getattr(ctrl, "horizon", 0))
    y = plant.last.measured
    peak = plant.last.temperature
    latch_t = math.nan
    for k in range(n):
        t = k * period
        rv = r(t) if callable(r) else r
        w = np.full(horizon + 1, rv)
        ym = sensor(t, y) if (sensor is not None and t >= fault_from) else y
        u = _step(ctrl, ym, w, period if pass_dt else None)
        if math.isnan(latch_t) and _latched(ctrl):
            latch_t = t - fault_from
        y = plant.step(u, dt=period)
        peak = max(peak, plant.last.temperature)
    return peak, latch_t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", default="")
    args = ap.parse_args()
    t0 = time.time()
    nominal = SmaParameters(t_cutoff=CUTOFF_OFF)
    rig = identify_rig(nominal, seed=0)

    def plant(**kw: Any) -> SmaActuator:
        p = dataclasses.replace(rig.initial_params, t_cutoff=CUTOFF_OFF, **kw)
        return SmaActuator(p, seed=1)

    def gpc() -> Any:
        return make_controller("gpc", rig)

    def bare(name: str) -> Any:
        c = make_controller(name, rig)
        return c.inner

    def only(name: str) -> bool:
        return not args.only or args.only in name

    # --- item 2: hot restart after a minute at maximum demand
    if only("restart"):
        for h in (1.0, 0.8):
            for off in (0.0, 2.0):
                pl = plant(h_scale=h)
                c = bare("gpc")
                run(c, pl, duration=60.0, r=7.0)
                if off:
                    for _ in range(int(off / 0.1)):
                        pl.step(0.0)
                peak, _ = run(c, pl, duration=60.0, r=7.0)  # reset(): the restart
                print(f"restart h_scale={h} off={off}s: peak after restart {peak:.1f} °C")

    # --- item 4: sensor faults at half cooling (fault from t = 10 s, reference 2.5 mm)
    faults: dict[str, Callable[[float, float], float]] = {
        "zero": lambda t, y: 0.0,
        "flicker01": lambda t, y: Q * (round(t / 0.1) % 2),
        "stuck2.5": lambda t, y: 2.5,
    }
    if only("fault"):
        for name, f in faults.items():
            for label, mk in (("gpc", lambda: bare("gpc")),
                              ("wrap(gpc)", lambda: wrap(bare("gpc"), Supervisor(
                                  SupervisorSettings.from_parameters(nominal)), dt=0.1))):
                pl = plant(h_scale=0.5)
                c = mk()
                c.reset()
                peak, lt = run(c, pl, duration=70.0, sensor=f, fault_from=10.0, reset=False)
                print(f"fault {name} {label} h_scale=0.5: latch after {lt:.1f} s, "
                      f"peak {peak:.1f} °C")

    # --- item 5: loop period 0.35 s, maximum demand, nominal cooling
    if only("period"):
        for label, mk in (("gpc", lambda: bare("gpc")),
                          ("wrap(gpc)", lambda: wrap(bare("gpc"), Supervisor(
                              SupervisorSettings.from_parameters(nominal)), dt=0.35))):
            pl = plant()
            c = mk()
            peak, lt = run(c, pl, duration=120.0, r=7.0, period=0.35)
            print(f"period 0.35 s {label}: peak {peak:.1f} °C, latch {lt:.2f} s")

    # --- item 6: PID under faults (fault from 10 s), nominal and half cooling
    if only("pid"):
        pid_faults: dict[str, dict[str, Any]] = {
            "nan": {"sensor": lambda t, y: math.nan},
            "stuck0": {"sensor": lambda t, y: 0.0},
            "signflip": {"sensor": lambda t, y: -y},
            "offset-2": {"sensor": lambda t, y: y - 2.0},
            "ref7mm": {"r": lambda t: 2.5 if t < 10.0 else 7.0},
            "noload": {"plant": {"load": 0.5}},
        }
        for h in (1.0, 0.5):
            for name, spec in pid_faults.items():
                pl = plant(h_scale=h, **spec.get("plant", {}))
                c = make_controller("pid", rig)  # starts from the hold current
                peak, lt = run(c, pl, duration=70.0, sensor=spec.get("sensor"),
                               r=spec.get("r", 2.5), fault_from=10.0)
                print(f"pid {name} h_scale={h}: peak {peak:.1f} °C, latch {lt:.1f} s")
    print(f"({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
