"""Jobs in a pool of forked processes that inherit what they need.

The suite's runs, bounds, fairness check and figures need objects that do not pickle well or
are large (the identified rig, a progress callback, the suite's results): forked workers
inherit them through :data:`INHERITED`, set only while a pool runs, and only the job and its
result cross the process boundary. Without POSIX ``fork`` (or with one worker) the jobs run in
this process, with the same results.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

__all__ = ["INHERITED", "map_jobs", "run_dynamic"]

#: What the forked workers inherit (set only while :func:`run_dynamic` runs).
INHERITED: dict[str, Any] = {}

Job = tuple[Any, Callable[[Any], Any]]


def run_dynamic(initial: Sequence[Job], workers: int,
                done: Callable[[Any, Any], Sequence[Job]],
                inherited: dict[str, Any]) -> None:
    """Run ``fn(job)`` for every ``(job, fn)`` of ``initial``, and of what ``done(job,
    result)`` returns as each job finishes (called in this process, in completion order).

    With ``workers > 1`` (and POSIX ``fork``) the jobs run in one pool of forked processes
    that inherit ``inherited`` through :data:`INHERITED` (jobs and results must pickle; a
    job's ``fn`` a module-level function); else in this process, in submission order.
    """
    INHERITED.clear()
    INHERITED.update(inherited)
    try:
        if workers <= 1 or "fork" not in multiprocessing.get_all_start_methods():
            queue = list(initial)
            while queue:
                job, fn = queue.pop(0)
                queue.extend(done(job, fn(job)))
            return
        with ProcessPoolExecutor(max_workers=workers,
                                 mp_context=multiprocessing.get_context("fork")) as pool:
            pending = {pool.submit(fn, job): job for job, fn in initial}
            while pending:
                ready, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in ready:
                    job = pending.pop(fut)
                    for more, fn in done(job, fut.result()):
                        pending[pool.submit(fn, more)] = more
    finally:
        INHERITED.clear()


def _indexed(job: tuple[int, Callable[[Any], Any], Any]) -> Any:
    return job[1](job[2])


def map_jobs(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int,
             done: Callable[[Any, Any], None], inherited: dict[str, Any]) -> list[Any]:
    """``[fn(job) for job in jobs]``, ``done(job, result)`` as each finishes
    (:func:`run_dynamic` without follow-up jobs).

    The results come back in the order of ``jobs``; ``done`` is called in completion order,
    in this process; ``fn`` must be a module-level function (it is sent by reference).
    """
    out: list[Any] = [None] * len(jobs)

    def finished(job: tuple[int, Any, Any], result: Any) -> list[Job]:
        out[job[0]] = result
        done(job[2], result)
        return []

    run_dynamic([((i, fn, job), _indexed) for i, job in enumerate(jobs)],
                min(workers, len(jobs)), finished, inherited)
    return out
