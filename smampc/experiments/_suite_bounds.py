"""The suite's tracking bounds: the best open-loop current found for each experiment.

The configurations of ``smampc reproduce`` (:data:`FAST_BOUND` from :data:`FAST_STARTS`,
``--quick``: :data:`QUICK_BOUND` from :data:`QUICK_STARTS`), the bounds the suite reports
(:func:`bound_problems`) and :func:`suite_bounds`, which computes them for a suite's runs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from smampc._lib.pool import INHERITED, map_jobs
from smampc.exceptions import SettingsError
from smampc.experiments.bound import BoundSettings, MultiStartBound, multistart_bound, warm_starts
from smampc.experiments.specs import EXPERIMENTS
from smampc.plant import SmaParameters
from smampc.sim import Reference, SimResult, Step

if TYPE_CHECKING:
    from smampc.experiments.reproduce import Suite

__all__ = ["FAST_BOUND", "FAST_STARTS", "QUICK_BOUND", "QUICK_STARTS", "STEP_FROM_0",
           "bound_problems", "suite_bounds"]

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    return None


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
    return _bound_problems_at(rig.initial_params, rig.hold_current, suite.seed, suite.quick,
                              names, suite.metrics, suite.results, settings=settings,
                              configuration=configuration, starts=starts, progress=progress)


def _bound_problems_at(initial: SmaParameters, hold: float, seed: int, quick: bool,
                       names: tuple[str, ...],
                       metrics: dict[str, dict[str, dict[str, float]]] | None,
                       results: dict[str, dict[str, SimResult]] | None, *,
                       settings: BoundSettings | None,
                       configuration: dict[str, BoundSettings] | None,
                       starts: tuple[str, ...],
                       progress: Progress) -> dict[str, tuple[Any, ...]]:
    """:func:`_bound_problems` from the wire at the hold state (``initial``, ``hold`` A) and
    the runs' ``metrics`` and ``results`` (None: before the runs; then only the heuristic
    starts are known)."""
    problems: dict[str, tuple[Any, ...]] = {}
    for key, (name, ref, duration, window) in bound_problems(names, quick=quick).items():
        table = FAST_BOUND if configuration is None else configuration
        bs = table.get(name, BoundSettings()) if settings is None else settings
        heur = warm_starts(ref, initial, duration=duration, hold_current=hold)
        per = {} if metrics is None else metrics[name]
        runs = {} if results is None else results[name]
        chosen: dict[str, Any] = {}
        for st in starts:
            if st in heur:
                chosen[st] = heur[st]
            elif st == "best" and per:
                best = min(per, key=lambda c: per[c]["rmse_mm"])
                chosen[best] = runs[best].current
            elif st == "controllers" and per:
                chosen.update({c: runs[c].current for c in per})
            elif st in per:
                chosen[st] = runs[st].current
            else:
                raise SettingsError(f"starts contains {st!r}: not one of {tuple(heur)}, "
                                 f"{tuple(per)}, 'controllers', 'best'")
        progress(f"[bound] {key}: {len(chosen)} starts ({', '.join(chosen)}), block "
                 f"{bs.block}, max_iter {bs.max_iter}")
        problems[key] = (ref, initial, duration, window, chosen, seed, bs)
    return problems


def _bound_job(job: tuple[str, str, tuple[Any, ...]]) -> MultiStartBound:
    """The multi-start bound of ``("bound", key, problem)`` (:func:`_bound_problems`)."""
    ref, params, duration, window, chosen, seed, bs = job[2]
    return multistart_bound(ref, params, duration=duration, window=window, starts=chosen,
                            seed=seed, settings=bs, progress=INHERITED.get("say"))


def _bound_cost(problem: tuple[Any, ...]) -> float:
    """A bound's estimated cost (s of one loaded core): ∝ duration × IPOPT iterations."""
    duration, bs = problem[2], problem[6]
    return 0.04 * float(duration) * bs.max_iter / 20.0 * len(problem[4])


#: The warm starts that need no controller's run (:func:`warm_starts`).
_HEURISTIC_STARTS = ("hold", "cut", "pulses")
