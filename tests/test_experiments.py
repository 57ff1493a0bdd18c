"""The paper's suite on the simulated rig: identification, controllers, outputs, goldens.

The closed-loop regression runs the whole suite once per module in quick mode (seed 0) and
checks it against ``tests/golden/closed_loop_metrics.json`` (per-metric tolerances) and
against spec limits encoding the paper's claim. Regenerate the golden only deliberately::

    SMAMPC_REGEN_GOLDEN=1 .venv/bin/python -m pytest -p no:xdist tests/test_experiments.py
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from smampc.adaptive import model_check
from smampc.experiments import (
    CONTROLLERS,
    EXPERIMENTS,
    GAIN_STEP_A,
    ExperimentSpec,
    IdentificationError,
    IdentificationSettings,
    identify_rig,
    make_controller,
    run_experiment,
    settle_current,
)
from smampc.experiments.reproduce import (
    STEP_FROM_0,
    Suite,
    metrics_document,
    run_suite,
    write_outputs,
)
from smampc.metrics import METRIC_KEYS
from smampc.plant import SmaActuator, SmaParameters
from smampc.sim import Step

GOLDEN = Path(__file__).parent / "golden" / "closed_loop_metrics.json"
REGEN = os.environ.get("SMAMPC_REGEN_GOLDEN", "") == "1"
SEED = 0

#: per-metric tolerances: |value − golden| ≤ abs + rel·|golden|
TOLERANCES: dict[str, dict[str, float]] = {
    "rmse_mm": {"abs": 2e-3, "rel": 0.05},
    "max_abs_error_mm": {"abs": 0.02, "rel": 0.05},
    "iae_mm_s": {"abs": 0.05, "rel": 0.05},
    "overshoot_pct": {"abs": 2.0, "rel": 0.05},
    "settling_time_s": {"abs": 0.5, "rel": 0.05},
    "steady_state_error_mm": {"abs": 0.01, "rel": 0.1},
    "energy_J": {"abs": 0.05, "rel": 0.02},
    "peak_temperature_C": {"abs": 0.5, "rel": 0.0},
    "max_current_A": {"abs": 0.01, "rel": 0.0},
    "min_current_A": {"abs": 0.01, "rel": 0.0},
    "time_at_limit_s": {"abs": 0.3, "rel": 0.0},
    "bound_rmse_mm": {"abs": 2e-3, "rel": 0.15},
}


@pytest.fixture(scope="module")
def suite() -> Suite:
    """The whole suite, quick mode, seed 0, bounds included (≈ 20 s)."""
    return run_suite(seed=SEED, quick=True)


# ---------------------------------------------------------------------------- identification
def test_identified_model_is_usable_and_starts_every_controller(suite: Suite) -> None:
    rig = suite.rig
    m = rig.model
    assert (m.na, m.nb, m.delay, m.dt) == (5, 4, 3, 0.1)
    ok, reason = model_check(m, rig.gpc_settings)
    assert ok, reason
    # the same model starts both adaptive controllers and designed the PID
    for name in ("gpc", "cgpc"):
        ctrl = make_controller(name, rig)
        assert ctrl.inner.initial_model == m  # type: ignore[union-attr]
    assert rig.pid_design.model == m
    assert rig.pid_design.ms <= 1.5 + 1e-6
    # the PID has the same current limits as the GPC
    pid = make_controller("pid", rig).inner
    assert (pid.settings.u_min, pid.settings.u_max) == (  # type: ignore[union-attr]
        rig.gpc_settings.u_min, rig.gpc_settings.u_max)


def test_common_initial_state_is_the_hold_position(suite: Suite) -> None:
    rig = suite.rig
    assert rig.initial_position == pytest.approx(rig.settings.hold_position, abs=0.01)
    # holding the hold current from that state keeps the wire there (it is settled)
    plant = SmaActuator(rig.initial_params, seed=1)
    tr = plant.simulate(np.full(100, rig.hold_current))
    assert np.max(np.abs(tr.position - rig.settings.hold_position)) < 0.02
    assert np.max(np.abs(tr.temperature - rig.initial_state[0])) < 0.2
    # every run starts from that state
    for per in suite.results.values():
        for res in per.values():
            assert res.position[0] == pytest.approx(rig.initial_position, abs=1e-12)
            assert res.temperature[0] == pytest.approx(rig.initial_state[0], abs=1e-12)


def test_settle_current_against_a_step_by_step_run() -> None:
    p = SmaParameters()
    cur, state = settle_current(p, 3.0, settle_time=40.0)
    plant = SmaActuator(p, seed=0)
    for _ in range(400):  # independent path: step() instead of simulate()
        plant.step(cur)
    assert plant.last.position == pytest.approx(3.0, abs=0.01)
    np.testing.assert_allclose(plant.state, state, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="position=8"):
        settle_current(p, 8.0)


def test_identification_error_is_explicit() -> None:
    # a PRBS inside the band: on a wire with return-point memory it closes a minor loop
    # after its first period and identifies no usable model
    prbs = IdentificationSettings(excitation="prbs", settle_time=30.0, n_samples=600)
    with pytest.raises(IdentificationError, match="model check") as info:
        identify_rig(SmaParameters(), seed=0, settings=prbs)
    assert "DC gain" in str(info.value)
    assert isinstance(info.value, ValueError)


def test_settings_are_validated() -> None:
    with pytest.raises(ValueError, match="high_position"):
        IdentificationSettings(low_position=3.0, high_position=2.0)
    with pytest.raises(ValueError, match="excitation"):
        IdentificationSettings(excitation="chirp")
    with pytest.raises(ValueError, match="validation_seed"):
        IdentificationSettings(pulse_seed=3, validation_seed=3)
    with pytest.raises(ValueError, match="cool_time"):
        IdentificationSettings(cool_time=(2.0, 1.0))
    with pytest.raises(ValueError, match="amplitude_fraction"):
        IdentificationSettings(amplitude_fraction=0.0)
    with pytest.raises(ValueError, match="prbs_state"):
        IdentificationSettings(prbs_order=4, prbs_state=16)
    with pytest.raises(ValueError, match="quick_duration"):
        ExperimentSpec("x", Step(1.0), 10.0, 20.0, "", "")
    with pytest.raises(ValueError, match="experiment="):
        run_experiment("nope", "gpc", seed=0, rig=None)


def test_controllers_start_bumplessly_at_the_hold_current(suite: Suite) -> None:
    rig = suite.rig
    y0 = rig.settings.hold_position
    w = np.full(21, y0)
    pid = make_controller("pid", rig)
    # a PID with zero error returns exactly its preset integral: the hold current
    assert pid.step(y0, w[:1]) == pytest.approx(rig.hold_current, abs=1e-12)
    gpc = make_controller("gpc", rig)
    u = gpc.step(y0, w)
    assert abs(u - rig.hold_current) < 0.05  # continues the hold current, does not drop to 0
    with pytest.raises(ValueError, match="name="):
        make_controller("lqr", rig)


def test_in_band_gain_against_a_step_by_step_run(suite: Suite) -> None:
    rig = suite.rig
    plant = SmaActuator(rig.initial_params, seed=3)
    x0 = plant.last.position
    for _ in range(600):  # independent path: step() instead of simulate(), another seed
        plant.step(rig.hold_current + GAIN_STEP_A)
    gain = (plant.last.position - x0) / GAIN_STEP_A
    assert rig.in_band_gain == pytest.approx(gain, rel=1e-9)
    assert 80.0 < rig.in_band_gain < 150.0  # the wire's heating branch (sma-plant.md)
    # the fit's DC gain is far below it (equation-error bias on a hysteretic plant)
    assert rig.model.dc_gain < 0.1 * rig.in_band_gain


def test_pid_baseline_is_fair(suite: Suite) -> None:
    """The PID from the identified model tracks (no limit cycle) and meets the PI anchor."""
    rig = suite.rig
    d = rig.pid_design
    assert 1.0 < d.kp < 5.0 and 0.5 < d.ki < 6.0, (d.kp, d.ki)
    assert d.gain_margin > 2.0 and d.phase_margin_deg > 40.0
    # a limit-cycling PI (the staircase model's, Kp 0.10) had 0.93 mm on sine80; this one
    # 0.20 mm in the quick run on the wire with return-point memory (0.009 mm on the bare
    # Duhem kinetics, whose ratcheting let small corrections move the wire)
    assert suite.metrics["sine80"]["pid"]["rmse_mm"] < 0.3
    assert suite.metrics["step"]["pid"]["rmse_mm"] < 0.3
    # sma-plant.md's PI anchor at 80 s (≈ 0.025 mm, 50 ms, ±2 mm), this PID's gains
    anchor = suite.fairness["anchor"]["80"]["rmse_mm"]
    assert 0.5 * 0.025 < anchor < 1.5 * 0.025, anchor


def test_staircase_excitation_still_identifies() -> None:
    st = IdentificationSettings(excitation="staircase", low_position=0.7, high_position=4.3,
                                clock=30, n_samples=600, settle_time=30.0)
    rig = identify_rig(SmaParameters(), seed=0, settings=st)
    steps = np.diff(rig.identification_current)
    assert np.all(steps >= 0.0) and np.count_nonzero(steps) >= 2  # monotone staircase
    assert rig.identification_current[0] >= rig.staircase_currents[0]
    assert rig.identification_current[-1] == pytest.approx(rig.staircase_currents[1])


# ---------------------------------------------------------------------------- spec limits
def test_no_controller_exceeds_the_current_or_temperature_limits(suite: Suite) -> None:
    p = suite.rig.params
    for name, per in suite.results.items():
        for ctrl, res in per.items():
            assert np.all(res.current >= 0.0), (name, ctrl)
            assert np.all(res.current <= p.i_max + 1e-9), (name, ctrl)
            assert np.nanmax(res.temperature) < p.t_cutoff, (name, ctrl)
            m = suite.metrics[name][ctrl]
            assert 0.0 <= m["min_current_A"] <= m["max_current_A"] <= p.i_max + 1e-9


@pytest.mark.parametrize("experiment", [
    "step",
    "sine20",
    pytest.param("sine80", marks=pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
        "measured on the wire with return-point memory: the fair PID (Kp 2.2 A/mm, Ki 2.44 "
        "A/(mm s), Ms 1.5 on the identified model) beats GPC with the paper's tuning on the 80 s "
        "sine: quick runs GPC 0.222 mm vs PID 0.202 mm, full runs GPC 0.157 mm vs PID 0.107 mm "
        "(full runs: PID also wins the 20 s sine, 0.309 vs 0.421 mm; report.md, Fairness)"))),
])
def test_gpc_beats_pid(suite: Suite, experiment: str) -> None:
    """The paper's claim: GPC's RMSE below PID's on the step and both sines."""
    m = suite.metrics[experiment]
    assert m["gpc"]["rmse_mm"] < m["pid"]["rmse_mm"], (m["gpc"]["rmse_mm"], m["pid"]["rmse_mm"])


def test_bounds_for_every_experiment_with_spread_floor_and_exclusion(suite: Suite) -> None:
    assert set(suite.bounds) == set(EXPERIMENTS) | {STEP_FROM_0}
    for key, ms in suite.bounds.items():
        assert ms.success, (key, [b.status for b in ms.starts.values()])
        lo, hi = ms.spread_mm
        assert lo == ms.rmse_mm <= hi
        # no current can beat the sensor-noise floor by more than the noise of one run
        assert ms.rmse_mm > 0.8 * ms.noise_floor_mm, key
        assert 5.0e-3 < ms.noise_floor_mm < 6.5e-3
        # the fast configuration's starts: the pulses heuristic and the best controller
        name = key if key in EXPERIMENTS else "step"
        per = suite.metrics[name]
        best = min(per, key=lambda c: per[c]["rmse_mm"])
        assert set(ms.starts) == {"pulses", best}
        # the best controller's ratio is never taken against its own current
        assert ms.bound_for(best)[0] == "pulses"
    # the step's window from t = 0 pays for the rise that the suite's window (from the step
    # on) lets a previewing current hide: well above the sensor-noise floor
    from_0 = suite.bounds[STEP_FROM_0]
    assert from_0.rmse_mm > 3.0 * from_0.noise_floor_mm


# ---------------------------------------------------------------------------- identification
def test_identification_crosses_both_branches_and_is_validated_on_another_record(
        suite: Suite) -> None:
    rig = suite.rig
    u, y = rig.identification_current, rig.identification_measured
    assert rig.settings.excitation == "pulses"
    # heat pulses above the hold current and cuts to 0 A, from the hold state
    assert np.any(u == 0.0) and np.any(u > rig.hold_current + 0.02)
    assert rig.initial_position == pytest.approx(rig.settings.hold_position, abs=0.01)
    assert np.ptp(y) > 1.0  # the wire contracts and extends through the band
    # the validation record is another record (other draws, another noise seed)
    uv, yv = rig.validation_current, rig.validation_measured
    assert uv is not None and yv is not None
    m = min(u.size, uv.size)
    assert np.mean(u[:m] != uv[:m]) > 0.5
    v = rig.validation
    assert v is not None and v.horizon == rig.gpc_settings.n2 == 20
    # persistence by hand, on the same samples
    lag = max(rig.model.na, rig.model.delay + rig.model.nb)
    t = np.arange(lag + v.horizon, yv.size)
    per = np.concatenate([yv[t] - yv[t - k] for k in range(1, v.horizon + 1)])
    assert v.persistence_nrmse == pytest.approx(
        float(np.sqrt(np.mean(per**2)) / np.std(yv[t])), rel=1e-12)
    # the model predicts the held-out record over GPC's horizon better than persistence
    # (measured on the wire with return-point memory: 0.214 against 0.276)
    assert v.nrmse < 0.9 * v.persistence_nrmse, v


def test_horizon_fit_one_step_is_the_regression_residual(suite: Suite) -> None:
    """k = 1 of horizon_fit against the equation-error residual (an independent route)."""
    from smampc.identification import arx_regression, horizon_fit

    rig = suite.rig
    m = rig.model
    uv, yv = rig.validation_current, rig.validation_measured
    assert uv is not None and yv is not None
    hf = horizon_fit(m, uv, yv, horizon=1)
    phi, target, _ = arx_regression(uv, yv, m.na, m.nb, delay=m.delay)
    lag = max(m.na, m.delay + m.nb)
    # regression rows (targets Δy(t)) and horizon_fit's samples both run t = lag + 1 … N − 1
    res = target - phi @ m.theta
    t = np.arange(lag + 1, yv.size)
    assert hf.nrmse == pytest.approx(float(np.sqrt(np.mean(res**2)) / np.std(yv[t])),
                                     rel=1e-9)


# ---------------------------------------------------------------------------- outputs
def test_outputs(suite: Suite, tmp_path: Path) -> None:
    from smampc.experiments.plotting import write_figures

    write_outputs(suite, tmp_path, workers=2)
    # the figures drawn by two worker processes are the files this process draws
    one = write_figures(suite, tmp_path / "one")
    assert len(one) >= 6
    for p in one:
        assert p.read_bytes() == (tmp_path / p.name).read_bytes(), p.name
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert set(doc) == {*EXPERIMENTS, "run"}
    run = doc.pop("run")
    assert run["seed"] == suite.seed and run["run_id"]
    assert {"smampc", "numpy", "casadi", "osqp"} <= set(run["versions"])
    assert run["tuning"]["gpc"]["n2"] == 20 and run["tuning"]["preview_s"]["pid"] == 0.0
    for name, per in doc.items():
        for ctrl in CONTROLLERS:
            entry = per[ctrl]
            assert set(METRIC_KEYS) <= set(entry)
            for k in METRIC_KEYS:
                v = suite.metrics[name][ctrl][k]
                assert (entry[k] is None) == (not math.isfinite(v))
                if entry[k] is not None:
                    assert entry[k] == v
        b = per["bound"]
        ms = suite.bounds[name]
        assert b["rmse_mm"] == ms.rmse_mm and b["noise_floor_mm"] == ms.noise_floor_mm
        assert b["spread_mm"] == list(ms.spread_mm)
        assert set(b["starts"]) == set(ms.starts)
        for ctrl in CONTROLLERS:
            # against the best start that is not the controller's own current
            own = {k: v["rmse_mm"] for k, v in b["starts"].items() if k != ctrl}
            assert per[ctrl]["bound_for_ratio"]["rmse_mm"] == min(own.values())
            assert per[ctrl]["rmse_ratio_to_bound"] == pytest.approx(
                per[ctrl]["rmse_mm"] / min(own.values()), rel=1e-12)
            assert per[ctrl]["below_bound"] == (per[ctrl]["rmse_mm"] < min(own.values()))
    assert doc["step"]["bound_from_0s"]["window_s"] == [0.0, None]
    report = (tmp_path / "report.md").read_text()
    for name in EXPERIMENTS:
        assert f"| {name} |" in report
    assert f"{suite.rig.pid_design.kp:.4g}" in report
    assert "## Fairness of the PID baseline" in report
    assert "best open-loop current found" in report
    v = suite.rig.validation
    assert v is not None and f"persistence {v.persistence_nrmse:.3f}" in report
    assert "tracking bound" not in report.lower()
    for key, ms in suite.bounds.items():
        assert f"| {key} |" in report and f"{ms.noise_floor_mm:.3g}" in report
    below = [c for n, per in doc.items() for c in CONTROLLERS if per[c]["below_bound"]]
    assert ("below the best open-loop current found" in report) == bool(below)
    assert f"{suite.rig.in_band_gain:.4g} mm/A" in report
    assert f"`{run['run_id']}`" in report and "preview 2 s" in report and "no preview" in report
    assert "free run" in report and "never corrected by a measurement" in report
    for stem in ("fig7_sine20", "fig10_theta", "fig11_temperature"):
        assert f"![{stem}]({stem}.png)" in report
    # per-run data round-trips
    from smampc.sim import SimResult

    back = SimResult.from_json(tmp_path / "runs" / "step_gpc.json")
    np.testing.assert_array_equal(back.measured, suite.results["step"]["gpc"].measured)
    import matplotlib.image as mpimg

    img = mpimg.imread(tmp_path / "fig9_hysteresis.png")
    assert img.shape[0] > 200 and img.shape[1] > 400
    assert float(np.std(img)) > 0.01  # not a blank canvas


def test_a_bound_whose_every_start_failed_is_reported(suite: Suite, tmp_path: Path) -> None:
    name = "sine20"
    ms = suite.bounds[name]
    bad = {k: dataclasses.replace(b, success=False, status="Restoration_Failed")
           for k, b in ms.starts.items()}
    failed = dataclasses.replace(ms, starts=bad)
    assert not failed.success
    s2 = dataclasses.replace(suite, bounds={**suite.bounds, name: failed})
    doc = metrics_document(s2)
    assert doc[name]["bound"]["success"] is False
    from smampc.experiments.plotting import report_markdown

    assert f"failed for every start of {name}" in report_markdown(s2, [])
    # a start stopped by the configuration's iteration limit is a normal end
    capped = {k: dataclasses.replace(b, success=False, status="Maximum_Iterations_Exceeded")
              for k, b in ms.starts.items()}
    assert dataclasses.replace(ms, starts=capped).success


# ---------------------------------------------------------------------------- golden
def _golden_doc(suite: Suite) -> dict[str, object]:
    metrics: dict[str, dict[str, dict[str, float | None]]] = {}
    for name, per in suite.metrics.items():
        metrics[name] = {c: {k: (v if math.isfinite(v) else None) for k, v in m.items()}
                         for c, m in per.items()}
        if name in suite.bounds:
            metrics[name]["bound"] = {"bound_rmse_mm": suite.bounds[name].rmse_mm}
    return {
        "about": "Closed-loop metrics of `run_suite(seed=0, quick=True)`; regenerate with "
                 "SMAMPC_REGEN_GOLDEN=1. Tolerance: |value - golden| <= abs + rel*|golden|.",
        "seed": SEED,
        "quick": True,
        "tolerances": TOLERANCES,
        "metrics": metrics,
    }


def test_closed_loop_metrics_match_golden(suite: Suite) -> None:
    doc = _golden_doc(suite)
    if REGEN:
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
        pytest.skip("golden regenerated (SMAMPC_REGEN_GOLDEN=1)")
    gold = json.loads(GOLDEN.read_text())
    # the test's own table decides (editing TOLERANCES takes effect at once); the file's copy
    # only documents what the golden was written with
    tol = TOLERANCES
    assert set(gold["tolerances"]) <= set(tol), "golden names a metric without a tolerance"
    bad = []
    for name, per in gold["metrics"].items():
        for ctrl, ms in per.items():
            for k, g in ms.items():
                v = doc["metrics"][name][ctrl][k]  # type: ignore[index]
                if g is None or v is None:
                    if (g is None) != (v is None):
                        bad.append(f"{name}/{ctrl}/{k}: {v} vs golden {g}")
                    continue
                lim = tol[k]["abs"] + tol[k]["rel"] * abs(g)
                if abs(v - g) > lim:
                    bad.append(f"{name}/{ctrl}/{k}: {v:.6g} vs golden {g:.6g} (tol {lim:.3g})")
    assert not bad, "\n".join(bad)
