"""The whole suite behind ``smampc reproduce`` (:func:`reproduce_main`).

:func:`run_suite` identifies the rig, runs every experiment with every controller, and the
best open-loop current found for each experiment (:func:`suite_bounds`, the fast
configuration :data:`FAST_BOUND` from the hold current and the best controller's current);
:func:`write_outputs` writes ``metrics.json``, ``report.md``, per-run CSV/JSON and the
figures (:mod:`smampc.experiments.plotting`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from smampc import __version__
from smampc._lib.outputs import new_run_id, staging, utc_now
from smampc._lib.pool import INHERITED, map_jobs, run_dynamic
from smampc._lib.provenance import run_metadata, to_json_safe
from smampc._lib.validation import check_int
from smampc.exceptions import IdentificationError, SettingsError
from smampc.experiments import plotting
from smampc.experiments.bound import BoundSettings, MultiStartBound, multistart_bound, warm_starts
from smampc.experiments.controllers import (
    CONTROLLERS,
    QUICK_PMPC,
    StartFromHold,
    make_controller,
)
from smampc.experiments.identify import (
    QUICK_IDENTIFICATION,
    IdentificationSettings,
    IdentifiedRig,
    identify_rig,
)
from smampc.experiments.run import run_experiment
from smampc.experiments.specs import EXPERIMENTS
from smampc.metrics import compute_metrics
from smampc.pid import Pid
from smampc.plant import SmaActuator, SmaParameters
from smampc.sim import Reference, SimResult, Sine, Step, simulate_closed_loop

if TYPE_CHECKING:
    from smampc.adaptive import AdaptiveGpcSettings

__all__ = ["FAST_BOUND", "FAST_STARTS", "QUICK_BOUND", "QUICK_STARTS", "STEP_FROM_0", "Suite",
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
        Processes for the closed-loop runs, the bounds and the fairness check (1: all in
        this process). With more, each run, each bound and the fairness check is one job for
        one pool of forked processes (POSIX ``fork``; elsewhere the suite runs in this
        process): the runs longest first, an experiment's bounds as soon as its runs are
        done. Every job computes exactly what it computes in this process, so the results do
        not depend on ``workers`` or on the order the jobs finish in.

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
    t0 = time.perf_counter()
    say("[identification] settling currents, excitation, fit, PID design ...")
    rig = identify_rig(params, seed=seed, settings=identification, progress=say,
                       gpc_settings=gpc_settings)
    suite = Suite(rig=rig, seed=seed, quick=quick, quick_pmpc=quick_pmpc)
    suite.stage_times["identification"] = time.perf_counter() - t0
    say(f"[identification] {suite.stage_times['identification']:.1f} s: DC gain "
        f"{rig.model.dc_gain:.3g} mm/A, hold current {rig.hold_current:.4f} A")
    workers = check_int("workers", workers, 1, 64)
    runs = [(name, ctrl, seed, quick, quick_pmpc) for name in names for ctrl in CONTROLLERS]
    left = {name: len(CONTROLLERS) for name in names}
    finished = [0]
    table = FAST_BOUND
    starts = FAST_STARTS
    if quick_bound and bound_settings is None:
        table, starts = QUICK_BOUND, QUICK_STARTS
    found: dict[str, MultiStartBound] = {}
    fairness: list[dict[str, Any]] = []
    t_ran: dict[str, float] = {}

    def done(job: tuple[Any, ...], out: Any) -> list[tuple[Any, Callable[[Any], Any]]]:
        """Record a finished job; an experiment whose runs are all done gets its bounds."""
        if job[0] == "fairness":
            fairness.append(out[0])
            suite.stage_times["fairness"] = out[1]
            say(f"[fairness] PI anchor 80 s {out[0]['anchor']['80']['rmse_mm']:.4f} mm, "
                f"20 s {out[0]['anchor']['20']['rmse_mm']:.4f} mm ({out[1]:.1f} s)")
            return []
        if job[0] == "bound":
            found[job[1]] = out
            lo, hi = out.spread_mm
            say(f"[bound] {job[1]}: best {out.rmse_mm:.4f} mm (spread {lo:.4f} … {hi:.4f}, "
                f"noise floor {out.noise_floor_mm:.4f}; {out.wall_time_s:.1f} s)")
            return []
        finished[0] += 1
        res, met = out
        name, ctrl = job[0], job[1]
        suite.results.setdefault(name, {})[ctrl] = res
        suite.metrics.setdefault(name, {})[ctrl] = met
        say(f"[{finished[0]}/{len(runs)}] {name:7s} {ctrl:5s} RMSE {met['rmse_mm']:.4f} mm "
            f"({res.metadata['wall_time_s']:.1f} s)")
        left[name] -= 1
        if left[name]:
            return []
        t_ran[name] = time.perf_counter()
        if not bounds:
            return []
        problems = _bound_problems(suite, (name,), settings=bound_settings,
                                   configuration=table, starts=starts, progress=say)
        return [(("bound", key, problem), _bound_job) for key, problem in problems.items()]

    t1 = time.perf_counter()
    if workers > 1 and "pmpc" in CONTROLLERS:
        # once, here: the forked workers inherit the cached fit and the compiled predictor
        make_controller("pmpc", rig, rig.params, quick=quick_pmpc)
    # the longest jobs first (the physics MPC's, the longest experiments), so that the pool
    # is not left with one long run at the end; the fairness check runs beside them
    order = sorted(runs, key=lambda j: (-_RUN_COST.get(j[1], 1.0) * _EXPERIMENT_COST.get(
        j[0], 1.0), runs.index(j)))
    initial: list[tuple[Any, Callable[[Any], Any]]] = [(j, _run_job) for j in order]
    initial.insert(min(2, len(initial)), (("fairness", quick, seed), _fairness_job))
    run_dynamic(initial, workers, done, {"rig": rig, "say": say})
    # the results in the canonical order (experiments × controllers), whatever finished first
    suite.results = {n: {c: suite.results[n][c] for c in CONTROLLERS} for n in names}
    suite.metrics = {n: {c: suite.metrics[n][c] for c in CONTROLLERS} for n in names}
    for name in names:  # the runs' own wall times (they overlap when workers > 1)
        suite.stage_times[f"runs:{name}"] = sum(
            r.metadata["wall_time_s"] for r in suite.results[name].values())
    suite.stage_times["runs"] = max(t_ran.values(), default=time.perf_counter()) - t1
    if bounds:
        suite.bounds = {k: found[k] for k in bound_problems(names, quick=quick)}
        suite.stage_times["bounds"] = time.perf_counter() - t1 - suite.stage_times["runs"]
    suite.fairness = fairness[0]
    return suite


#: The fast bound configuration of ``smampc reproduce`` per experiment: current blocks
#: (samples), IPOPT iterations and the optimisation model's RK4 step (one per sample: the
#: bound is re-simulated on the true plant anyway); ``smampc bound`` runs the full
#: multi-start study.
FAST_BOUND: dict[str, BoundSettings] = {
    "pulse": BoundSettings(block=5, max_iter=60, max_substep=0.1),
    "step": BoundSettings(block=5, max_iter=60, max_substep=0.1),
    "sine20": BoundSettings(block=5, max_iter=60, max_substep=0.1),
    "sine80": BoundSettings(block=20, max_iter=40, max_substep=0.1),
}
#: Warm starts of the fast configuration: cut-to-0 A and full-heat pulses
#: (:func:`~smampc.experiments.bound.warm_starts`) and ``"best"``, the best controller's
#: applied current.
FAST_STARTS: tuple[str, ...] = ("pulses", "best")
#: The quick configuration of ``smampc reproduce --quick``: coarser current blocks, at most 20
#: IPOPT iterations, from :data:`QUICK_STARTS` only (an achievable tracking, a weaker estimate
#: of the best one; IPOPT usually stops at its iteration cap).
QUICK_BOUND: dict[str, BoundSettings] = {
    "pulse": BoundSettings(block=10, max_iter=20, max_substep=0.1),
    "step": BoundSettings(block=10, max_iter=20, max_substep=0.1),
    "sine20": BoundSettings(block=10, max_iter=20, max_substep=0.1),
    "sine80": BoundSettings(block=40, max_iter=20, max_substep=0.1),
}
#: Warm start of the quick configuration: the full-heat / cut-to-0 A pulses (no controller's
#: current, so every controller's ratio has a bound that is not its own).
QUICK_STARTS: tuple[str, ...] = ("pulses",)
#: Key of the step's second bound, whose window opens at t = 0 (before the step).
STEP_FROM_0 = "step_from_0s"


def bound_problems(names: tuple[str, ...], *, quick: bool
                   ) -> dict[str, tuple[str, Reference, float, tuple[float, float]]]:
    """``key → (experiment, reference, duration, window)`` of every bound the suite reports.

    Every experiment with its own metric window, and the step a second time with a window
    from t = 0: with preview, an open-loop current can heat before the step so that the
    rise is over when the suite's window opens at the step time — its bound there is the
    sensor-noise floor and says nothing about the rise; from t = 0 the early heating is
    paid for and the bound measures how fast the wire can follow the step.

    Parameters
    ----------
    names : tuple of str
        Experiments (keys of :data:`~smampc.experiments.EXPERIMENTS`).
    quick : bool
        The shortened runs' durations.

    Returns
    -------
    dict
        ``key → (experiment, reference, duration s, metric window (t0, t1) s)``; the keys
        are the experiments and :data:`STEP_FROM_0`.
    """
    out: dict[str, tuple[str, Reference, float, tuple[float, float]]] = {}
    for name in names:
        spec = EXPERIMENTS[name]
        out[name] = (name, spec.reference, spec.run_duration(quick), spec.window)
        if isinstance(spec.reference, Step):
            out[STEP_FROM_0] = (name, spec.reference, spec.run_duration(quick),
                                (0.0, spec.window[1]))
    return out


def suite_bounds(suite: Suite, names: tuple[str, ...], *,
                 settings: BoundSettings | None = None,
                 configuration: dict[str, BoundSettings] | None = None,
                 starts: tuple[str, ...] = FAST_STARTS,
                 progress: Progress | None = None,
                 workers: int = 1) -> dict[str, MultiStartBound]:
    """The best open-loop current found for each experiment of ``suite``.

    Parameters
    ----------
    suite : Suite
        With the controllers' runs (their applied currents are warm starts).
    names : tuple of str
        Experiments.
    settings : BoundSettings, optional
        For every experiment (default: ``configuration`` per experiment).
    configuration : dict, optional
        Settings per experiment (default :data:`FAST_BOUND`).
    starts : tuple of str
        Warm starts: names of :func:`smampc.experiments.bound.warm_starts` (``"hold"``, ``"cut"``,
        ``"pulses"``), controller names, ``"controllers"`` (every controller) or ``"best"``
        (the controller with the lowest RMSE on that experiment).
    progress : callable, optional
        ``progress(message)`` before and after each bound and per start.
    workers : int
        Processes: one bound per job (see :func:`run_suite`; the results do not depend on it).

    Returns
    -------
    dict of str to MultiStartBound
        By the keys of :func:`bound_problems`.

    Raises
    ------
    SettingsError
        A name in ``starts`` that is none of the above.
    """
    say = _quiet if progress is None else progress
    problems = _bound_problems(suite, names, settings=settings, configuration=configuration,
                               starts=starts, progress=say)

    def found(key: str, ms: MultiStartBound) -> None:
        lo, hi = ms.spread_mm
        say(f"[bound] {key}: best {ms.rmse_mm:.4f} mm (spread {lo:.4f} … {hi:.4f}, noise "
            f"floor {ms.noise_floor_mm:.4f}; {ms.wall_time_s:.1f} s)")

    keys = [("bound", key, problem) for key, problem in problems.items()]
    found_all = map_jobs(_bound_job, keys, workers, lambda job, ms: found(job[1], ms),
                          {"say": say})
    return {job[1]: ms for job, ms in zip(keys, found_all, strict=True)}


def _bound_problems(suite: Suite, names: tuple[str, ...], *,
                    settings: BoundSettings | None,
                    configuration: dict[str, BoundSettings] | None,
                    starts: tuple[str, ...],
                    progress: Progress) -> dict[str, tuple[Any, ...]]:
    """``key → (reference, params, duration, window, starts, seed, settings)`` of the bounds
    of ``names`` (:func:`suite_bounds`' parameters), each announced through ``progress``."""
    rig = suite.rig
    problems: dict[str, tuple[Any, ...]] = {}
    for key, (name, ref, duration, window) in bound_problems(names, quick=suite.quick).items():
        table = FAST_BOUND if configuration is None else configuration
        bs = table.get(name, BoundSettings()) if settings is None else settings
        heur = warm_starts(ref, rig.initial_params, duration=duration,
                           hold_current=rig.hold_current)
        per = suite.metrics[name]
        chosen: dict[str, Any] = {}
        for st in starts:
            if st in heur:
                chosen[st] = heur[st]
            elif st == "best":
                best = min(per, key=lambda c: per[c]["rmse_mm"])
                chosen[best] = suite.results[name][best].current
            elif st == "controllers":
                chosen.update({c: suite.results[name][c].current for c in per})
            elif st in per:
                chosen[st] = suite.results[name][st].current
            else:
                raise SettingsError(f"starts contains {st!r}: not one of {tuple(heur)}, "
                                 f"{tuple(per)}, 'controllers', 'best'")
        progress(f"[bound] {key}: {len(chosen)} starts ({', '.join(chosen)}), block "
                 f"{bs.block}, max_iter {bs.max_iter}")
        problems[key] = (ref, rig.initial_params, duration, window, chosen, suite.seed, bs)
    return problems


def _run_job(job: tuple[str, str, int, bool, bool]) -> tuple[SimResult, dict[str, float]]:
    """One closed-loop run ``(experiment, controller, seed, quick, quick_pmpc)`` on the
    inherited rig."""
    name, ctrl, seed, quick, quick_pmpc = job
    rig = INHERITED["rig"]
    return run_experiment(name, ctrl, rig.params, seed=seed, rig=rig, quick=quick,
                          quick_pmpc=quick_pmpc)


def _bound_job(job: tuple[str, str, tuple[Any, ...]]) -> MultiStartBound:
    """The multi-start bound of ``("bound", key, problem)`` (:func:`_bound_problems`)."""
    ref, params, duration, window, chosen, seed, bs = job[2]
    return multistart_bound(ref, params, duration=duration, window=window, starts=chosen,
                            seed=seed, settings=bs, progress=INHERITED.get("say"))


def _fairness_job(job: tuple[str, bool, int]) -> tuple[dict[str, Any], float]:
    """``("fairness", quick, seed)`` → (:func:`fairness_check` of the inherited rig, its wall
    time s)."""
    t0 = time.perf_counter()
    out = fairness_check(Suite(rig=INHERITED["rig"], seed=job[2]), quick=job[1])
    return out, time.perf_counter() - t0


#: Relative cost of a closed-loop run per controller and per experiment (CPU time measured
#: in one full suite), only to start the longest runs first.
_RUN_COST: dict[str, float] = {"pmpc": 20.0, "cgpc": 3.0, "gpc": 1.0, "pid": 1.0}
_EXPERIMENT_COST: dict[str, float] = {"sine80": 3.0, "sine20": 2.0, "pulse": 1.5, "step": 1.0}


#: The PI anchor of the simulated rig's specification: Ts = 50 ms, ±2 mm sine about 2.5 mm.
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

    Parameters
    ----------
    rig : IdentifiedRig
        The wire (its common initial state) and hold current.
    kp, ki : float
        PI gains, A/mm and A/(mm s).
    period : float
        Sine period, s.
    dt : float
        Sample time, s.
    amplitude : float
        Sine amplitude, mm.
    seed : int
        Sensor-noise seed.

    Returns
    -------
    float
        RMSE of the measured position over the second period, mm.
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

    Parameters
    ----------
    suite : Suite
        The suite (its rig, PID design and seed).
    quick : bool
        Skip the staircase comparison (an identification and two runs).

    Returns
    -------
    dict
        ``anchor[period] = {rmse_mm, quoted_mm}`` and, on full runs, ``staircase``
        (DC gain mm/A, Kp, Ki, Ms, margins, RMSE per experiment mm).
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
    JSON. ``metrics.json`` is written last.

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
    for name, per in suite.results.items():
        for ctrl, res in per.items():
            res.metadata["run_id"] = record["run_id"]
            res.to_csv(runs / f"{name}_{ctrl}.csv")
            res.to_json(runs / f"{name}_{ctrl}.json")
    for name, b in suite.bounds.items():
        best = b.best()[1]
        best.result.metadata["run_id"] = record["run_id"]
        best.result.to_csv(runs / f"{name}_bound.csv")
        best.result.to_json(runs / f"{name}_bound.json")
    doc = metrics_document(suite, record)
    suite.stage_times["outputs:data"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    figures = plotting.write_figures(suite, out, formats=formats, workers=workers)
    suite.stage_times["outputs:figures"] = time.perf_counter() - t1
    report = plotting.report_markdown(suite, figures, run=record)
    if run is not None:
        report += (f"\nRun {run['id']}: smampc {run['smampc_version']}, seed {run['seed']}"
                   f"{', quick' if run.get('quick') else ''}.\n")
    (out / "report.md").write_text(report)
    (out / "metrics.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    say(f"[outputs] {len(figures)} figures, metrics.json, report.md in {out} "
        f"({time.perf_counter() - t0:.1f} s)")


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
        Processes for the runs and the bounds (:func:`run_suite`; the numbers do not depend
        on it).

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
    try:
        # --quick: shortened identification and bound (said in the progress and the README)
        ident = QUICK_IDENTIFICATION if quick else None
        params = gpc = None
        if config is not None:
            from smampc.design import load_design

            params, ident, gpc = load_design(config).experiment_inputs(ident)
            _stage(f"[config] {config}: dt {gpc.dt:g} s, u_max {gpc.u_max:g} A, orders "
                   f"na={gpc.na} nb={gpc.nb} d={gpc.delay}")
        suite = run_suite(seed=seed, quick=quick, progress=_stage, params=params,
                          identification=ident, quick_bound=quick, gpc_settings=gpc,
                          quick_pmpc=quick, workers=workers)
    except IdentificationError as exc:
        _stage(f"identification failed: {exc}")
        return 1
    run["finished_utc"] = utc_now()
    with staging(out, run_id) as stage:  # published only when everything is written
        write_outputs(suite, stage, progress=_stage, run=run, formats=formats, workers=workers)
    _stage(f"[outputs] published in {out} (run {run_id})")
    wall = time.perf_counter() - t0
    print(f"total wall time {wall:.1f} s")
    # a start that stops at its iteration cap (the quick bound's, by design) is a normal stop
    ok = all(b.success for b in suite.bounds.values())
    return 0 if ok else 1
