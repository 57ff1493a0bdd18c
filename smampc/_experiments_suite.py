"""The whole suite behind ``smampc reproduce`` (private; see :mod:`smampc.experiments`).

:func:`run_suite` identifies the rig, runs every experiment with every controller, and the
tracking bound of each sine (warm-started from the best controller's applied current);
:func:`write_outputs` writes ``metrics.json``, ``report.md``, per-run CSV/JSON and the
figures (:mod:`smampc.plotting`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from smampc.bound import BoundResult, BoundSettings, tracking_bound
from smampc.experiments import (
    CONTROLLERS,
    EXPERIMENTS,
    IdentifiedRig,
    StartFromHold,
    identify_rig,
    run_experiment,
)
from smampc.metrics import compute_metrics
from smampc.pid import Pid
from smampc.plant import SmaActuator, SmaParameters
from smampc.sim import SimResult, Sine, simulate_closed_loop

__all__ = ["Suite", "fairness_check", "metrics_document", "pi_anchor_rmse", "run_suite",
           "write_outputs"]

Progress = Callable[[str], None]


@dataclass
class Suite:
    """Everything one run of the suite produced.

    Attributes
    ----------
    rig : IdentifiedRig
    results : dict[str, dict[str, SimResult]]
        ``results[experiment][controller]``.
    metrics : dict[str, dict[str, dict[str, float]]]
        ``metrics[experiment][controller][metric]``.
    bounds : dict[str, BoundResult]
        Tracking bound per sine experiment.
    stage_times : dict[str, float]
        Wall time per stage, s.
    fairness : dict
        The fairness check (:func:`fairness_check`): the PI anchor runs of sma-plant.md and
        the earlier staircase identification's PID, measured.
    seed : int
    quick : bool
    """

    rig: IdentifiedRig
    results: dict[str, dict[str, SimResult]] = field(default_factory=dict)
    metrics: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    bounds: dict[str, BoundResult] = field(default_factory=dict)
    stage_times: dict[str, float] = field(default_factory=dict)
    seed: int = 0
    quick: bool = False
    fairness: dict[str, Any] = field(default_factory=dict)


def _quiet(_: str) -> None:
    return None


def run_suite(
    *,
    seed: int = 0,
    quick: bool = False,
    params: SmaParameters | None = None,
    experiments: tuple[str, ...] | None = None,
    bounds: bool = True,
    bound_settings: BoundSettings | None = None,
    progress: Progress | None = None,
) -> Suite:
    """Identify, run every experiment × controller, and compute the sines' bounds.

    Parameters
    ----------
    seed : int
        Sensor-noise seed (identification and runs).
    quick : bool
        Shortened runs.
    params : SmaParameters, optional
        The rig (default ``SmaParameters()``).
    experiments : tuple of str, optional
        Subset of :data:`~smampc.experiments.EXPERIMENTS` (default all).
    bounds : bool
        Compute the tracking bounds of the sines.
    bound_settings : BoundSettings, optional
        Default: :class:`~smampc.bound.BoundSettings` with the current piecewise constant
        over blocks of ``period / 100`` (100 free currents per period: 0.2 s for the 20 s
        sine, 0.8 s for the 80 s one).
    progress : callable, optional
        ``progress(message)`` after each stage (stderr in ``smampc reproduce``).
    """
    say = _quiet if progress is None else progress
    names = tuple(EXPERIMENTS) if experiments is None else experiments
    t0 = time.perf_counter()
    rig = identify_rig(params, seed=seed)
    suite = Suite(rig=rig, seed=seed, quick=quick)
    suite.stage_times["identification"] = time.perf_counter() - t0
    say(f"[identification] {suite.stage_times['identification']:.1f} s: DC gain "
        f"{rig.model.dc_gain:.3g} mm/A, hold current {rig.hold_current:.4f} A")
    total = len(names) * len(CONTROLLERS)
    done = 0
    for name in names:
        suite.results[name] = {}
        suite.metrics[name] = {}
        t1 = time.perf_counter()
        for ctrl in CONTROLLERS:
            res, met = run_experiment(name, ctrl, rig.params, seed=seed, rig=rig, quick=quick)
            suite.results[name][ctrl] = res
            suite.metrics[name][ctrl] = met
            done += 1
            say(f"[{done}/{total}] {name:7s} {ctrl:5s} RMSE {met['rmse_mm']:.4f} mm "
                f"({res.metadata['wall_time_s']:.1f} s)")
        suite.stage_times[f"runs:{name}"] = time.perf_counter() - t1
    if bounds:
        for name in names:
            spec = EXPERIMENTS[name]
            if not isinstance(spec.reference, Sine):
                continue
            if bound_settings is None:
                block = max(1, round(spec.reference.period / 100.0 / rig.params.dt))
                bs = BoundSettings(block=block)
            else:
                bs = bound_settings
            t1 = time.perf_counter()
            # the warm start comes from the CARIMA-model and PID controllers only, so that
            # the bound the physics MPC is judged against is not seeded by its own current
            best = min((c for c in CONTROLLERS if c != "pmpc"),
                       key=lambda c: suite.metrics[name][c]["rmse_mm"])
            b = tracking_bound(
                spec.reference, rig.initial_params, duration=spec.run_duration(quick),
                window=spec.window, warm_start=suite.results[name][best].current,
                seed=seed, settings=bs,
            )
            suite.bounds[name] = b
            suite.stage_times[f"bound:{name}"] = time.perf_counter() - t1
            say(f"[bound] {name}: {b.rmse_mm:.4f} mm ({b.status}, {b.iterations} it, "
                f"{b.wall_time_s:.1f} s; warm start from {best})")
    t1 = time.perf_counter()
    suite.fairness = fairness_check(suite, quick=quick)
    suite.stage_times["fairness"] = time.perf_counter() - t1
    say(f"[fairness] PI anchor 80 s {suite.fairness['anchor']['80']['rmse_mm']:.4f} mm, "
        f"20 s {suite.fairness['anchor']['20']['rmse_mm']:.4f} mm "
        f"({suite.stage_times['fairness']:.1f} s)")
    return suite


#: The PI anchor of /work/shared/sma-plant.md: Ts = 50 ms, ±2 mm sine about 2.5 mm.
ANCHOR_DT = 0.05
ANCHOR_AMPLITUDE = 2.0
#: sma-plant.md's anchor RMSE (mm) per period (s).
ANCHOR_RMSE = {80.0: 0.025, 20.0: 0.36}


def pi_anchor_rmse(rig: IdentifiedRig, kp: float, ki: float, period: float, *,
                   dt: float = ANCHOR_DT, amplitude: float = ANCHOR_AMPLITUDE,
                   seed: int = 0) -> float:
    """RMSE (mm) of a PI on sma-plant.md's anchor experiment, from the common initial state.

    The sine ``2.5 ± amplitude`` mm of the given period (s), two periods (metrics after the
    first), on the rig sampled at ``dt`` (s; the anchor's 50 ms), PI gains ``kp`` (A/mm) and
    ``ki`` (A/(mm s)) — continuous-time parallel gains, so they carry over between sample
    times — with the rig's limits and back-calculation anti-windup, started at the hold
    current.
    """
    p = dataclasses.replace(rig.initial_params, dt=dt)
    pid = Pid(kp, ki, 0.0, dt=dt, u_min=0.0, u_max=p.i_max)
    ctrl = StartFromHold(pid, rig.hold_current, name="pid")
    ref = Sine(period=period, amplitude=amplitude, offset=rig.settings.hold_position)
    res = simulate_closed_loop(ctrl, SmaActuator(p, seed=seed), ref, duration=2.0 * period)
    return float(compute_metrics(res, window=ref.window())["rmse_mm"])


def fairness_check(suite: Suite, *, quick: bool = False) -> dict[str, Any]:
    """Measure what makes the PID baseline fair (the report's "Fairness" section).

    * ``anchor``: the suite's PID gains on sma-plant.md's PI anchor (50 ms, ±2 mm sines of
      80 s and 20 s) against its quoted RMSE;
    * ``staircase`` (full runs only): the earlier staircase identification's model DC gain,
      its Ms-designed PI and that PI's RMSE on ``step`` and ``sine80`` — the crippled
      baseline this identification replaced.
    """
    rig = suite.rig
    d = rig.pid_design
    out: dict[str, Any] = {"anchor": {}}
    for period, quoted in ANCHOR_RMSE.items():
        out["anchor"][f"{period:g}"] = {
            "rmse_mm": pi_anchor_rmse(rig, d.kp, d.ki, period, seed=suite.seed),
            "quoted_mm": quoted,
        }
    if not quick:
        st = dataclasses.replace(rig.settings, excitation="staircase", low_position=0.7,
                                 high_position=4.3, clock=30)
        rig_st = identify_rig(rig.params, seed=suite.seed, settings=st,
                              gpc_settings=rig.gpc_settings)
        ds = rig_st.pid_design
        with_st = dataclasses.replace(rig, pid_design=ds)
        runs = {e: run_experiment(e, "pid", rig.params, seed=suite.seed, rig=with_st)[1]
                ["rmse_mm"] for e in ("step", "sine80")}
        out["staircase"] = {"dc_gain": float(rig_st.model.dc_gain), "kp": ds.kp, "ki": ds.ki,
                            "ms": ds.ms, "gain_margin": ds.gain_margin,
                            "phase_margin_deg": ds.phase_margin_deg, "rmse_mm": runs}
    return out


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def metrics_document(suite: Suite) -> dict[str, Any]:
    """``{experiment: {controller: {metric: value}}}``; sines add ``bound`` and ratios.

    Non-finite metrics (e.g. overshoot of a sine) are ``null``. ``rmse_ratio_to_bound`` is
    ``null`` when the bound's optimisation did not succeed (its status is in ``bound``).
    """
    doc: dict[str, Any] = {}
    for name, per in suite.metrics.items():
        doc[name] = {}
        b = suite.bounds.get(name)
        for ctrl, met in per.items():
            entry: dict[str, Any] = {k: _num(v) for k, v in met.items()}
            if b is not None:
                ratio = met["rmse_mm"] / b.rmse_mm if b.success and b.rmse_mm > 0 else math.nan
                entry["rmse_ratio_to_bound"] = _num(ratio)
            doc[name][ctrl] = entry
        if b is not None:
            doc[name]["bound"] = {k: (_num(v) if isinstance(v, float) else v)
                                  for k, v in b.summary().items()}
    return doc


def write_outputs(suite: Suite, out: Path, *, progress: Progress | None = None) -> None:
    """Write ``metrics.json``, ``report.md``, ``runs/*.csv|json`` and the PNG figures."""
    from smampc import plotting

    say = _quiet if progress is None else progress
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = out / "runs"
    runs.mkdir(exist_ok=True)
    for name, per in suite.results.items():
        for ctrl, res in per.items():
            res.to_csv(runs / f"{name}_{ctrl}.csv")
            res.to_json(runs / f"{name}_{ctrl}.json")
    for name, b in suite.bounds.items():
        b.result.to_csv(runs / f"{name}_bound.csv")
        b.result.to_json(runs / f"{name}_bound.json")
    (out / "metrics.json").write_text(
        json.dumps(metrics_document(suite), indent=2, allow_nan=False) + "\n"
    )
    suite.stage_times["outputs:data"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    figures = plotting.write_figures(suite, out)
    suite.stage_times["outputs:figures"] = time.perf_counter() - t1
    (out / "report.md").write_text(plotting.report_markdown(suite, figures))
    say(f"[outputs] {len(figures)} figures, metrics.json, report.md in {out} "
        f"({time.perf_counter() - t0:.1f} s)")
