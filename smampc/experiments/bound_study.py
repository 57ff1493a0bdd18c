"""``smampc bound``: the multi-start study of the best open-loop current (private).

For every bound the suite reports (:func:`smampc.experiments.reproduce.bound_problems`: the
four experiments, and the step a second time with its window from t = 0) IPOPT runs from
every warm start — the hold current, cut-to-0 A and full-heat pulses
(:func:`smampc.experiments.bound.warm_starts`) and each controller's applied current — in the study
configuration :data:`STUDY_BOUND` (finer current blocks, more iterations than the suite's
fast one). It prints a line per start, writes ``bound.json`` and ``bound.md`` and reports
the wall time. Each controller's ratio is taken against the best current found without
its own current as a start.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

from smampc._lib.validation import check_int
from smampc.exceptions import IdentificationError
from smampc.experiments.bound import BoundSettings, MultiStartBound, multistart_bound, warm_starts
from smampc.experiments.controllers import CONTROLLERS
from smampc.experiments.identify import identify_rig
from smampc.experiments.reproduce import STEP_FROM_0, Suite, bound_problems, metrics_document
from smampc.experiments.run import run_experiment
from smampc.experiments.specs import EXPERIMENTS

__all__ = ["STUDY_BOUND", "bound_study", "bound_study_main"]

#: The study's configuration per experiment: two samples per current block (five on the
#: 80 s sine, whose 1,600-sample problem is the costliest), the optimisation model's RK4 at
#: 50 ms, up to 150 IPOPT iterations per start. ``--block 1`` gives one free current per
#: sample (≈ 2× the variables and the time).
STUDY_BOUND: dict[str, BoundSettings] = {
    "pulse": BoundSettings(block=2, max_iter=150, max_substep=0.05),
    "step": BoundSettings(block=2, max_iter=150, max_substep=0.05),
    "sine20": BoundSettings(block=2, max_iter=150, max_substep=0.05),
    "sine80": BoundSettings(block=5, max_iter=150, max_substep=0.05),
}


def _say(msg: str) -> None:
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


def bound_study(
    *,
    seed: int = 0,
    quick: bool = False,
    experiments: tuple[str, ...] | None = None,
    block: int | None = None,
    max_iter: int | None = None,
    fallback: bool = True,
    progress: Any = None,
) -> tuple[Suite, dict[str, MultiStartBound]]:
    """Identify, run the controllers and find the best open-loop currents from every start.

    Parameters
    ----------
    seed : int
        Sensor-noise seed.
    quick : bool
        The suite's shortened runs.
    experiments : tuple of str, optional
        Subset of :data:`~smampc.experiments.EXPERIMENTS`.
    block, max_iter : int, optional
        Override :data:`STUDY_BOUND` for every experiment.
    fallback : bool
        :attr:`~smampc.experiments.bound.BoundSettings.fallback`: ``False`` reports the
        optimiser's own answer from every start.
    progress : callable, optional
        ``progress(message)`` per stage and per start.

    Returns
    -------
    suite : Suite
        The rig and the controllers' runs (no fairness check, no suite bounds).
    bounds : dict[str, MultiStartBound]
    """
    say = (lambda _m: None) if progress is None else progress
    names = tuple(EXPERIMENTS) if experiments is None else experiments
    t0 = time.perf_counter()
    rig = identify_rig(seed=seed)
    suite = Suite(rig=rig, seed=seed, quick=quick)
    say(f"[identification] {time.perf_counter() - t0:.1f} s")
    for name in names:
        suite.results[name], suite.metrics[name] = {}, {}
        for ctrl in CONTROLLERS:
            res, met = run_experiment(name, ctrl, rig.params, seed=seed, rig=rig, quick=quick)
            suite.results[name][ctrl], suite.metrics[name][ctrl] = res, met
        say(f"[runs] {name}: " + ", ".join(f"{c} {suite.metrics[name][c]['rmse_mm']:.4f} mm"
                                           for c in CONTROLLERS))
    out: dict[str, MultiStartBound] = {}
    for key, (name, ref, duration, window) in bound_problems(names, quick=quick).items():
        bs = STUDY_BOUND.get(name, BoundSettings())
        if block is not None:
            bs = dataclasses.replace(bs, block=block)
        if max_iter is not None:
            bs = dataclasses.replace(bs, max_iter=max_iter)
        bs = dataclasses.replace(bs, fallback=fallback)
        starts: dict[str, Any] = dict(warm_starts(ref, rig.initial_params, duration=duration,
                                                  hold_current=rig.hold_current))
        starts.update({c: suite.results[name][c].current for c in CONTROLLERS})
        say(f"[bound] {key}: {len(starts)} starts, block {bs.block}, max_iter {bs.max_iter}, "
            f"model step {bs.max_substep} s, fallback {bs.fallback}")
        ms = multistart_bound(ref, rig.initial_params, duration=duration, window=window,
                              starts=starts, seed=seed, settings=bs, progress=say)
        lo, hi = ms.spread_mm
        say(f"[bound] {key}: best {ms.rmse_mm:.4f} mm from {ms.best()[0]} (spread {lo:.4f} … "
            f"{hi:.4f}; noise floor {ms.noise_floor_mm:.4f}; {ms.wall_time_s:.1f} s)")
        out[key] = ms
    suite.bounds = out
    return suite, out


def _markdown(suite: Suite, bounds: dict[str, MultiStartBound], wall: float) -> str:
    lines = ["# smampc bound — best open-loop currents found from several warm starts", "",
             f"seed {suite.seed}, {'quick' if suite.quick else 'full'} runs, total wall time "
             f"{wall:.1f} s.", "",
             "| bound | best (mm) | from | spread (mm) | noise floor (mm) | wall time (s) |",
             "|---|---|---|---|---|---|"]
    for key, ms in bounds.items():
        lo, hi = ms.spread_mm
        lines.append(f"| {key} | {ms.rmse_mm:.4g} | {ms.best()[0]} | {lo:.4g} … {hi:.4g} | "
                     f"{ms.noise_floor_mm:.3g} | {ms.wall_time_s:.1f} |")
    lines += ["", "| bound | start | RMSE (mm) | optimiser's own (mm) | warm start (mm) | "
              "reported | status | iterations | wall time (s) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for key, ms in bounds.items():
        for st, b in ms.starts.items():
            lines.append(f"| {key} | {st} | {b.rmse_mm:.4g} | {b.optimiser_rmse_mm:.4g} | "
                         f"{b.warm_start_rmse_mm:.4g} | {b.source} | {b.status} | "
                         f"{b.iterations} | {b.wall_time_s:.1f} |")
    lines += ["", "Ratio of each controller's RMSE to the best current found **without its own "
              "current as a warm start** (below 1: the controller beat every open-loop current "
              "found; the bound is no limit there):", "",
              "| experiment | " + " | ".join(CONTROLLERS) + " |",
              "|" + "---|" * (len(CONTROLLERS) + 1)]
    for name, per in suite.metrics.items():
        if name not in bounds:
            continue
        ms = bounds[name]
        cells = [f"{ms.ratio(c, per[c]['rmse_mm']):.3g} ({per[c]['rmse_mm']:.4g} mm)"
                 for c in CONTROLLERS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", f"`{STEP_FROM_0}`: the step with its metric window from t = 0, before the "
              "step (the suite's window opens at the step time, after a preview-heated rise)."]
    return "\n".join(lines) + "\n"


def bound_study_main(out: Path, *, seed: int = 0, quick: bool = False,
                     block: int | None = None, max_iter: int | None = None,
                     fallback: bool = True) -> int:
    """``smampc bound``: run :func:`bound_study`, write ``bound.json`` and ``bound.md``.

    Parameters
    ----------
    out : Path
        Output directory (created).
    seed : int
        Sensor-noise seed (≥ 0).
    quick : bool
        The suite's shortened runs.
    block : int, optional
        Samples per current block for every experiment, 1 … 10⁴ (default: the study's).
    max_iter : int, optional
        IPOPT iterations per start, 1 … 10⁵ (default: the study's).
    fallback : bool
        Report a start's warm start where it re-simulates better than the optimiser's answer.

    Returns
    -------
    int
        0 on success, 1 if the identification failed or every start of some bound ended
        in a solver error, 2 on an invalid argument (one line on stderr, nothing written).
    """
    try:
        seed = check_int("seed", seed, 0)
        if block is not None:
            block = check_int("block", block, 1, 10**4)
        if max_iter is not None:
            max_iter = check_int("max_iter", max_iter, 1, 10**5)
    except (TypeError, ValueError) as exc:
        print(f"smampc bound: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        suite, bounds = bound_study(seed=seed, quick=quick, block=block, max_iter=max_iter,
                                    fallback=fallback, progress=_say)
    except IdentificationError as exc:
        _say(f"identification failed: {exc}")
        return 1
    wall = time.perf_counter() - t0
    doc = {"seed": seed, "quick": quick, "wall_time_s": wall,
           "metrics": metrics_document(suite)}
    (out / "bound.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    (out / "bound.md").write_text(_markdown(suite, bounds, wall))
    print(f"total wall time {wall:.1f} s")
    return 0 if all(ms.success for ms in bounds.values()) else 1
