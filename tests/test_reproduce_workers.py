"""``run_suite(workers=N)``: the jobs run in forked processes and give the same bits."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from smampc._lib.pool import JobPool, map_jobs, run_dynamic
from smampc.experiments import QUICK_IDENTIFICATION, identify_rig
from smampc.experiments.reproduce import (
    OutputTarget,
    Suite,
    _run_job,
    _stage_line,
    reproduce_main,
    run_suite,
    write_outputs,
)


def _scaled(job: int) -> float:
    from smampc._lib.pool import INHERITED

    return job * INHERITED["scale"]


def test_map_jobs_keeps_the_order_and_reports_each_job_once():
    for workers in (1, 3):
        seen: list[int] = []
        out = map_jobs(_scaled, list(range(7)), workers,
                        lambda j, r, seen=seen: seen.append(j), {"scale": 2.5})
        assert out == [2.5 * j for j in range(7)]
        assert sorted(seen) == list(range(7))


def test_runs_in_worker_processes_equal_the_runs_in_this_process():
    settled: list[tuple[float, object]] = []
    rig = identify_rig(None, seed=0, settings=QUICK_IDENTIFICATION,
                       on_settled=lambda hold, p: settled.append((hold, p)))
    # the hold state reported early is the rig's (the jobs started from it must agree)
    assert settled == [(rig.hold_current, rig.initial_params)]
    jobs = [("step", c, 0, True, False, rig, None) for c in ("gpc", "cgpc", "pid")]
    serial = map_jobs(_run_job, jobs, 1, lambda j, r: None, {})
    forked = map_jobs(_run_job, jobs, 2, lambda j, r: None, {})
    for (ra, ma), (rb, mb) in zip(serial, forked, strict=True):
        np.testing.assert_array_equal(ra.current, rb.current)
        np.testing.assert_array_equal(ra.measured, rb.measured)
        assert ma.keys() == mb.keys()
        for k in ma:
            assert np.array_equal(ma[k], mb[k], equal_nan=True), k


@pytest.mark.parametrize("workers", [0, 65])
def test_reproduce_refuses_a_worker_count_outside_its_range(tmp_path, capsys, workers):
    assert reproduce_main(tmp_path / "r", quick=True, workers=workers) == 2
    err = capsys.readouterr().err
    assert "workers" in err and str(workers) in err
    assert not (tmp_path / "r").exists()


def _chain(job: tuple[str, int]) -> int:
    from smampc._lib.pool import INHERITED

    return job[1] * INHERITED["scale"]


def test_run_dynamic_runs_follow_up_jobs_and_gives_the_same_results_forked():
    def collect(workers: int) -> dict[tuple[str, int], int]:
        seen: dict[tuple[str, int], int] = {}

        def done(job, result):
            assert job not in seen  # reported once
            seen[job] = result
            # every "run" job n spawns a "bound" job of it, once its own result is known
            return [(("bound", result), _chain)] if job[0] == "run" else []

        run_dynamic([(("run", n), _chain) for n in range(5)], workers, done, {"scale": 3})
        return seen

    serial, forked = collect(1), collect(2)
    assert serial == forked
    assert {k for k in serial if k[0] == "bound"} == {("bound", 3 * n) for n in range(5)}
    assert serial[("bound", 12)] == 36


def _touch(job: tuple[str, str]) -> str:
    Path(job[0]).write_text(job[1])
    return job[1]


def _name(job: tuple[str]) -> str:
    return job[0]


def test_job_pool_starts_the_most_costly_ready_job_first():
    order: list[str] = []

    def done(job, result):
        order.append(result)
        # "b" makes two follow-ups ready; the costlier one overtakes "a", queued before
        return [(("d",), _name, 0.5), (("e",), _name, 9.0)] if result == "b" else []

    with JobPool(1, {}) as pool:  # one worker: this process, strictly by cost
        for name, cost in (("a", 1.0), ("b", 3.0), ("c", 2.0)):
            pool.submit((name,), _name, cost)
        pool.drain(done)
    assert order == ["b", "e", "c", "a", "d"]


def test_an_eager_pool_runs_jobs_while_this_process_is_busy(tmp_path: Path):
    """Eager: every job submitted before drain() starts without this process; not eager:
    at most ``workers`` of them (the rest wait here, to be ordered by cost)."""
    for eager, expect in ((True, 3), (False, 2)):
        files = [tmp_path / f"{eager}-{i}" for i in range(3)]
        with JobPool(2, {}, eager=eager) as pool:
            for f in files:
                pool.submit((str(f), f.name), _touch, 1.0)
            deadline = time.monotonic() + 60.0
            while sum(f.exists() for f in files) < expect and time.monotonic() < deadline:
                time.sleep(0.02)
            time.sleep(0.3)
            started = sum(f.exists() for f in files)
            pool.drain(lambda job, result: [])
        assert started == expect, eager
        assert all(f.exists() for f in files)


@pytest.mark.slow
def test_outputs_written_during_the_suite_are_the_files_written_after_it(tmp_path: Path):
    """run_suite(outputs=...) writes the per-run files and draws each figure in the pool as
    soon as its runs and bounds are done; write_outputs then writes only the rest, and every
    file is the one a serial write_outputs of the same suite writes."""
    early = tmp_path / "early"
    target = OutputTarget(early, "run-1")
    suite = run_suite(seed=0, quick=True, experiments=("step",),
                      identification=QUICK_IDENTIFICATION, quick_bound=True, quick_pmpc=True,
                      workers=2, outputs=target)
    assert suite.written_to == (early, "run-1")
    assert {"figure:fig5_6_step", "run:step_pmpc", "bound:step",
            "bound:step_from_0s"} <= set(suite.written)
    for paths in suite.written.values():
        assert all(p.is_file() for p in paths)
    run = {"id": "run-1", "seed": 0, "quick": True, "smampc_version": "0"}
    write_outputs(suite, early, run=run, workers=2)
    late = tmp_path / "late"
    write_outputs(suite, late, run=run, workers=1)
    files = sorted(p.relative_to(late) for p in late.rglob("*")
                   if p.is_file() and p.suffix in (".png", ".csv", ".json")
                   and p.name != "metrics.json")
    assert len(files) == 13  # 4 runs and 2 bounds (csv, json), one figure
    for rel in files:
        assert (early / rel).read_bytes() == (late / rel).read_bytes(), rel


def test_the_stage_line_names_every_stage_and_the_cpu_time():
    times = {"identification": 3.25, "runs": 6.5, "bounds": 4.0, "pool": 8.75}
    line = _stage_line(Suite(rig=None, stage_times=times), 0.5, 12.5)  # type: ignore[arg-type]
    assert line.startswith("[stages] ")
    for part in ("identification 3.2 s", "runs 6.5 s", "bounds 4.0 s",
                 "runs, bounds and figures 8.8 s", "outputs 0.5 s", "total 12.5 s wall"):
        assert part in line, part
    cpu = float(line.split("CPU ")[1].split(" s")[0])
    assert 0.0 < cpu  # this process has run
