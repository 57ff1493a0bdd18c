"""Property tests of the safety supervisor: random bad-input sequences (hypothesis).

Invariants checked on every sample (``../shared/reliability.md``):

* the command is finite and within ``[0, u_max]``;
* slew: ``u_k <= u_prev + slew · dt_k`` where ``u_prev`` is the last applied command (0 after a
  watchdog expiry) and ``dt_k`` the time since the last command with a valid time (0 for an
  invalid time); the same bound holds against the previous *output*;
* zero current while a FAULT is latched or the thermal trip is active;
* a disconnect (persistent NaN / ±Inf / rail) latches a FAULT within 3 samples, and the current
  is 0 from the latching sample on;
* ``rearm()`` succeeds exactly when the last ``rearm_samples`` samples were healthy;
* the watchdog never returns a command older than ``max_age``.

The examples are derandomized (deterministic in CI). Run with ``-s`` to print how many
sequences and samples were tried.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections import Counter
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smampc.safety import Mode, SensorLimits, Supervisor, SupervisorSettings, wrap

DEFAULT = SupervisorSettings.sma_default()
U_MAX = DEFAULT.command.u_max
SLEW = DEFAULT.command.slew
MAX_AGE = DEFAULT.watchdog.max_age
SENSOR = DEFAULT.sensor
TOL = 1e-12

STATS = {"sequences": 0, "samples": 0}
#: SMAMPC_SAFETY_BUDGET=k multiplies the number of examples and sequences (default 1: CI size)
BUDGET = max(1, int(os.environ.get("SMAMPC_SAFETY_BUDGET", "1")))
BULK_SEQUENCES = 8000 * BUDGET

PROPS = settings(
    max_examples=300 * BUDGET,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.fixture(scope="module", autouse=True)
def _report() -> Iterator[None]:
    yield
    print(f"\nsafety properties: {STATS['sequences']} sequences, {STATS['samples']} samples")


# ------------------------------------------------------------------------------ strategies
any_float = st.floats(allow_nan=True, allow_infinity=True)
disconnect_value = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, SENSOR.rail_low, SENSOR.rail_high]),
    st.floats(min_value=SENSOR.rail_high, max_value=1e300),
    st.floats(max_value=SENSOR.rail_low, min_value=-1e300),
)
# (kind, value): how the next reading is made from the previous good position
reading = st.one_of(
    st.tuples(st.just("move"), st.floats(-0.05, 0.05)),
    st.tuples(st.just("freeze"), st.just(0.0)),
    st.tuples(st.just("spike"), st.floats(-20.0, 20.0)),
    st.tuples(st.just("value"), any_float),
    st.tuples(st.just("bad"), disconnect_value),
)
# time step: mostly jittered positive, sometimes 0, backwards, NaN or Inf
time_step = st.one_of(
    st.floats(1e-4, 0.6),
    st.floats(1e-4, 0.6),
    st.floats(1e-4, 0.6),
    st.sampled_from([0.0, -0.05, -10.0, math.nan, math.inf]),
)
request = st.one_of(
    any_float,
    st.floats(0.0, 1.0),
    st.sampled_from([0.0, U_MAX, 1e300, -1e300, math.nan, math.inf, -math.inf]),
)
step = st.tuples(reading, time_step, request, st.integers(0, 9))


def _clock(t_clean: float, dt: float) -> tuple[float, float]:
    """(time passed to the supervisor, new clean clock)."""
    if math.isfinite(dt) and dt > 0.0:
        return t_clean + dt, t_clean + dt
    return (t_clean + dt if math.isfinite(dt) else dt), t_clean


def _reading(kind: str, value: float, pos: float) -> tuple[float, float]:
    """(reading, new good position)."""
    if kind == "move":
        pos = min(max(pos + value, 0.0), 5.0)
        return pos, pos
    if kind == "freeze":
        return pos, pos
    if kind == "spike":
        return pos + value, pos
    return value, pos


def _is_disconnect(y: float) -> bool:
    return not math.isfinite(y) or y <= SENSOR.rail_low or y >= SENSOR.rail_high


class Checker:
    """Drives a supervisor with one sample at a time and checks every invariant.

    Its bookkeeping (last valid command time, disconnect run) is kept independently of the
    supervisor's own state.
    """

    def __init__(self, temp0: float, sup: Supervisor | None = None) -> None:
        self.sup = Supervisor(DEFAULT) if sup is None else sup
        self.sup.reset(t=0.0, temperature=temp0)
        self.t_clean = 0.0
        self.pos = 2.0
        self.t_cmd = 0.0
        self.u_out = 0.0
        self.disconnect_run = 0
        self.counted = sup is None  # negative controls do not count as sequences tried
        STATS["sequences"] += self.counted

    def sample(self, kind: str, value: float, dt: float, u_req: float, action: int) -> float:
        sup = self.sup
        STATS["samples"] += self.counted
        t, self.t_clean = _clock(self.t_clean, dt)
        y, self.pos = _reading(kind, value, self.pos)
        check = sup.check_measurement(y, t)
        self.disconnect_run = self.disconnect_run + 1 if _is_disconnect(y) else 0
        if action == 0:
            sup.rearm()
        elif action == 1:  # the drive polls the watchdog a little later
            t_poll = self.t_clean + 0.2
            polled = sup.command_at(t_poll)
            assert polled == 0.0 or t_poll - self.t_cmd <= MAX_AGE
            assert polled == sup.last_command
        if self.disconnect_run >= 3:  # latched within 3 samples of a disconnect
            assert sup.mode is Mode.FAULT
        faulted = sup.mode is Mode.FAULT  # check.fault, unless a rearm() just succeeded
        assert faulted or not check.fault or action == 0
        u_prev = sup.last_command
        dt_eff = t - self.t_cmd if math.isfinite(t) and t > self.t_cmd else 0.0
        u = sup.condition(u_req, t)
        if dt_eff > 0.0:
            self.t_cmd = t
        assert math.isfinite(u)
        assert 0.0 <= u <= U_MAX
        assert u <= u_prev + SLEW * dt_eff + TOL
        assert u <= self.u_out + SLEW * dt_eff + TOL
        if faulted or sup.tripped:
            assert u == 0.0
        if sup.temperature >= DEFAULT.thermal.t_trip:
            assert sup.tripped and u == 0.0
        assert math.isfinite(sup.temperature)
        self.u_out = u
        return u


# ------------------------------------------------------------------------------ properties
@PROPS
@given(st.lists(step, min_size=20, max_size=300), st.floats(20.0, 130.0))
def test_random_bad_sequences_keep_every_command_safe(steps, temp0):
    checker = Checker(temp0)
    for (kind, value), dt, u_req, action in steps:
        checker.sample(kind, value, dt, u_req, action)


KINDS = np.array(["move", "freeze", "spike", "value", "bad", "disconnect"])
SPECIAL = np.array([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e300, -1e300, 5e-324])
DISCONNECT = np.array([math.nan, math.inf, -math.inf, SENSOR.rail_low, SENSOR.rail_high, 1e6])
BAD_DT = np.array([0.0, -0.05, -10.0, math.nan, math.inf])


def _random_sequence(
    rng: np.random.Generator, n: int
) -> list[tuple[str, float, float, float, int]]:
    """One random bad-input sequence: readings, clock, requests and supervisor calls."""
    kinds = rng.choice(KINDS[:5], size=n, p=[0.5, 0.15, 0.1, 0.1, 0.15])
    onset = int(rng.integers(0, 2 * n))  # a persistent disconnect in about half the sequences
    kinds[onset:] = "disconnect"
    moves = rng.normal(0.0, 0.02, n)
    spikes = rng.uniform(-20.0, 20.0, n)
    wild = np.where(
        rng.random(n) < 0.5,
        rng.choice(SPECIAL, n),
        rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-300, 300, n),
    )
    bad = rng.choice(DISCONNECT, n)
    value = np.select(
        [
            kinds == "move",
            kinds == "spike",
            kinds == "value",
            (kinds == "bad") | (kinds == "disconnect"),
        ],
        [moves, spikes, wild, bad],
        0.0,
    )
    dts = np.where(rng.random(n) < 0.9, rng.uniform(1e-4, 0.6, n), rng.choice(BAD_DT, n))
    u_kind = rng.random(n)
    u_req = np.where(
        u_kind < 0.6,
        rng.uniform(0.0, 1.0, n),
        np.where(
            u_kind < 0.8,
            rng.choice(SPECIAL, n),
            rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-300, 300, n),
        ),
    )
    actions = rng.integers(0, 10, n)
    kinds = np.where(kinds == "disconnect", "bad", kinds)
    return [
        (str(k), float(v), float(d), float(u), int(a))
        for k, v, d, u, a in zip(kinds, value, dts, u_req, actions, strict=True)
    ]


def test_bulk_random_sequences_keep_every_command_safe():
    """Many more sequences than hypothesis can generate in the budget (seeded, no shrinking)."""
    rng = np.random.default_rng(20261214)
    totals: Counter[str] = Counter()
    for _ in range(BULK_SEQUENCES):
        checker = Checker(float(rng.uniform(20.0, 130.0)))
        for sample in _random_sequence(rng, 64):
            checker.sample(*sample)
        totals.update(dataclasses.asdict(checker.sup.counters))
    # the generator reaches every protective path (else the invariants were not exercised)
    for name in (
        "non_finite",
        "rail",
        "time",
        "guard_band",
        "rate",
        "faults",
        "rearms",
        "rearms_refused",
        "bad_requests",
        "clipped",
        "slew_limited",
        "derated",
        "trips",
        "watchdog_expiries",
        "clock_faults",
    ):
        assert totals[name] > 0, name


class NoSlew(Supervisor):
    """Mutant: forgets the slew limit."""

    def condition(self, u_request: float, t: float) -> float:
        u = super().condition(u_request, t)
        r = u_request if math.isfinite(u_request) else u
        return u if self.fault_latched or self.tripped else min(max(r, 0.0), U_MAX)


class NoFaultCut(Supervisor):
    """Mutant: keeps driving while a FAULT is latched."""

    def condition(self, u_request: float, t: float) -> float:
        mode, self._mode = self._mode, Mode.NORMAL
        try:
            return super().condition(u_request, t)
        finally:
            self._mode = mode


class PassNaN(Supervisor):
    """Mutant: lets a non-finite request through."""

    def condition(self, u_request: float, t: float) -> float:
        u = super().condition(u_request, t)
        return u_request if math.isnan(u_request) else u


@pytest.mark.parametrize("mutant", [NoSlew, NoFaultCut, PassNaN])
def test_the_checker_catches_broken_supervisors(mutant):
    """Negative controls: the same sequences expose each deliberately broken supervisor."""
    rng = np.random.default_rng(20261214)
    with pytest.raises(AssertionError):
        for _ in range(200):
            checker = Checker(float(rng.uniform(20.0, 130.0)), mutant(DEFAULT))
            for sample in _random_sequence(rng, 64):
                checker.sample(*sample)


@PROPS
@given(
    st.lists(st.tuples(st.floats(-0.05, 0.05), st.floats(0.02, 0.3), request), max_size=40),
    st.lists(st.tuples(disconnect_value, st.floats(0.02, 0.3), request), min_size=3, max_size=30),
    st.integers(1, 3),
)
def test_disconnect_latches_within_three_samples_and_cuts_current(healthy, broken, limit):
    # (the fixed nominal model: with the learned default a mid-band reading proves the wire
    # cool at once, current flows, and a run of exactly unchanged "healthy" samples is then
    # rightly latched as a stuck sensor — not what this property is about)
    sup = Supervisor(SupervisorSettings(sensor=SensorLimits(disconnect_limit=limit),
                                        cooling=None))
    sup.reset(t=0.0)
    t, pos = 0.0, 2.0
    STATS["sequences"] += 1
    STATS["samples"] += len(healthy) + len(broken)
    for dy, dt, u_req in healthy:
        t += dt
        pos = min(max(pos + dy, 0.0), 5.0)
        sup.check_measurement(pos, t)
        sup.condition(u_req, t)
    assert sup.mode is not Mode.FAULT  # slow moves in the band are never rejected
    latched_at = None
    for i, (y, dt, u_req) in enumerate(broken):
        t += dt
        check = sup.check_measurement(y, t)
        u = sup.condition(u_req, t)
        if check.latched:
            latched_at = i
        if latched_at is not None:
            assert check.fault and u == 0.0
    assert latched_at is not None and latched_at == limit - 1 <= 2


@PROPS
@given(
    st.lists(
        st.tuples(st.booleans(), st.one_of(disconnect_value, st.floats(7.5, 9.0)), st.booleans()),
        min_size=5,
        max_size=80,
    ),
    st.integers(1, 12),
)
def test_rearm_succeeds_exactly_when_the_sensor_is_healthy(samples, rearm_samples):
    sup = Supervisor(SupervisorSettings(sensor=SensorLimits(rearm_samples=rearm_samples)))
    sup.reset(t=0.0)
    for k in range(3):  # latch a fault first
        sup.check_measurement(math.nan, 0.1 * (k + 1))
    assert sup.mode is Mode.FAULT
    t, healthy_run = 0.3, 0
    STATS["sequences"] += 1
    STATS["samples"] += len(samples) + 3
    for k, (good, bad_value, try_rearm) in enumerate(samples):
        t += 0.1
        y = 2.0 + 0.01 * (k % 2) if good else bad_value  # dithers: never stuck
        check = sup.check_measurement(y, t)
        healthy_run = healthy_run + 1 if good else 0
        assert check.valid is good
        if try_rearm:
            was_fault = sup.mode is Mode.FAULT
            ok = sup.rearm()
            assert ok is (was_fault and healthy_run >= rearm_samples)
        u = sup.condition(0.5, t)
        if sup.mode is Mode.FAULT:
            assert u == 0.0


class Scripted:
    """Inner controller replaying arbitrary outputs (NaN, ±Inf, huge, negative, exceptions)."""

    horizon = 2

    def __init__(self, outputs: list[float | None]) -> None:
        self.outputs = outputs
        self.seen: list[float] = []

    def reset(self) -> None:
        self.seen = []

    def step(self, y: float, w_future: object) -> float:
        out = self.outputs[len(self.seen) % len(self.outputs)]
        self.seen.append(y)
        if out is None:
            raise FloatingPointError("solver blew up")
        return out


@PROPS
@given(
    st.lists(st.one_of(st.floats(0.0, 5.0), disconnect_value, any_float), min_size=1, max_size=120),
    st.lists(st.one_of(request, st.none()), min_size=1, max_size=20),
)
def test_any_wrapped_controller_gives_safe_commands(ys, outputs):
    inner = Scripted(outputs)
    fallback = Scripted([0.2, math.nan, 0.9])
    wrapped = wrap(inner, Supervisor(DEFAULT), dt=0.1, fallback=fallback)
    sup = wrapped.supervisor
    u_prev = 0.0
    STATS["sequences"] += 1
    STATS["samples"] += len(ys)
    for y in ys:
        n_seen = len(inner.seen)
        u = wrapped.step(y, [1.0, 1.0, 1.0])
        info = wrapped.info
        assert math.isfinite(u) and 0.0 <= u <= U_MAX
        assert u <= u_prev + SLEW * 0.1 + TOL
        if sup.mode is Mode.FAULT:
            assert u == 0.0
        # the inner controller saw only the samples the supervisor accepted
        assert len(inner.seen) == n_seen + int(
            info["safety_valid"] == 1.0 and sup.mode is not Mode.FAULT
        )
        u_prev = u
    assert all(math.isfinite(v) and SENSOR.y_min <= v <= SENSOR.y_max for v in inner.seen)
