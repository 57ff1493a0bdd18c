"""``SimulatedRig``: the SMA wire simulator as a rig, advanced in wall-clock (or virtual) time."""

from __future__ import annotations

import math
import time
from typing import Any

from smampc._lib.validation import check_int, check_range
from smampc.plant import SmaActuator, SmaParameters
from smampc.rig._base import Clock, MonotonicClock, RigError, RigSample, VirtualClock

__all__ = ["SimulatedRig"]


class SimulatedRig:
    """The simulated wire (:class:`smampc.plant.SmaActuator`) behind the :class:`Rig` protocol.

    The plant is integrated over the time that really elapsed between calls, with the current
    that was really applied over it: a command written late has been held late, and a loop
    that wakes up late reads a wire that moved on. With the default :class:`MonotonicClock`
    that is wall-clock time (a real-time stand-in for a rig); with a :class:`VirtualClock`
    (``lockstep=True``) the same code runs in simulated time: deterministic, as fast as the
    computer allows, and an injected delay (``clock.advance``) still acts on the plant.

    Parameters
    ----------
    params : SmaParameters, optional
        The wire (default ``SmaParameters()``); its initial state is where :meth:`start`
        begins.
    seed : int
        Sensor-noise seed (≥ 0).
    lockstep : bool
        Use a :class:`VirtualClock` (unless ``clock`` is given).
    clock : Clock, optional
        Time base (default: wall clock, or virtual with ``lockstep``).
    initial_current : float
        Current the drive holds from :meth:`start` until the first :meth:`write`, A (e.g.
        the hold current the wire was settled at).
    sample_window : float, optional
        s; a :meth:`read` up to this long after the time given to :meth:`prepare` returns
        the sample taken at that time; default ``0.2 · params.dt`` (the overrun
        threshold: a read later than that samples the wire at the read time).

    Notes
    -----
    *Where the simulation's time goes.* One interval of the wire costs a CasADi evaluation
    (≈ 0.3 ms here) and a sample needs two (the old current up to the write, the new one
    after it). Integrated inside :meth:`read`, they delayed every command by ≈ 0.75 ms
    (measured at Ts = 10 ms). The real-time loop therefore calls :meth:`prepare` in the slack
    after each write: the wire is integrated ahead to the next deadline, where its sensor is
    sampled, as a timer-triggered ADC samples a real rig's sensor on the sample clock. The
    physics is unchanged: the current written is held over the interval that really elapsed,
    a write before the prepared time rolls the speculative integration back, and a read more
    than ``sample_window`` late integrates on to the read time (a late loop still reads a
    wire that moved on).

    Attributes
    ----------
    plant : SmaActuator
        The simulator (for the log's true values; a controller must not read it).
    sim_cpu_s : float
        Thread CPU time spent integrating the plant, s (so the loop can report its own CPU
        use without the simulator's).
    """

    def __init__(
        self,
        params: SmaParameters | None = None,
        *,
        seed: int = 0,
        lockstep: bool = False,
        clock: Clock | None = None,
        initial_current: float = 0.0,
        sample_window: float | None = None,
    ) -> None:
        self.params = SmaParameters() if params is None else params
        self.seed = check_int("seed", seed, 0)
        self.plant = SmaActuator(self.params, seed=self.seed)
        self.i_max = float(self.params.i_max)
        self.initial_current = check_range("initial_current", initial_current, 0.0, self.i_max)
        if clock is None:
            clock = VirtualClock() if lockstep else MonotonicClock()
        self.clock: Clock = clock
        self.lockstep = isinstance(clock, VirtualClock)
        self._q = 1e3 * self.params.sensor_span / 2**self.params.sensor_bits  # mm per code
        self._current = 0.0
        self._pending: tuple[float, float] | None = None
        self._t_plant = math.nan
        self._started = False
        self._closed = False
        self.sample_window = (0.2 * self.params.dt if sample_window is None else
                              check_range("sample_window", sample_window, 0.0))
        self._prepared: float | None = None
        self._undo_state: tuple[Any, ...] | None = None
        self.sim_cpu_s = 0.0
        self.writes = 0

    # ------------------------------------------------------------------ helpers
    def _integrate(self, t: float) -> None:
        h = t - self._t_plant
        if h > 1e-9:
            c0 = time.thread_time()
            # an interval equal to params.dt up to the rounding of k·dt is integrated as
            # exactly params.dt: lock-step runs then equal smampc.sim.simulate_closed_loop
            exact = abs(h - self.params.dt) <= 1e-9 * self.params.dt
            self.plant.step(self._current, dt=None if exact else h)
            self.sim_cpu_s += time.thread_time() - c0
        self._t_plant = max(self._t_plant, t)

    def _advance(self, t: float) -> None:
        """Integrate the plant from its time to ``t`` with the current applied since then.

        A command written since the last integration (:meth:`write` only records it, so the
        write returns at once) takes effect at its write time.
        """
        if self._pending is not None:
            t_w, u_w = self._pending
            self._pending = None
            self._integrate(t_w)
            self._current = u_w
        self._integrate(t)

    def _snapshot(self) -> tuple[Any, ...]:
        """Everything an integration changes (the plant's state, noise generator and last
        sample; the drive's current, pending write and the plant's time)."""
        pl = self.plant
        return (pl._z, pl.time, pl.guard_trips, pl.clamp_count, pl.last,
                pl._rng.bit_generator.state, self._current, self._pending, self._t_plant)

    def _rollback(self) -> None:
        """Undo the integration ahead of :meth:`prepare` (a read or write came before its
        time)."""
        snap = self._undo_state
        self._prepared = self._undo_state = None
        if snap is None:
            return
        pl = self.plant
        (z, pl.time, pl.guard_trips, pl.clamp_count, pl.last, rng, self._current,
         self._pending, self._t_plant) = snap
        pl._z = z
        pl._rng.bit_generator.state = rng

    def _settle_prepared(self, t: float) -> bool:
        """Before an access at ``t``: roll back a preparation ahead of ``t``; return whether
        ``t`` falls in the prepared sample's window (the prepared sample is the reading)."""
        if self._prepared is None:
            return False
        if t < self._prepared or self._t_plant < self._prepared:  # early, or interrupted
            self._rollback()
            return False
        in_window = t <= self._prepared + self.sample_window
        self._prepared = self._undo_state = None
        return in_window

    def _check_open(self) -> None:
        if self._closed:
            raise RigError("SimulatedRig: the rig is closed")
        if not self._started:
            raise RigError("SimulatedRig: call start() before read() or write()")

    # ------------------------------------------------------------------ protocol
    def start(self) -> None:
        """Reset the wire to its initial state; the drive holds ``initial_current`` from now."""
        if self._closed:
            raise RigError("SimulatedRig: the rig is closed")
        self.plant.reset()
        self._current = self.initial_current
        self._pending = None
        self._t_plant = self.clock.now()
        self._prepared = self._undo_state = None
        self._started = True
        self.sim_cpu_s = 0.0
        self.writes = 0

    def read(self) -> RigSample:
        """The measurement now (the plant integrated up to now first).

        Returns
        -------
        RigSample
            Position (mm) with sensor noise, its ADC code, resistance (Ω), applied current
            (A) and, for the log only, the simulator's true state.

        Raises
        ------
        RigError
            If the rig is closed or not started.
        """
        self._check_open()
        t = self.clock.now()
        if self._settle_prepared(t):
            t = self._t_plant  # sampled at the prepared time
        else:
            self._advance(t)
        s = self.plant.last
        code = round(s.measured / self._q)
        return RigSample(
            time=t, measured=float(s.measured), adc_code=int(code),
            resistance=float(s.resistance), current=float(s.current),
            truth={"position": float(s.position), "temperature": float(s.temperature),
                   "martensite": float(s.martensite), "power": float(s.power)},
        )

    def write(self, current: float) -> float:
        """Apply a current from now on.

        Parameters
        ----------
        current : float
            A; clamped into ``[0, i_max]``, non-finite → 0.

        Returns
        -------
        float
            When it was written, s on :attr:`clock`.

        Raises
        ------
        RigError
            If the rig is closed or not started.
        """
        self._check_open()
        t = self.clock.now()
        self._settle_prepared(t)
        if self._pending is not None:
            self._advance(t)
        u = float(current)
        self._pending = (t, min(max(u, 0.0), self.i_max) if math.isfinite(u) else 0.0)
        self.writes += 1
        return t

    def prepare(self, t_next: float) -> None:
        """Integrate the wire ahead to ``t_next`` (the next deadline) in the loop's slack.

        The drive's current is assumed held until then; the wire's sensor is sampled at
        ``t_next``. A :meth:`read` in ``[t_next, t_next + sample_window]`` returns that sample
        (timestamped ``t_next``) without integrating; a read later integrates on from
        ``t_next`` to the read time; a read, write or close before ``t_next`` undoes the
        integration ahead first (the plant is then exactly as without the call). Nothing
        happens when ``t_next`` has passed.

        Parameters
        ----------
        t_next : float
            s on :attr:`clock`.

        Raises
        ------
        RigError
            If the rig is closed or not started.
        """
        self._check_open()
        if self._prepared is not None or t_next <= self.clock.now():
            return
        self._undo_state = self._snapshot()
        self._prepared = float(t_next)  # first: an interrupted integration is rolled back
        self._advance(self._prepared)

    @property
    def current(self) -> float:
        """The current the drive applies now (the last one written), A."""
        return self._current if self._pending is None else self._pending[1]

    def close(self) -> None:
        """Cut the current (the plant is integrated up to now) and close."""
        if self._closed:
            return
        if self._started:
            t = self.clock.now()
            self._settle_prepared(t)
            self._advance(t)
        self._current = 0.0
        self._pending = None
        self._closed = True

    def describe(self) -> dict[str, Any]:
        """Metadata for the log.

        Returns
        -------
        dict
            ``rig``, ``lockstep``, ``seed``, ``clock``.
        """
        return {"rig": "sim", "lockstep": self.lockstep, "seed": self.seed,
                "clock": getattr(self.clock, "name", type(self.clock).__name__)}

    def __repr__(self) -> str:
        mode = "lockstep" if self.lockstep else "wall-clock"
        return f"SimulatedRig({mode}, seed={self.seed}, i_max={self.i_max:g} A)"
