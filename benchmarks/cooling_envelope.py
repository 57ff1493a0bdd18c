"""The guaranteed envelope of the online cooling estimate (README table).

For each wire (h_scale × ambient; the plant's own guard moved to 400 °C) a PID with the
shared protection holds 2.5 mm for 90 s (the in-band data the estimate learns from), then is
asked for the impossible (r = 7 mm: maximum demand) for 240 s. Reported: the wire's peak
temperature during maximum demand, the mean current and position of its last 60 s (what the
protection still allows: the highest position it can hold), and the learned bounds.
Variants: ``learned`` (CoolingEstimator), ``prior`` (the worst-case model, never learning),
``nominal`` (ThermalModel.sma_default, the default of the other controllers).

Run: ``python benchmarks/cooling_envelope.py [--quick]`` (≈ 5 min on a loaded core).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from smampc.adaptive import AdaptiveGpcSettings, default_start_model
from smampc.pid import design_pid
from smampc.plant import SmaActuator, SmaParameters
from smampc.safety import CoolingEstimator, CoolingLimits, Protection, ThermalModel


def run(h: float, amb: float, variant: str) -> dict[str, float]:
    design = design_pid(default_start_model(AdaptiveGpcSettings()), method="ms", ms_target=1.5)
    if variant == "nominal":
        prot = Protection(ThermalModel.sma_default(), dt=0.1)
    else:
        lim = CoolingLimits() if variant == "learned" else CoolingLimits(window=1e12)
        prot = Protection(ThermalModel.sma_default(), dt=0.1, cooling=CoolingEstimator(lim))
    pid = design.pid(protection=prot)
    pid.reset(0.0)  # the wire at rest, cold: a command history of 0 A
    plant = SmaActuator(SmaParameters(h_scale=h, t_amb=amb, t_cutoff=400.0), seed=2)
    y = plant.last.measured
    peak, us, ys = 0.0, [], []
    for k in range(3300):
        r = 2.5 if k < 900 else 7.0
        u = pid.step(y, np.array([r]))
        y = plant.step(u)
        if k >= 900:
            peak = max(peak, plant.last.temperature)
        if k >= 3300 - 600:
            us.append(u)
            ys.append(plant.last.position)
    b = prot.cooling.bounds if prot.cooling is not None else None
    return {"peak": peak, "u": float(np.mean(us)), "y": float(np.mean(ys)),
            "h_low": b.h_scale_low if b else math.nan, "fault": float(prot.fault)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    t0 = time.time()
    grid = [(h, a) for h in (0.5, 1.0, 1.5) for a in (10.0, 25.0, 40.0)]
    if args.quick:
        grid = [(0.5, 40.0), (1.0, 25.0), (1.5, 10.0)]
    print("| h_scale | ambient °C | variant | peak °C at max demand | sustained A | holds mm "
          "| learned h_scale ≥ |")
    print("|---|---|---|---|---|---|---|")
    for h, a in grid:
        variants = ["learned"]
        if (h, a) in ((0.5, 40.0), (1.0, 25.0), (1.5, 10.0)):
            variants += ["prior", "nominal"]
        for v in variants:
            m = run(h, a, v)
            print(f"| {h:g} | {a:g} | {v} | {m['peak']:.1f} | {m['u']:.3f} | {m['y']:.2f} "
                  f"| {m['h_low']:.2f} |" + (" fault" if m["fault"] else ""), flush=True)
    print(f"({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
