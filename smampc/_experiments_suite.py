"""The whole suite behind ``smampc reproduce`` (private; see :mod:`smampc.experiments`).

:func:`run_suite` identifies the rig, runs every experiment with every controller, and the
tracking bound of each sine (warm-started from the best controller's applied current);
:func:`write_outputs` writes ``metrics.json``, ``report.md``, per-run CSV/JSON and the
figures (:mod:`smampc.plotting`).
"""

from __future__ import annotations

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
    identify_rig,
    run_experiment,
)
from smampc.plant import SmaParameters
from smampc.sim import SimResult, Sine

__all__ = ["Suite", "metrics_document", "run_suite", "write_outputs"]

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
            best = min(CONTROLLERS, key=lambda c: suite.metrics[name][c]["rmse_mm"])
            b = tracking_bound(
                spec.reference, rig.initial_params, duration=spec.run_duration(quick),
                window=spec.window, warm_start=suite.results[name][best].current,
                seed=seed, settings=bs,
            )
            suite.bounds[name] = b
            suite.stage_times[f"bound:{name}"] = time.perf_counter() - t1
            say(f"[bound] {name}: {b.rmse_mm:.4f} mm ({b.status}, {b.iterations} it, "
                f"{b.wall_time_s:.1f} s; warm start from {best})")
    return suite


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
