"""Tests for smampc.sim: references, LinearPlant, the harness, SimResult export."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import control
import numpy as np
import pytest

from smampc.model import Carima
from smampc.pid import Pid, design_pid
from smampc.plant import PlantSample
from smampc.sim import (
    LinearPlant,
    Plant,
    Pulse,
    SimResult,
    Sine,
    Staircase,
    Step,
    pulse_reference,
    simulate_closed_loop,
    sine_reference,
    staircase_reference,
    step_reference,
)

DT = 0.1
pytestmark = pytest.mark.filterwarnings("ignore:stability_margins. Falling back:UserWarning")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


@pytest.fixture(scope="module")
def model() -> Carima:
    """Second-order lag, K = 4 mm/A, two samples of extra delay."""
    g = control.c2d(control.tf([4.0], np.convolve([2.0, 1.0], [0.5, 1.0])), DT)
    return Carima.from_tf(g * control.tf([1], [1, 0, 0], DT))


# ------------------------------------------------------------------ references
def test_step_pulse_sine_staircase_values() -> None:
    t = np.array([0.0, 0.9, 1.0, 1.1, 2.5, 3.0, 10.0])
    np.testing.assert_array_equal(
        step_reference(2.0, time=1.0, initial=0.5)(t), [0.5, 0.5, 2, 2, 2, 2, 2]
    )
    np.testing.assert_array_equal(
        pulse_reference(1.5, start=1.0, width=2.0, base=0.2)(t), [0.2, 0.2, 1.7, 1.7, 1.7, 0.2, 0.2]
    )
    s = sine_reference(4.0, 2.0, 2.5, start=1.0)
    np.testing.assert_allclose(
        s(np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])), [2.5, 2.5, 4.5, 2.5, 0.5, 2.5], atol=1e-12
    )
    sc = staircase_reference([1.0, 2.0, 3.0], 2.0, start=1.0)
    np.testing.assert_array_equal(sc(t), [1, 1, 1, 1, 1, 2, 3])


def test_preview_and_windows() -> None:
    refs = [Step(1.0, 2.0), Pulse(1.0, 1.0, 3.0), Sine(20.0, 1.0, 2.0), Staircase((1, 2), 5.0)]
    for ref in refs:
        w = ref.preview(1.3, DT, 15)
        assert w.shape == (16,)
        np.testing.assert_array_equal(w, ref(1.3 + DT * np.arange(16)))
    assert Step(1.0, 2.0).window() == (2.0, math.inf)
    assert Sine(20.0, 1.0, 2.0, start=5.0).window() == (25.0, math.inf)
    assert Pulse(1.0, 1.0, 3.0).window() == (1.0, math.inf)
    assert Staircase((1.0,), 5.0, 2.0).window() == (2.0, math.inf)
    d = Staircase((1, 2), 5.0).to_dict()
    assert d == {"type": "Staircase", "levels": [1.0, 2.0], "dwell": 5.0, "start": 0.0}


@pytest.mark.parametrize(
    ("factory", "name"),
    [
        (lambda: Sine(0.0, 1.0), "period"),
        (lambda: Sine(20.0, math.nan), "amplitude"),
        (lambda: Pulse(1.0, 0.0, -1.0), "width"),
        (lambda: Staircase((), 1.0), "levels"),
        (lambda: Staircase((1.0,), 0.0), "dwell"),
        (lambda: Step(math.inf), "final"),
    ],
)
def test_reference_validation(factory: object, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        factory()  # type: ignore[operator]


# ------------------------------------------------------------------ LinearPlant
def test_linear_plant_equals_carima_simulate(model: Carima, rng: np.random.Generator) -> None:
    u = rng.uniform(0.1, 0.8, size=150)
    plant = LinearPlant(model, u0=0.3, y0=1.2)
    assert isinstance(plant, Plant)
    assert plant.last.position == 1.2
    pos = np.array([plant.step(uk) for uk in u])
    # Carima.simulate gives y(0..n-1) for inputs u(0..n-1); the plant returns y(k+1)
    ref = model.simulate(np.r_[u, 0.0], u0=0.3, y0=1.2)[1:]
    np.testing.assert_allclose(pos, ref, rtol=1e-12, atol=1e-12)


def test_linear_plant_clamps_and_validates(model: Carima) -> None:
    plant = LinearPlant(model, i_max=0.5)
    plant.step(0.9)
    assert plant.last.current == 0.5 and plant.last.clamped
    plant.step(-1.0)
    assert plant.last.current == 0.0 and plant.clamp_count == 2
    assert plant.last.power == 0.0
    with pytest.raises(ValueError, match="current"):
        plant.step(math.nan)
    with pytest.raises(ValueError, match="dt"):
        plant.step(0.1, dt=0.05)
    with pytest.raises(ValueError, match="noise_std"):
        LinearPlant(model, noise_std=-1.0)


def test_linear_plant_sample_is_the_plant_sample(model: Carima) -> None:
    """One sample type for every plant: the linear stand-in's has the wire's fields."""
    plant = LinearPlant(model)
    plant.step(0.4)
    sample = plant.last
    assert type(sample) is PlantSample
    assert sample.memory is None and math.isnan(sample.temperature)
    assert math.isnan(sample.martensite) and math.isnan(sample.stress)
    fields = [f.name for f in dataclasses.fields(PlantSample)]
    assert fields[-1] == "memory" and dataclasses.astuple(sample)[:-1] == tuple(
        getattr(sample, name) for name in fields[:-1])


def test_linear_plant_noise_is_seeded(model: Carima) -> None:
    a, b = LinearPlant(model, noise_std=0.01, seed=3), LinearPlant(model, noise_std=0.01, seed=3)
    ya = [a.step(0.4) for _ in range(20)]
    a.reset()
    ya2 = [a.step(0.4) for _ in range(20)]
    yb = [b.step(0.4) for _ in range(20)]
    assert ya == yb == ya2
    noise = []
    for _ in range(2000):
        a.step(0.4)
        noise.append(a.last.measured - a.last.position)
    assert np.std(noise) == pytest.approx(0.01, rel=0.1)


# ------------------------------------------------------------------ harness vs exact closed loop
def test_harness_equals_python_control_closed_loop(model: Carima) -> None:
    d = design_pid(model, method="ms", ms_target=1.5)
    pid = d.pid(u_min=-1e3, u_max=1e3)
    plant = LinearPlant(model, i_min=-1e3, i_max=1e3)
    ref = staircase_reference([0.0, 1.0, -0.5, 2.0], 8.0)
    res = simulate_closed_loop(pid, plant, ref, duration=32.0)
    closed = control.feedback(d.loop_tf(), 1)
    y = control.forced_response(closed, res.time, res.reference).outputs
    np.testing.assert_allclose(res.measured, y, rtol=0, atol=1e-10)
    # and the command: U = C/(1+CG) R
    u_tf = control.feedback(d.controller_tf(), model.to_tf())
    u = control.forced_response(u_tf, res.time, res.reference).outputs
    np.testing.assert_allclose(res.command, u, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(res.command, res.current)


def test_harness_with_noise_equals_closed_loop_with_noise_input(model: Carima) -> None:
    """y_meas = x + n with n from the same seeded generator: X = T (R − N)."""
    d = design_pid(model, method="simc")
    sigma, seed = 0.02, 11
    plant = LinearPlant(model, i_min=-1e3, i_max=1e3, noise_std=sigma, seed=seed)
    res = simulate_closed_loop(
        d.pid(u_min=-1e3, u_max=1e3), plant, sine_reference(10.0, 1.0), n_steps=300
    )
    n = np.random.default_rng(seed).normal(0.0, sigma, size=301)[:300]
    closed = control.feedback(d.loop_tf(), 1)
    x = control.forced_response(closed, res.time, res.reference - n).outputs
    np.testing.assert_allclose(res.position, x, atol=1e-10)
    np.testing.assert_allclose(res.measured, x + n, atol=1e-10)
    assert res.metadata["seed"] == seed


class _Recorder:
    """A predictive-style controller that records its preview and returns a fixed current."""

    def __init__(self, horizon: int) -> None:
        self.horizon = horizon
        self.seen: list[np.ndarray] = []
        self.info: dict[str, float] = {}
        self.tracked: list[float] = []

    def reset(self) -> None:
        self.seen = []

    def step(self, y: float, w_future: np.ndarray) -> float:
        self.seen.append(np.array(w_future))
        self.info = {"y": y, "w_last": float(w_future[-1])}
        if len(self.seen) == 3:
            self.info["late_key"] = 1.0
        return 0.9

    def track(self, u: float) -> None:
        self.tracked.append(u)


def test_preview_supervisor_track_and_diagnostics(model: Carima) -> None:
    ref = sine_reference(5.0, 1.0, 1.0)
    ctrl = _Recorder(horizon=12)
    calls: list[tuple[float, float, float]] = []

    def supervisor(u: float, y: float, t: float) -> float:
        calls.append((u, y, t))
        return 0.5 * u

    res = simulate_closed_loop(
        ctrl, LinearPlant(model, i_max=0.4), ref, n_steps=50, supervisor=supervisor
    )
    for k, w in enumerate(ctrl.seen):
        np.testing.assert_array_equal(w, ref(k * DT + DT * np.arange(13)))
    assert [c[2] for c in calls] == pytest.approx(list(res.time))
    assert [c[1] for c in calls] == list(res.measured)
    np.testing.assert_array_equal(res.command, 0.9)
    np.testing.assert_array_equal(res.diagnostics["supervised_command"], 0.45)
    np.testing.assert_array_equal(res.current, 0.4)  # the plant clamp
    assert ctrl.tracked == [0.4] * 50  # told about the current really applied
    np.testing.assert_array_equal(res.diagnostics["y"], res.measured)
    late = res.diagnostics["late_key"]
    assert np.isnan(late[:2]).all() and late[2] == 1.0


def test_pid_anti_windup_sees_plant_clamp(model: Carima) -> None:
    """The plant limit (0.3 A) is tighter than the PID's (0.85 A): tracking keeps I bounded."""
    res = simulate_closed_loop(
        Pid(0.5, 0.5, dt=DT), LinearPlant(model, i_max=0.3), step_reference(3.0), duration=40.0
    )
    res_off = simulate_closed_loop(
        Pid(0.5, 0.5, dt=DT),
        LinearPlant(model, i_max=0.3),
        step_reference(3.0),
        duration=40.0,
        track_applied=False,
    )
    assert np.max(res.diagnostics["i"]) <= 0.3 + 0.5 * 3.0
    assert np.max(res_off.diagnostics["i"]) > np.max(res.diagnostics["i"])


def test_harness_argument_errors(model: Carima) -> None:
    pid = Pid(0.5, 0.5, dt=DT)
    plant = LinearPlant(model)
    with pytest.raises(ValueError, match="exactly one"):
        simulate_closed_loop(pid, plant, step_reference(1.0))
    with pytest.raises(ValueError, match="exactly one"):
        simulate_closed_loop(pid, plant, step_reference(1.0), duration=1.0, n_steps=10)
    with pytest.raises(ValueError, match="duration"):
        simulate_closed_loop(pid, plant, step_reference(1.0), duration=-1.0)
    res = simulate_closed_loop(pid, plant, lambda t: np.ones_like(t), duration=2.0, run="x")
    assert res.metadata["run"] == "x" and res.time.size == 20
    assert res.metadata["metric_window"] == [0.0, math.inf]


def test_progress_goes_to_stderr(model: Carima, capsys: pytest.CaptureFixture[str]) -> None:
    simulate_closed_loop(
        Pid(0.5, 0.5, dt=DT), LinearPlant(model), step_reference(1.0), n_steps=40, progress=True
    )
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "40" in captured.err


# ------------------------------------------------------------------ export
def _run(model: Carima) -> SimResult:
    plant = LinearPlant(model, noise_std=0.01, seed=5)
    return simulate_closed_loop(
        Pid(0.5, 0.5, dt=DT), plant, sine_reference(4.0, 1.0, 1.5), duration=6.0, experiment="t"
    )


def test_json_round_trip(model: Carima, tmp_path: Path) -> None:
    res = _run(model)
    path = tmp_path / "run.json"
    res.to_json(path)
    json.loads(path.read_text())  # strict JSON: no NaN/Infinity tokens
    assert "NaN" not in path.read_text() and "Infinity" not in path.read_text()
    back = SimResult.from_json(path)
    for name in (
        "time",
        "reference",
        "measured",
        "position",
        "command",
        "current",
        "power",
        "temperature",
        "martensite",
    ):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    assert np.isnan(back.temperature).all()
    assert back.diagnostics.keys() == res.diagnostics.keys()
    for k in res.diagnostics:
        np.testing.assert_array_equal(back.diagnostics[k], res.diagnostics[k])
    assert back.metadata["metric_window"] == [4.0, math.inf]
    assert back.metadata["plant_params"]["t_cutoff"] == math.inf
    assert back.metadata["versions"]["numpy"] == np.__version__
    assert back.metadata["experiment"] == "t"


def test_csv_round_trip(model: Carima, tmp_path: Path) -> None:
    res = _run(model)
    path = tmp_path / "run.csv"
    res.to_csv(path)
    with path.open() as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    assert header[:3] == ["time_s", "reference_mm", "measured_mm"]
    assert data.shape == (res.time.size, 9 + len(res.diagnostics))
    np.testing.assert_array_equal(data[:, header.index("current_A")], res.current)
    np.testing.assert_array_equal(data[:, header.index("measured_mm")], res.measured)
    np.testing.assert_array_equal(data[:, header.index("diag_p")], res.diagnostics["p"])


# ------------------------------------------------------------------ the SMA plant
def test_pid_on_the_sma_plant(tmp_path: Path) -> None:
    plant_mod = pytest.importorskip("smampc.plant")
    plant = plant_mod.SmaActuator(seed=0)
    assert isinstance(plant, Plant)
    ref = step_reference(2.5, time=1.0)
    res = simulate_closed_loop(Pid(0.3, 0.15, dt=plant.params.dt), plant, ref, duration=30.0)
    assert np.all(np.isfinite(res.current))
    assert np.all((res.current >= -1e-12) & (res.current <= plant.params.i_max + 1e-12))
    assert np.all(np.isfinite(res.temperature)) and np.all(np.isfinite(res.martensite))
    assert np.nanmax(res.temperature) < plant.params.t_cutoff
    assert abs(np.mean(res.measured[-50:]) - 2.5) < 0.1
    res.to_json(tmp_path / "sma.json")
    assert SimResult.from_json(tmp_path / "sma.json").metadata["plant"] == "SmaActuator"


def test_pi_tracks_slow_sine_on_the_sma_plant() -> None:
    """An 80 s sine is tracked by a plain PI (RMSE 0.13 mm on the wire with return-point
    memory, where small corrective reversals inside the band move nothing; 0.03 mm on the
    bare Duhem kinetics)."""
    from smampc.metrics import compute_metrics

    plant_mod = pytest.importorskip("smampc.plant")
    plant = plant_mod.SmaActuator(seed=0)
    res = simulate_closed_loop(
        Pid(2.3, 1.7, dt=plant.params.dt), plant, sine_reference(80.0, 2.0, 2.5), duration=170.0,
        seed=0,
    )
    m = compute_metrics(res)  # after the first period
    assert m["rmse_mm"] < 0.2
    assert res.metadata["seed"] == 0


def test_overheat_guard_and_anti_windup_on_the_sma_plant() -> None:
    """An unreachable 6 mm (stroke ≈ 5 mm): the PID saturates, the wire's guard trips."""
    plant_mod = pytest.importorskip("smampc.plant")
    runs = {}
    for track in (True, False):
        plant = plant_mod.SmaActuator(seed=0)
        runs[track] = simulate_closed_loop(
            Pid(2.3, 1.7, dt=plant.params.dt),
            plant,
            step_reference(6.0),
            duration=60.0,
            track_applied=track,
        )
        assert plant.guard_trips > 0
        res = runs[track]
        assert np.all(np.isfinite(res.command))
        assert np.all((res.current >= -1e-12) & (res.current <= plant.params.i_max + 1e-12))
        assert np.nanmax(res.temperature) < plant.params.t_cutoff + 2.0
        cut = res.current < res.command - 1e-6  # the guard held the drive off
        assert np.any(cut)
    # told about the guard, the integrator stays below the one that only sees its own clamp
    assert np.max(runs[True].diagnostics["i"]) < np.max(runs[False].diagnostics["i"])


def test_supervisor_with_reset_is_reset(model: Carima) -> None:
    class Halver:
        def __init__(self) -> None:
            self.resets = 0
            self.calls = 0

        def reset(self) -> None:
            self.resets += 1
            self.calls = 0

        def __call__(self, u: float, y: float, t: float) -> float:
            self.calls += 1
            return 0.5 * u

    sup = Halver()
    sup.calls = 99
    simulate_closed_loop(
        Pid(0.5, 0.5, dt=DT), LinearPlant(model), step_reference(1.0), n_steps=10, supervisor=sup
    )
    assert sup.resets == 1 and sup.calls == 10


def test_safety_events_land_in_the_result(model: Carima, tmp_path: Path) -> None:
    """The supervisor's event log (issue 8) is part of SimResult and survives JSON."""
    from smampc.safety import Supervisor, SupervisorSettings

    class Disconnect:
        """A plant whose sensor reads NaN from sample 30 on (a disconnected potentiometer)."""

        def __init__(self) -> None:
            self.inner = LinearPlant(model)
            self.params = self.inner.params
            self.k = 0

        @property
        def last(self):  # type: ignore[no-untyped-def]
            sample = self.inner.last
            if self.k >= 30 and sample is not None:
                sample = dataclasses.replace(sample, measured=math.nan)
            return sample

        def reset(self) -> None:
            self.inner.reset()
            self.k = 0

        def step(self, current: float, dt: float | None = None) -> float:
            self.k += 1
            y = self.inner.step(current)
            return math.nan if self.k >= 30 else y

    sup = Supervisor(SupervisorSettings.sma_default())
    res = simulate_closed_loop(
        Pid(0.5, 0.5, dt=DT), Disconnect(), step_reference(1.0), n_steps=40, supervisor=sup
    )
    assert res.events, "a disconnect must leave events in the result"
    assert [e["kind"] for e in res.events] == [ev.kind.name for ev in sup.events]
    assert all(set(e) == {"time", "kind", "detail", "action"} for e in res.events)
    # the supervisor starts from the worst case (trip, cool-down) at t = 0; the disconnect's
    # events come from sample 30 on
    restart = {"THERMAL_TRIP", "THERMAL_REENABLE", "DERATING"}
    assert min(e["time"] for e in res.events if e["kind"] not in restart) >= 2.9
    path = tmp_path / "run.json"
    res.to_json(path)
    assert SimResult.from_json(path).events == res.events
