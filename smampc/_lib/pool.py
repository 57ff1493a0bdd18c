"""Jobs in a pool of forked processes that inherit what they need.

The suite's runs, bounds, fairness check and figures need objects that do not pickle well or
are large (a progress callback, the suite's results): forked workers inherit them through
:data:`INHERITED`, set only while a pool runs, and only the job and its result cross the
process boundary. Without POSIX ``fork`` (or with one worker) the jobs run in this process,
with the same results.

:class:`JobPool` is the general form: jobs submitted with an estimated cost (the most costly
ready job starts first), follow-up jobs from each finished job's callback, and work of this
process in between (the pool can start before this process knows every job).
:func:`run_dynamic` and :func:`map_jobs` are its two common uses.
"""

from __future__ import annotations

import heapq
import itertools
import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from types import TracebackType
from typing import Any

__all__ = ["INHERITED", "JobPool", "map_jobs", "run_dynamic"]

#: What the forked workers inherit (set only while a :class:`JobPool` runs).
INHERITED: dict[str, Any] = {}

Job = tuple[Any, Callable[[Any], Any]]
#: A job with its estimated cost (any unit; only the order matters).
CostedJob = tuple[Any, Callable[[Any], Any], float]
Done = Callable[[Any, Any], Sequence[Job | CostedJob]]


class JobPool:
    """Run ``fn(job)`` for submitted jobs, the most costly ready job first.

    With ``workers > 1`` (and POSIX ``fork``) the jobs run in one pool of ``workers`` forked
    processes that inherit ``inherited`` through :data:`INHERITED` as it is when the first
    job is submitted (jobs and results must pickle; ``fn`` a module-level function). Else
    they run in this process, one at a time, during :meth:`drain`. Use as a context manager.

    With ``eager``, jobs submitted before the first :meth:`drain` start at once (this
    process is busy with its own work meanwhile: the workers should not wait for it); else,
    and during :meth:`drain`, at most ``workers`` jobs run and the rest wait here, so a job
    submitted later with a higher cost overtakes them.

    Parameters
    ----------
    workers : int
        Processes (≥ 1).
    inherited : dict
        What the workers inherit (:data:`INHERITED`).
    eager : bool
        Start every job submitted before :meth:`drain` at once (the attribute can be reset
        to False before :meth:`drain`: then the jobs submitted from there on wait for a free
        worker, the most costly first).
    """

    def __init__(self, workers: int, inherited: dict[str, Any], *, eager: bool = False
                 ) -> None:
        self.workers = int(workers)
        self.eager = bool(eager)
        self._inherited = dict(inherited)
        self._ready: list[tuple[float, int, Any, Callable[[Any], Any]]] = []
        self._seq = itertools.count()
        self._pending: dict[Future[Any], Any] = {}
        self._pool: ProcessPoolExecutor | None = None
        self._draining = False
        self.forked = self.workers > 1 and "fork" in multiprocessing.get_all_start_methods()

    def __enter__(self) -> JobPool:
        INHERITED.clear()
        INHERITED.update(self._inherited)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        try:
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)
        finally:
            self._pool = None
            INHERITED.clear()

    def submit(self, job: Any, fn: Callable[[Any], Any], cost: float = 0.0) -> None:
        """Queue ``fn(job)``; among ready jobs the highest ``cost`` starts first (ties: the
        first submitted)."""
        heapq.heappush(self._ready, (-float(cost), next(self._seq), job, fn))
        if self.forked:
            self._pump()

    def _pump(self) -> None:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                             mp_context=multiprocessing.get_context("fork"))
        limit = (self.workers if self._draining or not self.eager
                 else len(self._ready) + len(self._pending))
        while self._ready and len(self._pending) < limit:
            _, _, job, fn = heapq.heappop(self._ready)
            self._pending[self._pool.submit(fn, job)] = job

    def drain(self, done: Done) -> None:
        """Run every job, and what ``done(job, result)`` returns as each finishes (called in
        this process, in completion order: ``(job, fn)`` or ``(job, fn, cost)``)."""
        self._draining = True

        def follow(job: Any, result: Any) -> None:
            for more in done(job, result):
                self.submit(more[0], more[1], more[2] if len(more) > 2 else 0.0)

        if not self.forked:
            while self._ready:
                _, _, job, fn = heapq.heappop(self._ready)
                follow(job, fn(job))
            return
        self._pump()
        while self._pending:
            ready, _ = wait(self._pending, return_when=FIRST_COMPLETED)
            for fut in ready:
                follow(self._pending.pop(fut), fut.result())
            self._pump()


def run_dynamic(initial: Sequence[Job], workers: int, done: Done,
                inherited: dict[str, Any]) -> None:
    """Run ``fn(job)`` for every ``(job, fn)`` of ``initial``, and of what ``done(job,
    result)`` returns as each job finishes (called in this process, in completion order).

    With ``workers > 1`` (and POSIX ``fork``) the jobs run in one pool of forked processes
    that inherit ``inherited`` through :data:`INHERITED` (jobs and results must pickle; a
    job's ``fn`` a module-level function); else in this process, in submission order.
    """
    with JobPool(workers, inherited) as pool:
        for job, fn in initial:
            pool.submit(job, fn)
        pool.drain(done)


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
