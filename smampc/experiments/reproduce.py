"""The whole suite behind ``smampc reproduce`` (:func:`reproduce_main`).

:func:`run_suite` identifies the rig, runs every experiment with every controller, and the
best open-loop current found for each experiment (:func:`suite_bounds`, the fast
configuration :data:`FAST_BOUND` from the hold current and the best controller's current);
:func:`write_outputs` writes ``metrics.json``, ``report.md``, per-run CSV/JSON and the
figures (:mod:`smampc.experiments.plotting`).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from smampc import __version__
from smampc._lib.outputs import new_run_id, staging, utc_now
from smampc._lib.pool import JobPool
from smampc._lib.provenance import run_metadata, to_json_safe
from smampc._lib.validation import check_int
from smampc.exceptions import IdentificationError, SettingsError
from smampc.experiments import plotting
from smampc.experiments._suite_bounds import (
    _HEURISTIC_STARTS,
    FAST_BOUND,
    FAST_STARTS,
    QUICK_BOUND,
    QUICK_STARTS,
    STEP_FROM_0,
    _bound_cost,
    _bound_job,
    _bound_problems,
    _bound_problems_at,
    bound_problems,
    suite_bounds,
)
from smampc.experiments.bound import BoundSettings, MultiStartBound
from smampc.experiments.controllers import (
    CONTROLLERS,
    QUICK_PMPC,
    lot_fit_at_hold,
    remember_pmpc_fit,
)
from smampc.experiments.fairness import (
    fairness_check,
    pi_anchor_rmse,
)
from smampc.experiments.identify import (
    QUICK_IDENTIFICATION,
    IdentificationSettings,
    IdentifiedRig,
    identify_rig,
)
from smampc.experiments.run import run_experiment
from smampc.experiments.specs import EXPERIMENTS
from smampc.plant import SmaParameters
from smampc.sim import SimResult

if TYPE_CHECKING:
    from smampc.adaptive import AdaptiveGpcSettings

__all__ = ["FAST_BOUND", "FAST_STARTS", "QUICK_BOUND", "QUICK_STARTS", "STEP_FROM_0",
           "OutputTarget", "Suite",
           "bound_problems", "fairness_check", "metrics_document", "pi_anchor_rmse",
           "reproduce_main", "run_suite", "suite_bounds", "suite_metadata", "write_outputs"]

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
    bounds : dict[str, MultiStartBound]
        Best open-loop current found per experiment (:func:`suite_bounds`), plus
        ``"step_from_0s"``: the step with a metric window from t = 0.
    stage_times : dict[str, float]
        Wall time per stage, s.
    fairness : dict
        The fairness check (:func:`fairness_check`): the PI anchor runs of sma-plant.md and
        the earlier staircase identification's PID, measured.
    seed : int
    quick : bool
    quick_pmpc : bool
        The physics MPC ran with :data:`~smampc.experiments.controllers.QUICK_PMPC`.
    written : dict[str, list[Path]]
        Files already written into ``written_to`` (``run:<experiment>_<controller>``,
        ``bound:<key>``, ``figure:<stem>`` → paths; :class:`OutputTarget`).
    written_to : tuple of (Path, str), optional
        Their directory and run id.
    """

    rig: IdentifiedRig
    results: dict[str, dict[str, SimResult]] = field(default_factory=dict)
    metrics: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    bounds: dict[str, MultiStartBound] = field(default_factory=dict)
    stage_times: dict[str, float] = field(default_factory=dict)
    seed: int = 0
    quick: bool = False
    fairness: dict[str, Any] = field(default_factory=dict)
    quick_pmpc: bool = False
    written: dict[str, list[Path]] = field(default_factory=dict)
    written_to: tuple[Path, str] | None = None


@dataclass(frozen=True)
class OutputTarget:
    """Where :func:`run_suite` writes the per-run files and figures as soon as they are ready.

    Attributes
    ----------
    directory : Path
        The output directory of :func:`write_outputs` (``runs/`` and the figures inside).
    run_id : str
        The run id recorded in each per-run JSON.
    formats : tuple of {"png", "svg", "pdf"}
        Figure formats.
    """

    directory: Path
    run_id: str
    formats: tuple[str, ...] = ("png",)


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
    identification: IdentificationSettings | None = None,
    quick_bound: bool = False,
    gpc_settings: AdaptiveGpcSettings | None = None,
    quick_pmpc: bool = False,
    workers: int = 1,
    outputs: OutputTarget | None = None,
) -> Suite:
    """Identify, run every experiment × controller, and compute the bounds.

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
        Compute the best open-loop currents (:func:`suite_bounds`).
    bound_settings : BoundSettings, optional
        One configuration for every experiment (default: :data:`FAST_BOUND`).
    progress : callable, optional
        ``progress(message)`` after each stage, during the identification and after each
        bound's start (stderr in ``smampc reproduce``).
    identification : IdentificationSettings, optional
        Default: :class:`~smampc.experiments.IdentificationSettings` (``smampc reproduce
        --quick`` passes :data:`~smampc.experiments.QUICK_IDENTIFICATION`).
    quick_bound : bool
        Without ``bound_settings``: the short bound configuration :data:`QUICK_BOUND` from
        the :data:`QUICK_STARTS` only — an achievable tracking, a weaker upper estimate of the
        best one than the default configuration.
    gpc_settings : AdaptiveGpcSettings, optional
        The adaptive GPC's settings (a design's, :meth:`smampc.design.Design.experiment_inputs`);
        default :func:`~smampc.experiments.identify.default_gpc_settings`.
    quick_pmpc : bool
        The physics MPC with :data:`~smampc.experiments.controllers.QUICK_PMPC` (one
        Gauss–Newton iteration from one start; ``smampc reproduce --quick`` passes it).
    workers : int
        Processes for the physics MPC's fit, the closed-loop runs, the bounds, the fairness
        check and the figures (1: all in this process). With more, each is one job for one
        pool of forked processes (POSIX ``fork``; elsewhere the suite runs in this process),
        started as soon as what it needs is known: the physics MPC's fit and the bounds from
        heuristic starts (:data:`QUICK_STARTS`) once the hold current is (while this process
        goes on identifying the model), the runs once the model is, an experiment's figures
        and bounds from its runs as soon as those runs are done; the most costly ready job
        first. Every job computes exactly what it computes in this process, so the results
        do not depend on ``workers`` or on the order the jobs finish in.
    outputs : OutputTarget, optional
        Write each run's and each bound's CSV/JSON and draw the figures into
        ``outputs.directory`` as soon as they are ready (:func:`write_outputs` into the same
        directory with the same run id then writes only the rest).

    Returns
    -------
    Suite
        The rig, every run and its metrics, the bounds, the fairness check, stage times.

    Raises
    ------
    IdentificationError
        The identified model fails the model check (:func:`~smampc.experiments.identify_rig`).
    """
    say = _quiet if progress is None else progress
    names = tuple(EXPERIMENTS) if experiments is None else experiments
    workers = check_int("workers", workers, 1, 64)
    table = FAST_BOUND
    starts = FAST_STARTS
    if quick_bound and bound_settings is None:
        table, starts = QUICK_BOUND, QUICK_STARTS
    jobs = _SuiteJobs(names, seed=seed, quick=quick, quick_pmpc=quick_pmpc, bounds=bounds,
                      bound_settings=bound_settings, table=table, starts=starts, say=say,
                      outputs=outputs)
    t0 = time.perf_counter()
    with JobPool(workers, {"say": say}, eager=True) as pool:
        jobs.pool = pool
        if outputs is not None and pool.forked:
            # the workers fork now and import matplotlib (one job each, most likely) while
            # this process settles the wire
            for i in range(workers):
                pool.submit(("warm_up", i), _warm_up_job, math.inf)
        say("[identification] settling currents, excitation, fit, PID design ...")
        # the jobs that need only the hold current (the physics MPC's fit; bounds from
        # heuristic starts) start in the workers while this process identifies the model
        rig = identify_rig(params, seed=seed, settings=identification, progress=say,
                           gpc_settings=gpc_settings, on_settled=jobs.settled)
        pool.eager = False  # from here on the most costly ready job starts first
        suite = jobs.start(rig)
        suite.stage_times["identification"] = time.perf_counter() - t0
        say(f"[identification] {suite.stage_times['identification']:.1f} s: DC gain "
            f"{rig.model.dc_gain:.3g} mm/A, hold current {rig.hold_current:.4f} A")
        pool.drain(jobs.done)
    t1 = t0 + suite.stage_times["identification"]
    # the results in the canonical order (experiments × controllers), whatever finished first
    suite.results = {n: {c: suite.results[n][c] for c in CONTROLLERS} for n in names}
    suite.metrics = {n: {c: suite.metrics[n][c] for c in CONTROLLERS} for n in names}
    for name in names:  # the runs' own wall times (they overlap when workers > 1)
        suite.stage_times[f"runs:{name}"] = sum(
            r.metadata["wall_time_s"] for r in suite.results[name].values())
    suite.stage_times["runs"] = max(jobs.t_ran.values(), default=time.perf_counter()) - t1
    if bounds:
        suite.bounds = {k: jobs.found[k] for k in bound_problems(names, quick=quick)}
        suite.stage_times["bounds"] = max(jobs.t_found.values()) - t1
    suite.stage_times["pool"] = time.perf_counter() - t1
    suite.fairness = jobs.fairness[0]
    return suite


class _SuiteJobs:
    """:func:`run_suite`'s jobs: what each needs, when it can start, what it starts when done.

    A job is a tuple whose first item names it: ``("pmpc_fit", ...)``, ``("bound", key,
    problem)``, ``("fairness", quick, seed, rig)``, ``("figure", stem, part, out, formats)``
    or a run ``(experiment, controller, seed, quick, quick_pmpc, rig, fit)``; each carries
    what it needs (forked workers start before the rig is identified).
    """

    def __init__(self, names: tuple[str, ...], *, seed: int, quick: bool, quick_pmpc: bool,
                 bounds: bool, bound_settings: BoundSettings | None,
                 table: dict[str, BoundSettings], starts: tuple[str, ...], say: Progress,
                 outputs: OutputTarget | None) -> None:
        self.names, self.seed, self.quick, self.quick_pmpc = names, seed, quick, quick_pmpc
        self.bounds, self.bound_settings, self.table, self.starts = (bounds, bound_settings,
                                                                     table, starts)
        self.say, self.outputs = say, outputs
        self.pool: JobPool | None = None
        self.suite: Suite | None = None
        self.held: tuple[float, SmaParameters] | None = None
        self.fit: Any = None
        self.early_bounds = False
        self.left = {name: len(CONTROLLERS) for name in names}
        self.n_runs = len(names) * len(CONTROLLERS)
        self.finished = 0
        self.found: dict[str, MultiStartBound] = {}
        self.fairness: list[dict[str, Any]] = []
        self.t_ran: dict[str, float] = {}
        self.t_found: dict[str, float] = {}
        self.figures = ({} if outputs is None else
                        {s: n for s, n in plotting.FIGURE_INPUTS.items()
                         if set(n[0]) <= set(names)})

    def _submit(self, jobs: list[tuple[Any, Callable[[Any], Any], float]]) -> None:
        assert self.pool is not None
        for job, fn, cost in jobs:
            self.pool.submit(job, fn, cost)

    def settled(self, hold: float, initial: SmaParameters) -> None:
        """The hold current is known: the physics MPC's fit and the bounds from heuristic
        starts can start."""
        self.held = (hold, initial)
        todo: list[tuple[Any, Callable[[Any], Any], float]] = []
        if "pmpc" in CONTROLLERS:
            todo.append((("pmpc_fit", initial, hold, self.seed, initial.i_max, initial.dt),
                         _pmpc_fit_job, math.inf))
        if self.bounds and all(st in _HEURISTIC_STARTS for st in self.starts):
            self.early_bounds = True
            problems = _bound_problems_at(initial, hold, self.seed, self.quick, self.names,
                                          None, None, settings=self.bound_settings,
                                          configuration=self.table, starts=self.starts,
                                          progress=self.say)
            todo += [(("bound", k, pr), _bound_job, _bound_cost(pr)) for k, pr in
                     problems.items()]
        self._submit(todo)

    def start(self, rig: IdentifiedRig) -> Suite:
        """The rig is identified: the runs and the fairness check can start."""
        if self.held is None or (self.held[0], self.held[1]) != (rig.hold_current,
                                                                 rig.initial_params):
            raise RuntimeError("identify_rig reported another hold state than it returned")
        self.suite = Suite(rig=rig, seed=self.seed, quick=self.quick,
                           quick_pmpc=self.quick_pmpc)
        if self.outputs is not None:
            (self.outputs.directory / "runs").mkdir(parents=True, exist_ok=True)
            self.suite.written_to = (self.outputs.directory, self.outputs.run_id)
        fairness_cost = 2.0 if self.quick else 20.0
        self._submit([(("fairness", self.quick, self.seed, rig), _fairness_job,
                       fairness_cost)])
        self._submit(self._runs(c for c in CONTROLLERS if c != "pmpc"))
        return self.suite

    def _runs(self, ctrls: Any) -> list[tuple[Any, Callable[[Any], Any], float]]:
        assert self.suite is not None
        rig = self.suite.rig
        cs = tuple(ctrls)
        return [((name, c, self.seed, self.quick, self.quick_pmpc, rig,
                  self.fit if c == "pmpc" else None), _run_job, self._run_cost(name, c))
                for name in self.names for c in cs]

    def _run_cost(self, name: str, ctrl: str) -> float:
        per_s = _RUN_COST_QUICK_PMPC if ctrl == "pmpc" and self.quick_pmpc else \
            _RUN_COST.get(ctrl, 1.0)
        return per_s * EXPERIMENTS[name].run_duration(self.quick)

    def done(self, job: tuple[Any, ...], out: Any) -> list[tuple[Any, Any, float]]:
        """Record a finished job; return the jobs it made ready."""
        suite = self.suite
        assert suite is not None
        kind = job[0]
        if kind == "pmpc_fit":
            self.fit = out
            remember_pmpc_fit(suite.rig, out)
            return self._runs(("pmpc",))
        if kind == "fairness":
            self.fairness.append(out[0])
            suite.stage_times["fairness"] = out[1]
            self.say(f"[fairness] PI anchor 80 s {out[0]['anchor']['80']['rmse_mm']:.4f} mm, "
                     f"20 s {out[0]['anchor']['20']['rmse_mm']:.4f} mm ({out[1]:.1f} s)")
            return []
        if kind == "warm_up":
            return []
        if kind == "figure":
            suite.written[f"figure:{job[1]}"] = out
            return []
        if kind == "bound":
            key = job[1]
            self.found[key] = out
            self.t_found[key] = time.perf_counter()
            lo, hi = out.spread_mm
            self.say(f"[bound] {key}: best {out.rmse_mm:.4f} mm (spread {lo:.4f} … "
                     f"{hi:.4f}, noise floor {out.noise_floor_mm:.4f}; "
                     f"{out.wall_time_s:.1f} s)")
            self._write_bound(key, out)
            return self._figures()
        self.finished += 1
        res, met = out
        name, ctrl = job[0], job[1]
        suite.results.setdefault(name, {})[ctrl] = res
        suite.metrics.setdefault(name, {})[ctrl] = met
        self.say(f"[{self.finished}/{self.n_runs}] {name:7s} {ctrl:5s} RMSE "
                 f"{met['rmse_mm']:.4f} mm ({res.metadata['wall_time_s']:.1f} s)")
        self._write_run(name, ctrl, res)
        self.left[name] -= 1
        if self.left[name]:
            return []
        self.t_ran[name] = time.perf_counter()
        todo = self._figures()
        if self.bounds and not self.early_bounds:
            problems = _bound_problems(suite, (name,), settings=self.bound_settings,
                                       configuration=self.table, starts=self.starts,
                                       progress=self.say)
            todo += [(("bound", k, pr), _bound_job, _bound_cost(pr)) for k, pr in
                     problems.items()]
        return todo

    def _write_run(self, name: str, ctrl: str, res: SimResult) -> None:
        if self.outputs is None:
            return
        runs = self.outputs.directory / "runs"
        res.metadata["run_id"] = self.outputs.run_id
        res.to_csv(runs / f"{name}_{ctrl}.csv")
        res.to_json(runs / f"{name}_{ctrl}.json")
        assert self.suite is not None
        self.suite.written[f"run:{name}_{ctrl}"] = [runs / f"{name}_{ctrl}.csv",
                                                    runs / f"{name}_{ctrl}.json"]

    def _write_bound(self, key: str, ms: MultiStartBound) -> None:
        if self.outputs is None:
            return
        runs = self.outputs.directory / "runs"
        best = ms.best()[1]
        best.result.metadata["run_id"] = self.outputs.run_id
        best.result.to_csv(runs / f"{key}_bound.csv")
        best.result.to_json(runs / f"{key}_bound.json")
        assert self.suite is not None
        self.suite.written[f"bound:{key}"] = [runs / f"{key}_bound.csv",
                                              runs / f"{key}_bound.json"]

    def _figures(self) -> list[tuple[Any, Any, float]]:
        """The figures whose runs (and bounds) are all done, as jobs."""
        suite = self.suite
        if self.outputs is None or suite is None:
            return []
        todo: list[tuple[Any, Any, float]] = []
        for stem, (exps, bnds) in list(self.figures.items()):
            if any(e in self.left and self.left[e] for e in exps):
                continue
            if self.bounds and any(b in self.names and b not in self.found for b in bnds):
                continue
            del self.figures[stem]
            part = Suite(rig=suite.rig, seed=suite.seed, quick=suite.quick,
                         quick_pmpc=suite.quick_pmpc,
                         results={e: {c: suite.results[e][c] for c in CONTROLLERS}
                                  for e in exps},
                         bounds={b: self.found[b] for b in bnds if b in self.found})
            todo.append((("figure", stem, part, self.outputs.directory,
                          self.outputs.formats), _figure_job, _FIGURE_COST))
        return todo


def _run_job(job: tuple[Any, ...]) -> tuple[SimResult, dict[str, float]]:
    """One closed-loop run ``(experiment, controller, seed, quick, quick_pmpc, rig, fit)``
    (``fit``: the physics MPC's lot fit of ``rig``, or None)."""
    name, ctrl, seed, quick, quick_pmpc, rig, fit = job
    if fit is not None:
        remember_pmpc_fit(rig, fit)
    return run_experiment(name, ctrl, rig.params, seed=seed, rig=rig, quick=quick,
                          quick_pmpc=quick_pmpc)


def _pmpc_fit_job(job: tuple[Any, ...]) -> Any:
    """``("pmpc_fit", initial_params, hold, seed, i_max, dt)`` →
    :func:`~smampc.experiments.controllers.lot_fit_at_hold`."""
    _, initial, hold, seed, i_max, dt = job
    return lot_fit_at_hold(initial, hold, seed=seed, i_max=i_max, dt=dt)


def _fairness_job(job: tuple[Any, ...]) -> tuple[dict[str, Any], float]:
    """``("fairness", quick, seed, rig)`` → (:func:`fairness_check`, its wall time s)."""
    t0 = time.perf_counter()
    out = fairness_check(Suite(rig=job[3], seed=job[2]), quick=job[1])
    return out, time.perf_counter() - t0


def _warm_up_job(job: tuple[str, int]) -> None:
    """``("warm_up", i)``: :func:`~smampc.experiments.plotting.warm_up`."""
    plotting.warm_up()


def _figure_job(job: tuple[Any, ...]) -> list[Path]:
    """``("figure", stem, part, out, formats)``: draw one figure of the suite ``part``."""
    _, stem, part, out, formats = job
    return plotting.draw_figure(part, stem, out, formats=formats)


#: Estimated cost (s of one loaded core) per simulated second of a closed-loop run, per
#: controller (measured on the quick runs), only to start the longest jobs first.
_RUN_COST: dict[str, float] = {"pmpc": 0.2, "cgpc": 0.04, "gpc": 0.006, "pid": 0.006}
#: The physics MPC with its quick tuning (:data:`QUICK_PMPC`).
_RUN_COST_QUICK_PMPC = 0.04
#: A figure's estimated cost (s of one loaded core).
_FIGURE_COST = 0.8
def suite_metadata(suite: Suite) -> dict[str, Any]:
    """:func:`smampc._lib.provenance.run_metadata` of the suite: seed, quick, tuning, run id.

    The tuning records the adaptive controllers' settings, the PID's gains, the
    identification settings and each controller's reference preview (s).

    Parameters
    ----------
    suite : Suite
        The suite.

    Returns
    -------
    dict
        The run record (versions, git commit, run id, seed, quick, tuning).
    """
    rig = suite.rig
    d = rig.pid_design
    per = next(iter(suite.results.values())) if suite.results else {}
    preview = {c: float(r.metadata.get("controller_horizon", 0)) * r.dt for c, r in per.items()}
    tuning = {"gpc": rig.gpc_settings, "cgpc": {"law": "qp"},
              "pid": {"kp": d.kp, "ki": d.ki, "kd": d.kd, "method": d.method},
              "identification": rig.settings, "preview_s": preview}
    if suite.quick_pmpc:
        tuning["pmpc_quick"] = dict(QUICK_PMPC)
    return run_metadata(seed=suite.seed, tuning=tuning, quick=suite.quick)


def metrics_document(suite: Suite, run: dict[str, Any] | None = None) -> dict[str, Any]:
    """``{experiment: {controller: {metric: value}}}`` plus the bounds and ratios.

    ``run`` (default :func:`suite_metadata`) is stored under the key ``"run"``. Non-finite
    numbers follow the toolbox's JSON rule (``smampc._lib.provenance``): ``null`` (NaN, e.g.
    the overshoot of a sine) and for ±∞ a sibling ``<metric>_nonfinite``. With bounds, each
    experiment has ``bound``
    (:meth:`~smampc.experiments.bound.MultiStartBound.summary`: best, spread, noise floor,
    every start) and each controller ``rmse_ratio_to_bound``, taken against the best current
    found **without** that controller's own current as a warm start
    (``bound_for_ratio``: that start and its RMSE), and ``below_bound`` (true when the
    controller beats it: then the bound is no limit); the step also has
    ``bound_from_0s`` (window from t = 0).

    Parameters
    ----------
    suite : Suite
        The suite.
    run : dict, optional
        The run record.

    Returns
    -------
    dict
        JSON-safe (no NaN or ±∞), the content of ``metrics.json``.
    """
    doc: dict[str, Any] = {}
    for name, per in suite.metrics.items():
        doc[name] = {}
        b = suite.bounds.get(name)
        for ctrl, met in per.items():
            entry: dict[str, Any] = dict(met)
            if b is not None:
                start, ref = b.bound_for(ctrl)
                entry["rmse_ratio_to_bound"] = b.ratio(ctrl, met["rmse_mm"])
                entry["bound_for_ratio"] = {"start": start, "rmse_mm": ref.rmse_mm}
                entry["below_bound"] = bool(met["rmse_mm"] < ref.rmse_mm)
            doc[name][ctrl] = entry
        if b is not None:
            doc[name]["bound"] = dict(b.summary())
        if name == "step" and STEP_FROM_0 in suite.bounds:
            doc[name]["bound_from_0s"] = dict(suite.bounds[STEP_FROM_0].summary())
    doc["run"] = suite_metadata(suite) if run is None else run
    return dict(to_json_safe(doc))


def write_outputs(suite: Suite, out: Path, *, progress: Progress | None = None,
                  run: dict[str, Any] | None = None,
                  formats: tuple[str, ...] = ("png",), workers: int = 1) -> None:
    """Write ``metrics.json``, ``report.md``, ``runs/*.csv|json`` and the figures.

    The run record (:func:`suite_metadata`: run id, versions, git commit, seed, tuning),
    updated with ``run`` (``smampc reproduce`` passes its id, seed, version and times; its
    ``id`` is the run id), becomes the ``"run"`` entry of ``metrics.json``, the "Run" section
    and the last line of ``report.md``, and ``run_id`` in the metadata of every per-run
    JSON. ``metrics.json`` is written last. What :func:`run_suite` already wrote into
    ``out`` for the same run id (its ``outputs``: per-run files and figures) is not written
    again.

    Parameters
    ----------
    suite : Suite
        The suite's results.
    out : Path
        Output directory (created).
    progress : callable, optional
        ``progress(message)`` when done.
    run : dict, optional
        The run record's updates (``smampc reproduce``'s id, seed, version and times).
    formats : tuple of {"png", "svg", "pdf"}
        Figure formats.
    workers : int
        Processes that draw the figures (:func:`~smampc.experiments.plotting.write_figures`).
    """
    say = _quiet if progress is None else progress
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = out / "runs"
    runs.mkdir(exist_ok=True)
    record = suite_metadata(suite)
    if run is not None:
        record.update(run)
        if "id" in run:
            record["run_id"] = run["id"]
    # what run_suite already wrote here for this run (OutputTarget) is not written again
    done = suite.written if suite.written_to == (out, record["run_id"]) else {}
    for name, per in suite.results.items():
        for ctrl, res in per.items():
            if f"run:{name}_{ctrl}" in done:
                continue
            res.metadata["run_id"] = record["run_id"]
            res.to_csv(runs / f"{name}_{ctrl}.csv")
            res.to_json(runs / f"{name}_{ctrl}.json")
    for name, b in suite.bounds.items():
        if f"bound:{name}" in done:
            continue
        best = b.best()[1]
        best.result.metadata["run_id"] = record["run_id"]
        best.result.to_csv(runs / f"{name}_bound.csv")
        best.result.to_json(runs / f"{name}_bound.json")
    doc = metrics_document(suite, record)
    suite.stage_times["outputs:data"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    drawn = {k.split(":", 1)[1]: v for k, v in done.items() if k.startswith("figure:")}
    figures = plotting.write_figures(suite, out, formats=formats, workers=workers,
                                     drawn=drawn)
    suite.stage_times["outputs:figures"] = time.perf_counter() - t1
    report = plotting.report_markdown(suite, figures, run=record)
    if run is not None:
        report += (f"\nRun {run['id']}: smampc {run['smampc_version']}, seed {run['seed']}"
                   f"{', quick' if run.get('quick') else ''}.\n")
    (out / "report.md").write_text(report)
    (out / "metrics.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    say(f"[outputs] {len(figures)} figures, metrics.json, report.md in {out} "
        f"({time.perf_counter() - t0:.1f} s)")


class _Unpublished(Exception):
    """The suite failed before it had results: nothing is published."""


def _stage_line(suite: Suite, outputs_s: float, wall_s: float) -> str:
    """The progress line with each stage's wall time and the CPU time of the whole run."""
    import resource

    cpu = sum(getattr(resource.getrusage(who), f) for who in
              (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN) for f in ("ru_utime", "ru_stime"))
    st = suite.stage_times
    parts = [f"identification {st['identification']:.1f} s",
             f"runs {st['runs']:.1f} s"]
    if "bounds" in st:
        parts.append(f"bounds {st['bounds']:.1f} s")
    parts += [f"runs, bounds and figures {st['pool']:.1f} s",
              f"the rest of the outputs {outputs_s:.1f} s"]
    return (f"[stages] {', '.join(parts)} (after the identification, overlapping); "
            f"total {wall_s:.1f} s wall; CPU {cpu:.1f} s (this process since its start, and "
            "its workers)")


def _stage(msg: str) -> None:
    """``smampc reproduce``'s progress: one line on stderr, flushed."""
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


def reproduce_main(out: Path, *, quick: bool = False, seed: int = 0,
                   formats: tuple[str, ...] = ("png",),
                   config: str | os.PathLike[str] | None = None, workers: int = 1) -> int:
    """``smampc reproduce``: the whole suite, figures, ``metrics.json`` and ``report.md``.

    Parameters
    ----------
    out : Path
        Output directory (created). The results are written into a staging directory
        inside it and moved into place at the end, ``metrics.json`` last: an interrupted
        run leaves the previous complete results, or no ``metrics.json`` — never one that
        describes other files. ``metrics.json["run"]`` holds the run's ``id``, ``seed``,
        ``quick``, ``smampc_version`` and UTC start/finish times.
    quick : bool
        Shortened runs, a shortened identification
        (:data:`~smampc.experiments.QUICK_IDENTIFICATION`: 30 s settles, 800 samples) and a
        shortened bound (:data:`QUICK_BOUND` from :data:`QUICK_STARTS`; it may stop at its
        iteration cap, which is not a failure here) and the physics MPC's quick tuning
        (:data:`~smampc.experiments.controllers.QUICK_PMPC`).
    seed : int
        Sensor-noise seed.
    formats : tuple of {"png", "svg", "pdf"}
        Figure formats.
    config : path, optional
        A design file (:func:`smampc.design.load_design`): the rig's sample time and current
        limit, the identified orders and the adaptive GPC's settings are the design's
        (:meth:`~smampc.design.Design.experiment_inputs`); the other controllers are designed
        from the identification as usual.
    workers : int
        Processes for the runs, the bounds and the figures (:func:`run_suite`: each job
        starts as soon as its inputs are known, the figures and per-run files are written
        as they are ready; the numbers and the files do not depend on it). The progress
        ends with a ``[stages]`` line: each stage's wall time and the CPU time of the run.

    Returns
    -------
    int
        Exit code: 0 on success, 1 if the identification failed or a bound optimisation did
        not converge (the outputs are still written and say so), 2 on an invalid ``seed``
        (one line on stderr, nothing written).
    """
    try:
        seed = check_int("seed", seed, 0)
        workers = check_int("workers", workers, 1, 64)
        bad = [f for f in formats if f not in plotting.FIGURE_FORMATS]
        if bad or not formats:
            raise SettingsError(f"formats={list(formats)!r}: each must be one of "
                                f"{plotting.FIGURE_FORMATS}")
    except (TypeError, ValueError) as exc:
        print(f"smampc reproduce: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    out = Path(out)
    run_id = new_run_id()
    run: dict[str, Any] = {"id": run_id, "seed": seed, "quick": bool(quick),
                           "smampc_version": __version__, "started_utc": utc_now()}
    _stage(f"[run] {run['id']} (seed {seed}{', quick' if quick else ''}), "
           f"smampc {__version__}")
    if quick:
        _stage("[quick] shortened runs, identification and bound; physics MPC with its "
               f"embedded tuning (N = {QUICK_PMPC['horizon']}, {QUICK_PMPC['n_substeps']} RK4 "
               f"steps per sample, {QUICK_PMPC['gn_iterations']} Gauss–Newton iteration from "
               f"{QUICK_PMPC['n_starts']} start)")
    # --quick: shortened identification and bound (said in the progress and the README)
    ident = QUICK_IDENTIFICATION if quick else None
    params = gpc = None
    if config is not None:
        from smampc.design import load_design

        params, ident, gpc = load_design(config).experiment_inputs(ident)
        _stage(f"[config] {config}: dt {gpc.dt:g} s, u_max {gpc.u_max:g} A, orders "
               f"na={gpc.na} nb={gpc.nb} d={gpc.delay}")
    existed = out.exists()
    try:
        # published only when everything is written; the per-run files and the figures are
        # written into the staging directory as soon as each is ready
        with staging(out, run_id) as stage:
            try:
                suite = run_suite(seed=seed, quick=quick, progress=_stage, params=params,
                                  identification=ident, quick_bound=quick, gpc_settings=gpc,
                                  quick_pmpc=quick, workers=workers,
                                  outputs=OutputTarget(stage, run_id, tuple(formats)))
            except IdentificationError as exc:
                raise _Unpublished(str(exc)) from exc
            run["finished_utc"] = utc_now()
            t_out = time.perf_counter()
            write_outputs(suite, stage, progress=_stage, run=run, formats=formats,
                          workers=workers)
    except _Unpublished as exc:
        if not existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        _stage(f"identification failed: {exc}")
        return 1
    _stage(f"[outputs] published in {out} (run {run_id})")
    wall = time.perf_counter() - t0
    _stage(_stage_line(suite, time.perf_counter() - t_out, wall))
    print(f"total wall time {wall:.1f} s")
    # a start that stops at its iteration cap (the quick bound's, by design) is a normal stop
    ok = all(b.success for b in suite.bounds.values())
    return 0 if ok else 1
