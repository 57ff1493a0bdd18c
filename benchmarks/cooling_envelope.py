"""The guaranteed envelope of the online cooling estimate (README table and figure).

For each wire (h_scale × ambient; the plant's own guard moved to 400 °C) a PID with the
shared protection tracks sine20 (2.5 ± 1.5 mm, 20 s) for 200 s — the in-band data the
estimate learns from — then is asked for the impossible (r = 7 mm, above the stroke:
maximum demand) for 240 s. Reported per wire and protection model: the wire's peak
temperature over the whole run, the sine20 RMSE of its last 60 s of tracking, the mean
current and position of the last 60 s of maximum demand (what the protection still allows),
and whether the estimate learned (the model's credited heat flow at the trip, W/m).
Models: ``learned`` (the default: CoolingEstimator, the conservative prior until data prove
more, and a trusted in-band position bounding the estimate by the band's top),
``conservative`` (the prior alone, fixed: h_scale 0.5 at 40 °C, no band proof), ``nominal``
(ThermalModel.sma_default fixed: ``protection="nominal"`` / ``cooling=None``).

``--controller gpc`` runs the adaptive GPC (paper tuning) instead, with the learner in its
step graph (``AdaptiveGpcSettings()``'s default, the same rule the generated C runs; the
conservative model there is ``ThermalModel.from_parameters`` of the h_scale 0.5, 40 °C wire).

Run: ``python benchmarks/cooling_envelope.py [--out DIR] [--quick] [--controller pid|gpc]``
(PID ≈ 3 min, GPC ≈ 6 min on one core); prints the Markdown table and writes
``DIR/cooling_envelope_<controller>.png`` (default: the current directory).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from smampc.adaptive import AdaptiveGpc, AdaptiveGpcSettings, default_start_model
from smampc.pid import design_pid
from smampc.plant import SmaActuator, SmaParameters
from smampc.safety import (
    CoolingEstimator,
    CoolingLimits,
    Protection,
    ThermalModel,
    cooling_model,
)

H_SCALES = (0.5, 0.75, 1.0, 1.25, 1.5)
AMBIENTS = (10.0, 25.0, 40.0)
N_TRACK, N_DEMAND = 2000, 2400


def _limits(variant: str) -> CoolingLimits | None:
    return CoolingLimits() if variant == "learned" else None


def run_gpc(h: float, amb: float, variant: str) -> dict[str, float]:
    """One wire, one protection model, the adaptive GPC with the learner in its graph."""
    if variant == "conservative":
        worst = SmaParameters(h_scale=0.5, t_amb=40.0)
        s = AdaptiveGpcSettings(thermal=ThermalModel.from_parameters(worst), cooling=None)
    else:
        s = AdaptiveGpcSettings(cooling=_limits(variant))
    ctl = AdaptiveGpc(default_start_model(s), s)
    ctl.reset(history=(0.0, math.inf))  # the wire at rest, cold
    lim = s.cooling

    def model() -> Any:
        assert lim is not None
        return cooling_model(lim, float(ctl.x[ctl.layout["cool_conductance"]][0]))

    return _loop(h, amb, lambda y, k: ctl.step(y, [_ref(k + j) for j in range(ctl.graph.n_w)]),
                 lambda: model().t_amb == lim.t_amb_min if lim is not None else math.nan,
                 lambda: (model().conductance * (lim.t_trip - model().t_amb)
                          if lim is not None else math.nan),
                 lambda: float(ctl.x[ctl.layout["fault"]][0]))


def _ref(k: int) -> float:
    return 2.5 + 1.5 * math.sin(2.0 * math.pi * 0.1 * k / 20.0) if k < N_TRACK else 7.0


def run(h: float, amb: float, variant: str) -> dict[str, float]:
    """One wire, one protection model (see the module docstring)."""
    design = design_pid(default_start_model(AdaptiveGpcSettings()), method="ms", ms_target=1.5)
    lim = _limits(variant)
    if variant == "conservative":
        prot = Protection(CoolingLimits().prior(), dt=0.1)
    elif lim is None:
        prot = Protection(ThermalModel.sma_default(), dt=0.1)
    else:
        prot = Protection(ThermalModel.sma_default(), dt=0.1, cooling=CoolingEstimator(lim))
    pid = design.pid(protection=prot)
    pid.reset(0.0)  # the wire at rest, cold: a command history of 0 A
    c = prot.cooling
    return _loop(h, amb, lambda y, k: pid.step(y, np.array([_ref(k)])),
                 lambda: float(c.bounds.learned) if c is not None else math.nan,
                 lambda: c.bounds.trip_heat_flow if c is not None else math.nan,
                 lambda: float(prot.fault))


def _loop(h: float, amb: float, step: Any, learned: Any, flow: Any,
          fault: Any) -> dict[str, float]:
    plant = SmaActuator(SmaParameters(h_scale=h, t_amb=amb, t_cutoff=400.0), seed=2)
    y = plant.last.measured
    peak, err, us, ys = -math.inf, [], [], []
    for k in range(N_TRACK + N_DEMAND):
        r = _ref(k)
        u = step(y, k)
        y = plant.step(u)
        peak = max(peak, plant.last.temperature)
        if N_TRACK - 600 <= k < N_TRACK:
            err.append(plant.last.position - r)
        if k >= N_TRACK + N_DEMAND - 600:
            us.append(u)
            ys.append(plant.last.position)
    return {"peak": peak, "rmse": float(np.sqrt(np.mean(np.square(err)))),
            "u": float(np.mean(us)), "y": float(np.mean(ys)), "learned": float(learned()),
            "flow": float(flow()), "fault": float(fault())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("."))
    ap.add_argument("--quick", action="store_true", help="corners and centre only")
    ap.add_argument("--controller", choices=("pid", "gpc"), default="pid")
    args = ap.parse_args()
    if args.out.exists() and not args.out.is_dir():
        ap.error(f"--out {args.out} is not a directory")
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    grid = [(h, a) for h in H_SCALES for a in AMBIENTS]
    if args.quick:
        grid = [(0.5, 10.0), (0.5, 40.0), (1.0, 25.0), (1.5, 10.0), (1.5, 40.0)]
    res = {}
    print("| h_scale | ambient °C | peak °C: learned / conservative / nominal "
          "| sine20 RMSE mm: learned / conservative / nominal "
          "| max demand, learned: A held, mm held | learned? (trip heat flow W/m) |")
    print("|---|---|---|---|---|---|")
    for h, a in grid:
        fn = run if args.controller == "pid" else run_gpc
        m = {v: fn(h, a, v) for v in ("learned", "conservative", "nominal")}
        res[(h, a)] = m
        L, C, N = m["learned"], m["conservative"], m["nominal"]
        flt = " (fault latched)" if L["fault"] else ""
        print(f"| {h:g} | {a:g} | {L['peak']:.1f} / {C['peak']:.1f} / {N['peak']:.1f} "
              f"| {L['rmse']:.3f} / {C['rmse']:.3f} / {N['rmse']:.3f} "
              f"| {L['u']:.3f}, {L['y']:.2f}{flt} "
              f"| {'yes' if L['learned'] else 'no'} ({L['flow']:.2f}) |", flush=True)
    worst = max(r["learned"]["peak"] for r in res.values())
    print(f"worst peak with the learned model: {worst:.1f} °C (trip 120 °C); "
          f"{time.time() - t0:.0f} s")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    labels = [f"{h:g}/{a:g}" for h, a in grid]
    xs = np.arange(len(grid))
    for i, v in enumerate(("learned", "conservative", "nominal")):
        axes[0].bar(xs + (i - 1) * 0.27, [res[g][v]["peak"] for g in grid], 0.27, label=v)
        axes[1].bar(xs + (i - 1) * 0.27, [res[g][v]["rmse"] for g in grid], 0.27, label=v)
    axes[0].axhline(120.0, color="k", ls="--", lw=1, label="trip")
    axes[0].set_ylabel("peak wire temperature, °C")
    axes[1].set_ylabel("sine20 RMSE (last 60 s of 200 s), mm")
    for ax in axes:
        ax.set_xticks(xs, labels, rotation=60, fontsize=7)
        ax.set_xlabel("h_scale / ambient °C")
        ax.legend(fontsize=7)
    fig.tight_layout()
    png = args.out / f"cooling_envelope_{args.controller}.png"
    fig.savefig(png, dpi=120)
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
