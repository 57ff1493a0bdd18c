"""The real-time loop (smampc.rig): lock-step determinism, deadline accounting with injected
slow steps, the overrun latch, Ctrl-C → 0 A with a complete log, and a short wall-clock run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smampc.plant import SmaActuator, SmaParameters
from smampc.rig import MonotonicClock, OverrunPolicy, SimulatedRig, VirtualClock, run_realtime
from smampc.sim import Step, simulate_closed_loop

DT = 0.1
REF = Step(final=3.0, time=0.5, initial=0.5)


class PController:
    """A plain proportional controller around a bias (test helper; horizon 0)."""

    horizon = 0

    def __init__(self, kp: float = 0.05, bias: float = 0.34) -> None:
        self.kp, self.bias = kp, bias
        self.steps = 0
        self.tracked: list[float] = []

    def reset(self) -> None:
        self.steps = 0
        self.tracked = []

    def step(self, y: float, w_future: np.ndarray) -> float:
        self.steps += 1
        return float(np.clip(self.bias + self.kp * (w_future[0] - y), 0.0, 0.85))

    def track(self, u: float) -> None:
        self.tracked.append(u)


class Slow(PController):
    """Spends ``delays[k]`` s of the rig's clock in step k (virtual or real)."""

    def __init__(self, clock, delays: dict[int, float]) -> None:
        super().__init__()
        self.clock, self.delays = clock, delays

    def step(self, y: float, w_future: np.ndarray) -> float:
        k = self.steps
        u = super().step(y, w_future)
        d = self.delays.get(k, 0.0)
        if d:
            if isinstance(self.clock, VirtualClock):
                self.clock.advance(d)
            else:
                import time

                time.sleep(d)
        return u


class Interrupting(PController):
    def __init__(self, at: int) -> None:
        super().__init__()
        self.at = at

    def step(self, y: float, w_future: np.ndarray) -> float:
        if self.steps == self.at:
            raise KeyboardInterrupt
        return super().step(y, w_future)


def _lockstep_run(ctrl, n=60, **kw):
    rig = SimulatedRig(SmaParameters(), seed=3, lockstep=True)
    run = run_realtime(ctrl, rig, REF, dt=DT, n_steps=n, **kw)
    return rig, run


def test_lockstep_is_deterministic_and_equals_the_offline_harness():
    _, a = _lockstep_run(PController())
    _, b = _lockstep_run(PController())
    for name in ("measured", "command", "current", "position", "temperature"):
        np.testing.assert_array_equal(getattr(a.result, name), getattr(b.result, name))
    # the same loop through simulate_closed_loop (plant stepped by exactly dt)
    off = simulate_closed_loop(PController(), SmaActuator(SmaParameters(), seed=3), REF,
                               n_steps=60)
    np.testing.assert_array_equal(a.result.measured, off.measured)
    np.testing.assert_array_equal(a.result.current, off.command)
    np.testing.assert_array_equal(a.result.position, off.position)
    assert a.stats["overruns"]["count"] == 0
    np.testing.assert_array_equal(a.timing["deadline"], DT * np.arange(60))


def test_injected_slow_step_is_an_overrun_and_the_deadlines_do_not_drift():
    clock = VirtualClock()
    rig = SimulatedRig(seed=3, clock=clock)
    ctrl = Slow(clock, {5: 0.05, 8: 0.01, 12: 0.18})  # 50 %, 10 % (not an overrun), 180 %
    run = run_realtime(ctrl, rig, REF, dt=DT, n_steps=30)
    over = run.result.diagnostics["overrun"].astype(bool)
    assert list(np.flatnonzero(over)) == [5, 12, 13]  # 13 starts late: 12 ran past its slot
    assert run.stats["overruns"]["count"] == 3
    assert run.stats["overruns"]["longest_s"] == pytest.approx(0.18)
    np.testing.assert_allclose(run.timing["lateness"][[5, 8, 12, 13]], [0.05, 0.01, 0.18, 0.08])
    # deadlines stay on the grid after the late samples
    np.testing.assert_allclose(run.timing["deadline"], DT * np.arange(30), atol=1e-12)
    np.testing.assert_allclose(run.timing["wake"][14:], DT * np.arange(14, 30), atol=1e-12)
    assert not run.stats["overruns"]["latched"]  # 2 consecutive < 3, 0.18 s < 0.35 s
    assert np.all(run.result.diagnostics["cut"] == 0)
    # the late command was held late: the plant differs from the on-time run from k = 6 on
    _, ref = _lockstep_run(PController(), n=30)
    np.testing.assert_array_equal(run.result.measured[:6], ref.result.measured[:6])
    assert np.any(run.result.position[6:] != ref.result.position[6:])


def test_consecutive_overruns_latch_the_current_cut():
    clock = VirtualClock()
    rig = SimulatedRig(seed=3, clock=clock, initial_current=0.3)
    ctrl = Slow(clock, {10: 0.03, 11: 0.03, 12: 0.03})
    run = run_realtime(ctrl, rig, REF, dt=DT, n_steps=25)
    cut = run.result.diagnostics["cut"].astype(bool)
    assert list(np.flatnonzero(cut)) == list(range(12, 25))
    assert np.all(run.result.current[12:] == 0.0) and np.all(run.result.current[:12] > 0.0)
    assert run.stats["overruns"]["latched"]
    assert [e["kind"] for e in run.events].count("OVERRUN_LATCHED") == 1
    assert ctrl.tracked and ctrl.tracked[-1] == 0.0  # told the applied 0 A
    assert rig.current == 0.0


def test_one_very_late_sample_latches_at_once():
    clock = VirtualClock()
    rig = SimulatedRig(seed=3, clock=clock)
    run = run_realtime(Slow(clock, {4: 0.5}), rig, REF, dt=DT, n_steps=10,
                       overrun=OverrunPolicy(max_lateness=0.3))
    assert list(np.flatnonzero(run.result.diagnostics["cut"])) == list(range(4, 10))


def test_ctrl_c_cuts_the_current_first_and_keeps_a_complete_log():
    rig = SimulatedRig(seed=3, lockstep=True, initial_current=0.3)
    run = run_realtime(Interrupting(at=7), rig, REF, dt=DT, n_steps=50)
    assert run.interrupted and run.stats["interrupted"]
    assert rig.current == 0.0
    assert run.result.time.size == 7 and run.stats["n_samples"] == 7
    assert np.all(np.isfinite(run.result.current)) and np.all(np.isfinite(run.result.measured))
    assert np.all(np.isfinite(run.timing["write"]))


def test_wall_clock_run_sleeps_on_absolute_deadlines():
    clock = MonotonicClock()
    dt, n = 0.02, 40
    rig = SimulatedRig(seed=1, clock=clock)
    ctrl = Slow(clock, {20: 0.03})  # a real 30 ms stall (150 % of Ts)
    run = run_realtime(ctrl, rig, REF, dt=dt, n_steps=n)
    assert bool(run.result.diagnostics["overrun"][20])
    assert run.stats["overruns"]["longest_s"] >= 0.03
    # no drift: the last wake-up is on its grid point, not n · (late) behind
    assert 0.0 <= run.timing["wake"][-1] - (n - 1) * dt < 0.01
    assert np.all(run.timing["wake"] - run.timing["deadline"] >= 0.0)
    # the simulator integrated the wall-clock time that elapsed (up to the final 0 A write)
    wall = run.result.metadata["wall_time_s"]
    assert wall - 0.005 <= rig.plant.time <= wall
    rig.close()
    assert rig.current == 0.0
    # sleeping, not spinning: well under one core
    assert run.stats["cpu"]["process_fraction"] < 0.6
    assert math.isfinite(run.stats["period_s"]["p99"])
