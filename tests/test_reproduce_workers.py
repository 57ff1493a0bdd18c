"""``run_suite(workers=N)``: the jobs run in forked processes and give the same bits."""

from __future__ import annotations

import numpy as np
import pytest

from smampc._lib.pool import map_jobs, run_dynamic
from smampc.experiments import QUICK_IDENTIFICATION, identify_rig
from smampc.experiments.reproduce import _run_job, reproduce_main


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
    rig = identify_rig(None, seed=0, settings=QUICK_IDENTIFICATION)
    jobs = [("step", c, 0, True, False) for c in ("gpc", "cgpc", "pid")]
    serial = map_jobs(_run_job, jobs, 1, lambda j, r: None, {"rig": rig})
    forked = map_jobs(_run_job, jobs, 2, lambda j, r: None, {"rig": rig})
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
