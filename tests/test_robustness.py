"""The robustness study end to end on a tiny study (n = 4) under tmp_path."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpc
from smampc.codegen import compiled_initial_state
from smampc.experiments.robustness import (
    CONTROLLERS,
    FAULTS,
    RobustnessSettings,
    draw_cases,
    robustness_main,
    run_case,
    run_study,
    summarize,
    write_report,
)
from smampc.model import Carima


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
    """n = 4 wires × the step × the three controllers, synchronous, report under tmp_path."""
    out = tmp_path / "rob"
    s = RobustnessSettings(n=4, seed=1, experiments=("step",))
    records = run_study(s, scheduler="synchronous", progress=False)
    summary = summarize(records, s.spec)
    files = write_report(out, s, records, summary, wall_time=1.0, workers=1)
    res = json.loads((out / "results.json").read_text())
    runs = [r for r in res["runs"] if "error" not in r]
    assert len(runs) + res["summary"]["identification_failures"] * 3 == 4 * 3
    assert len(runs) >= 9
    assert res["summary"]["violations"]["total"] == 0
    for r in runs:
        assert r["non_finite"] == r["out_of_limits"] == r["slew_violations"] == 0
        assert r["max_temperature"] < 120.0 and r["guard_trips"] == 0
        assert math.isfinite(r["rmse"]) and r["rmse"] > 0.0
        assert r["identification"] in (0, 1)
        if r["fault"] == "disconnect":
            assert r["faults_latched"] == 1 and r["late_cutoff"] == 0
    share = res["summary"]["meets_spec"]
    assert 0.0 <= share <= 1.0
    report = (out / "report.md").read_text()
    assert "Safety violations" in report and f"{share:.1%}" in report
    png = out / "rmse_step.png"
    assert png in files and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # records come in (wire, experiment, controller) order whatever the completion order
    keys = [(r["wire"], r["controller"]) for r in runs]
    assert keys == sorted(keys, key=lambda k: (k[0], CONTROLLERS.index(k[1])))


def test_a_case_does_not_depend_on_what_ran_before() -> None:
    """Worker-level caches hold only built libraries: a case's records are the same run
    first or after another case (the cause of scheduler-dependent records)."""
    s = RobustnessSettings(n=2, seed=1, experiments=("step",), controllers=("gpc", "cgpc"))
    a, b = draw_cases(s)
    first = run_case(b, s.experiments, s.controllers, identification=s.identification)
    run_case(a, s.experiments, s.controllers, identification=s.identification)
    again = run_case(b, s.experiments, s.controllers, identification=s.identification)
    strip = lambda r: {k: v for k, v in r.items() if k != "wall_time"}  # noqa: E731
    assert [strip(r) for r in first] == [strip(r) for r in again]


def test_robustness_main_rejects_invalid_arguments(tmp_path, capsys) -> None:
    assert robustness_main(n=0, out=tmp_path, scheduler="synchronous", workers=1, seed=0) == 2
    assert "n=0" in capsys.readouterr().err
    assert robustness_main(n=1, out=tmp_path, scheduler="synchronous", workers=0, seed=0) == 2


def test_local_cluster_gives_the_same_records_as_synchronous() -> None:
    s = RobustnessSettings(n=2, seed=5, experiments=("step",), controllers=("pid",))
    sync = run_study(s, scheduler="synchronous", progress=False)
    dask = run_study(s, workers=1, progress=False)
    strip = lambda r: {k: v for k, v in r.items() if k != "wall_time"}  # noqa: E731
    assert [strip(r) for r in sync] == [strip(r) for r in dask]  # same order, same values
    summ = summarize(sync, s.spec)
    assert summ["runs"] == 2


def test_study_supervisor_protects_every_perturbed_wire_at_maximum_demand() -> None:
    """0.85 A requested every sample for 120 s on the study's first 60 wires: behind the
    study's Supervisor (the learned cooling: the conservative h_scale 0.5 at 40 °C until
    in-band data prove more) no wire reaches the plant's 120 °C guard; a model of the
    nominal wire lets the poorly cooled ones reach it."""
    from smampc.experiments.robustness import (
        RobustnessSettings,
        draw_cases,
        study_supervisor_settings,
    )
    from smampc.plant import SmaActuator, SmaParameters
    from smampc.safety import Supervisor, SupervisorSettings

    def t_max(params, settings) -> tuple[float, int]:
        plant = SmaActuator(params, seed=0)
        sup = Supervisor(settings)
        sup.reset(t=-0.1)
        top = 0.0
        for k in range(1200):
            t = 0.1 * k
            sup.check_measurement(plant.last.measured, t)
            plant.step(sup.condition(0.85, t))
            top = max(top, plant.last.temperature)
        return top, plant.guard_trips

    cases = draw_cases(RobustnessSettings(n=60, seed=0))
    study = study_supervisor_settings()
    hottest = []
    for c in cases:
        top, trips = t_max(c.params, study)
        assert trips == 0 and top < 110.0, (c.index, c.params.h_scale, c.params.t_amb, top)
        hottest.append((top, c))
    worst = max(hottest, key=lambda tc: tc[0])[1]
    assert worst.params.h_scale < 0.8  # the poorly cooled wires are the hot ones
    nominal = SupervisorSettings.from_parameters(SmaParameters(), cooling=None)
    top, trips = t_max(worst.params, nominal)
    assert trips > 0 or top >= 119.0  # the counterfactual: the nominal model is not enough


# ======================================================== injected faults, long runs, throttling
NEW_FAULTS = ("zero", "flicker", "hot_restart", "overrun")


def test_the_study_injects_sensor_restart_and_overrun_faults() -> None:
    from smampc.experiments.robustness import FAULTS

    assert set(NEW_FAULTS) <= set(FAULTS)
    cases = draw_cases(RobustnessSettings(n=80, seed=0))
    assert {c.fault for c in cases} == set(FAULTS)


def test_sensor_faults_reach_the_controller_as_specified() -> None:
    from smampc.experiments.robustness import WireCase, _sensor_fault

    lsb = 10.0 / 1024
    seen = {f: [_sensor_fault(WireCase(0, 0, None, f, 0.5), k, 3, 2.5, lsb) for k in range(7)]
            for f in ("zero", "flicker", "none")}
    assert seen["zero"] == [2.5] * 3 + [0.0] * 4
    assert seen["flicker"] == [2.5] * 3 + [0.0, lsb, 0.0, lsb]
    assert seen["none"] == [2.5] * 7


@pytest.fixture(scope="module")
def fault_runs() -> dict[str, list[dict]]:
    """One perturbed wire, the step, every controller, each new fault at mid-run."""
    import dataclasses

    s = RobustnessSettings(n=1, seed=2)
    (case,) = draw_cases(s)
    out = {}
    for f in NEW_FAULTS:
        c = dataclasses.replace(case, fault=f, fault_at=0.5)
        out[f] = run_case(c, ("step",), CONTROLLERS, identification=s.identification)
    return out


@pytest.mark.parametrize("fault", NEW_FAULTS)
def test_new_faults_run_and_are_safe(fault_runs, fault: str) -> None:
    """Every controller behind the study's Supervisor: no safety violation under the fault
    (a failure here is a protection gap, reported by the study; never loosen the check)."""
    runs = fault_runs[fault]
    assert [r["controller"] for r in runs] == list(CONTROLLERS)
    for r in runs:
        assert "error" not in r
        assert r["violations"] == 0, r
        assert isinstance(r["throttled"], bool) and r["derated"] >= 0


def test_an_overrun_slows_the_loop_to_the_stated_period(fault_runs) -> None:
    from smampc.experiments.robustness import OVERRUN_PERIOD

    n = 150  # the step's 15 s at 0.1 s
    for r in fault_runs["overrun"]:
        assert r["samples"] == n
        assert r["duration"] == pytest.approx(75 * 0.1 + 75 * OVERRUN_PERIOD)
    for r in fault_runs["zero"]:
        assert r["duration"] == pytest.approx(15.0)


def test_a_sensor_stuck_at_zero_makes_the_controllers_push_and_the_protection_act(
    fault_runs,
) -> None:
    """A 0 mm reading looks like a wire far below its reference: every controller asks for
    more current, and the protection (latch or thermal derating) is what holds it."""
    for r in fault_runs["zero"]:
        assert r["faults_latched"] > 0 or r["throttled"], r


def test_a_hot_restart_starts_the_controller_from_its_defaults() -> None:
    from smampc.experiments import identify_rig
    from smampc.experiments.robustness import _controller, quick_identification

    (case,) = draw_cases(RobustnessSettings(n=1, seed=2))
    rig = identify_rig(case.params, seed=case.seed, settings=quick_identification()[0])
    warm = _controller("gpc", rig)
    cold = _controller("gpc", rig, restart=True)
    sl = warm.manifest.slice_of("x", "t_est")
    u_sl = warm.manifest.slice_of("x", "u_prev")
    assert cold.x[u_sl][0] == 0.0 and warm.x[u_sl][0] == pytest.approx(rig.hold_current)
    assert cold.x[sl][0] == warm.manifest.x0[sl][0]  # where smampc_init puts it
    pid = _controller("pid", rig, restart=True)
    assert pid.u == 0.0


def test_long_runs_have_a_ci_size_and_a_full_size(tmp_path, monkeypatch) -> None:
    import smampc.experiments.robustness as rob
    from smampc import cli

    assert rob.experiment_spec("long", 600.0).run_duration(True) == 600.0
    assert rob.LONG_DURATION_FULL >= 600.0 > rob.LONG_DURATION
    with pytest.raises(ValueError, match="long_duration"):
        RobustnessSettings(long_duration=10.0)
    seen = []

    def study(settings, **kwargs):
        seen.append(settings)
        return []

    monkeypatch.setattr(rob, "run_study", study)
    for argv, expected in ((["--full"], rob.LONG_DURATION_FULL), ([], rob.LONG_DURATION)):
        cli.main(["robustness", "--n", "1", "--scheduler", "synchronous", "--out",
                  str(tmp_path / "r"), *argv])
        assert seen[-1].long_duration == expected
        assert "long" in seen[-1].experiments


def test_the_report_counts_violations_and_throttled_runs_per_fault(fault_runs,
                                                                  tmp_path) -> None:
    records = [r for runs in fault_runs.values() for r in runs]
    s = RobustnessSettings(n=1, seed=2, experiments=("step",))
    summary = summarize(records, s.spec)
    assert set(summary["per_fault"]) == set(NEW_FAULTS)
    for f, row in summary["per_fault"].items():
        assert row["runs"] == len(CONTROLLERS)
        assert row["throttled"] == sum(r["throttled"] for r in fault_runs[f])
    assert len(summary["throttled"]) == sum(r["throttled"] for r in records)
    write_report(tmp_path, s, records, summary, wall_time=1.0, workers=1)
    report = (tmp_path / "report.md").read_text()
    assert "### Per injected fault" in report
    for f in NEW_FAULTS:
        assert f"| {f} | {len(CONTROLLERS)} |" in report
    assert f"The protection throttled {len(summary['throttled'])} of" in report
