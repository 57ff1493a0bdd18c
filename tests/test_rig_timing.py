"""Where a sample's time goes in the real-time loop (smampc.rig): the simulated wire prepared
ahead in the slack (exact, rolled back on an early access), the lateness split into its parts,
the garbage collector collected in the slack and restored after Ctrl-C, the bounded spin
before the deadline, and the scheduling requests restored after the run."""

from __future__ import annotations

import gc
import os
import weakref

import numpy as np
import pytest

from smampc.plant import SmaParameters
from smampc.rig import (
    LATENESS_PARTS,
    MonotonicClock,
    SimulatedRig,
    VirtualClock,
    lateness_parts,
    run_realtime,
)
from smampc.sim import Step

DT = 0.1
REF = Step(final=3.0, time=0.5, initial=0.5)


class PController:
    """Proportional control around a bias (test helper; horizon 0)."""

    horizon = 0

    def __init__(self) -> None:
        self.steps = 0

    def reset(self) -> None:
        self.steps = 0

    def step(self, y: float, w_future: np.ndarray) -> float:
        self.steps += 1
        return float(np.clip(0.34 + 0.05 * (w_future[0] - y), 0.0, 0.85))


def _state(rig: SimulatedRig) -> tuple:
    pl = rig.plant
    return (pl._z.tolist(), pl.time, pl.last, pl._rng.bit_generator.state, rig.current)


def test_prepare_samples_at_the_prepared_time_and_an_early_write_rolls_it_back():
    clock = VirtualClock()
    a = SimulatedRig(SmaParameters(), seed=2, clock=clock)
    b = SimulatedRig(SmaParameters(), seed=2, clock=VirtualClock())
    a.start()
    b.start()
    a.write(0.5)
    b.write(0.5)
    # prepared to 0.1 s, read 5 ms later (inside the 20 ms window): the sample of 0.1 s
    a.prepare(0.1)
    integrated = a.sim_cpu_s
    clock.advance(0.105)
    s = a.read()
    assert s.time == pytest.approx(0.1) and a.sim_cpu_s == integrated  # no integration
    b.clock.advance(0.1)
    sb = b.read()
    assert s.measured == sb.measured and s.truth == sb.truth
    # a write before the prepared time undoes the integration ahead: the plant is exactly
    # as if prepare had not been called (the current held over the interval really elapsed)
    a.prepare(0.2)
    clock.advance(0.03)  # now 0.135 s
    a.write(0.2)
    b.clock.advance(0.035)
    b.write(0.2)
    assert _state(a) == _state(b)
    # a read later than the window integrates on to the read time
    a.prepare(0.3)
    clock.advance(0.3 - 0.135 + 0.05)
    assert a.read().time == pytest.approx(0.35)
    assert a.plant.time == pytest.approx(0.35)


class SlowRig(SimulatedRig):
    """Spends virtual time in ``read`` at sample ``slow_read`` and in ``prepare`` (the slack
    after a write) at sample ``slow_prepare``."""

    def __init__(self, slow_read: int, slow_prepare: int) -> None:
        super().__init__(seed=3, clock=VirtualClock())
        self.slow_read, self.slow_prepare, self.k, self.kp = slow_read, slow_prepare, 0, 0

    def read(self):
        s = super().read()
        if self.k == self.slow_read:
            self.clock.advance(0.05)  # 50 % of Ts before the command: an overrun
        self.k += 1
        return s

    def prepare(self, t_next: float) -> None:
        if self.kp == self.slow_prepare:
            self.clock.advance(0.15)  # runs 50 ms past the next deadline
        self.kp += 1
        super().prepare(t_next)


def test_lateness_parts_name_the_slow_part_of_each_overrun():
    run = run_realtime(PController(), SlowRig(slow_read=4, slow_prepare=9), REF, dt=DT,
                       n_steps=20)
    over = np.flatnonzero(run.result.diagnostics["overrun"])
    assert list(over) == [4, 10]
    parts = lateness_parts(run.timing)
    total = sum(parts[name] for name in LATENESS_PARTS)
    np.testing.assert_allclose(total, run.timing["lateness"], atol=1e-12)
    assert parts["read"][4] == pytest.approx(0.05)
    assert parts["previous_sample"][10] == pytest.approx(0.05)
    assert parts["wake_up"][10] == pytest.approx(0.0, abs=1e-12)
    causes = run.stats["overrun_causes"]
    assert causes["largest_part"] == {"previous_sample": 1, "wake_up": 0, "read": 1,
                                      "compute": 0, "other": 0}
    # the slack's work is timed, and did not delay sample 9's own command
    assert run.timing["after_write"][9] >= 0.15 and run.timing["lateness"][9] < 1e-9


class Garbage(PController):
    """Leaves 100 reference cycles a step; remembers the first one weakly."""

    def __init__(self) -> None:
        super().__init__()
        self.first: weakref.ref | None = None
        self.collected_during_run = False

    def step(self, y: float, w_future: np.ndarray) -> float:
        if self.first is not None and self.first() is None:
            self.collected_during_run = True
        for _ in range(100):
            a: dict = {}
            a["self"] = a
            if self.first is None:
                self.first = weakref.ref(_Cell(a))
        return super().step(y, w_future)


class _Cell:
    def __init__(self, d: dict) -> None:
        self.d = d
        d["cell"] = self


def test_garbage_is_collected_in_the_slack_and_the_collector_restored_after_ctrl_c():
    class Stop(Garbage):
        def step(self, y: float, w_future: np.ndarray) -> float:
            if self.steps == 40:
                raise KeyboardInterrupt
            return super().step(y, w_future)

    assert gc.isenabled()
    ctrl = Stop()
    rig = SimulatedRig(seed=3, lockstep=True, initial_current=0.3)
    run = run_realtime(ctrl, rig, REF, dt=DT, n_steps=100)
    assert ctrl.collected_during_run  # collected in the slack, not left to the end
    assert run.stats["gc"]["collections"] >= 3
    assert run.interrupted and run.result.time.size == 40 and rig.current == 0.0
    assert np.all(np.isfinite(run.timing["done"])) and np.all(np.isfinite(run.result.current))
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_the_spin_keeps_absolute_deadlines_and_is_reported():
    clock = MonotonicClock()
    dt, n = 0.02, 30

    class Stall(PController):
        def step(self, y: float, w_future: np.ndarray) -> float:
            if self.steps == 10:
                import time

                time.sleep(0.03)  # 150 % of Ts
            return super().step(y, w_future)

    rig = SimulatedRig(seed=1, clock=clock)
    run = run_realtime(Stall(), rig, REF, dt=dt, n_steps=n, spin=1e-3)
    rig.close()
    assert run.stats["spin_s"] == 1e-3
    assert bool(run.result.diagnostics["overrun"][10])
    wake_latency = run.timing["wake"] - run.timing["deadline"]
    assert np.all(wake_latency >= 0.0)  # never before the deadline
    np.testing.assert_allclose(run.timing["deadline"], dt * np.arange(n), atol=1e-12)
    # no drift after the stall: the wakes return to their deadlines (the median, not the
    # last one, which a stall of a loaded machine can delay)
    assert np.median(wake_latency[12:]) < 0.005
    # the spin is bounded: far from a busy loop over the whole period
    assert run.stats["cpu"]["process_fraction"] < 0.6
    with pytest.raises(ValueError, match="spin"):
        run_realtime(PController(), SimulatedRig(lockstep=True), REF, dt=DT, n_steps=2,
                     spin=0.01)


def test_scheduling_requests_are_reported_and_restored():
    from smampc.rig._loop import _sched_attr

    try:
        before = _sched_attr()
    except OSError as exc:
        pytest.skip(f"no sched_setattr here: {exc}")
    run = run_realtime(PController(), SimulatedRig(lockstep=True), REF, dt=DT, n_steps=3,
                       time_slice=2e-4)
    assert run.stats["scheduling"].endswith("time slice 0.2 ms") or \
        "time slice not set" in run.stats["scheduling"]
    assert _sched_attr() == before
    policy = os.sched_getscheduler(0)
    run = run_realtime(PController(), SimulatedRig(lockstep=True), REF, dt=DT, n_steps=3,
                       realtime_priority=1)
    sched = run.stats["scheduling"]
    assert sched.startswith("SCHED_FIFO priority 1, memory") or "refused" in sched
    assert os.sched_getscheduler(0) == policy
    assert run.stats["spin_s"] == 0.0  # a virtual clock is never spun on
