"""The robustness study end to end on a tiny study (n = 4) under tmp_path."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpc
from smampc.model import Carima
from smampc.robustness import (
    FAULTS,
    RobustnessSettings,
    compiled_initial_state,
    draw_cases,
    robustness_main,
    run_study,
    summarize,
)


def test_cases_are_seeded_perturbed_and_within_the_stated_ranges() -> None:
    s = RobustnessSettings(n=40, seed=3)
    a, b = draw_cases(s), draw_cases(s)
    assert [c.params for c in a] == [c.params for c in b]  # deterministic
    assert len({c.params.t_amb for c in a}) == 40
    for c in a:
        assert 10.0 <= c.params.t_amb <= 40.0
        assert 0.5 <= c.params.h_scale <= 1.5
        assert 2e-6 <= c.params.sensor_noise <= 15e-6
        assert c.fault in FAULTS
    assert {c.fault for c in a} == set(FAULTS)


def test_invalid_settings_name_the_parameter() -> None:
    with pytest.raises(ValueError, match="n=0"):
        RobustnessSettings(n=0)
    with pytest.raises(ValueError, match="controllers"):
        RobustnessSettings(controllers=("mpc",))


def test_compiled_initial_state_equals_the_python_controller() -> None:
    from smampc.adaptive import build_step_function
    from smampc.codegen import Manifest

    _step, man = build_step_function()
    m = Manifest.from_dict(man, nx=len(man["x0"]), np_=len(man["p0"]),
                           nd=len(man["diag"]), nw=int(man["NW"]))
    model = Carima([1.0, -0.9, 0.05, 0.0, 0.0, 0.0], [0.1, 0.05, 0.0, 0.0], delay=3, dt=0.1)
    assert np.array_equal(compiled_initial_state(m, model, 10.0), AdaptiveGpc(model).x)


def test_tiny_study_end_to_end(tmp_path) -> None:
    out = tmp_path / "rob"
    rc = robustness_main(n=4, out=out, scheduler="synchronous", workers=1, seed=1)
    assert rc == 0
    res = json.loads((out / "results.json").read_text())
    runs = [r for r in res["runs"] if "error" not in r]
    assert len(runs) + res["summary"]["identification_failures"] * 6 == 4 * 2 * 3
    assert res["summary"]["violations"]["total"] == 0
    for r in runs:
        assert r["non_finite"] == r["out_of_limits"] == r["slew_violations"] == 0
        assert r["max_temperature"] < 120.0 and r["guard_trips"] == 0
        assert math.isfinite(r["rmse"]) and r["rmse"] > 0.0
        if r["fault"] == "disconnect":
            assert r["faults_latched"] == 1 and r["late_cutoff"] == 0
    share = res["summary"]["meets_spec"]
    assert 0.0 <= share <= 1.0
    report = (out / "report.md").read_text()
    assert "Safety violations" in report and f"{share:.1%}" in report
    for exp in ("step", "sine20"):
        png = out / f"rmse_{exp}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_local_cluster_gives_the_same_records_as_synchronous() -> None:
    s = RobustnessSettings(n=2, seed=5, experiments=("step",), controllers=("pid",))
    sync = run_study(s, scheduler="synchronous", progress=False)
    dask = run_study(s, workers=1, progress=False)
    key = lambda r: (r["wire"], r["experiment"], r["controller"])  # noqa: E731
    strip = lambda r: {k: v for k, v in r.items() if k != "wall_time"}  # noqa: E731
    assert [strip(r) for r in sorted(sync, key=key)] == [strip(r) for r in sorted(dask, key=key)]
    summ = summarize(sync, s.spec)
    assert summ["runs"] == 2
